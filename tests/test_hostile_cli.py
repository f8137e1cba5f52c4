"""Hostile input to the command line (issue 36): no hangs, a refusal that names the key, file or path
(exit 2), no partial output set, no stale lock, and the shell's exit statuses for signals."""

from __future__ import annotations

import errno
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from drilljax import outputs
from drilljax.cli import EXIT_INTERRUPTED, EXIT_TERMINATED, main
from drilljax.config import SCHEMA, ConfigError, history_limits, load_config
from drilljax.riser import load_riser_config

QUICK = 'preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.01\n'
MAP_AXES = ["--x", "operation.wob_n=30000:40000:2", "--y", "operation.omega_rad_s=8:9:2"]


def _write(tmp_path, text, name="run.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _run(argv, capsys):
    code = main(argv)
    return code, capsys.readouterr().err


def _command(name, config, out):
    """The argv of ``name`` on ``config``: simulate, map (a 2 x 2 grid) or riser."""
    extra = MAP_AXES if name == "map" else []
    return [name, str(config), *extra, "--out", str(out), "--quiet"]


# --------------------------------------------------------------------------- no hang, whatever the magnitude

FINITE = st.floats(min_value=5e-324, max_value=1.7976931348623157e308, allow_nan=False, allow_infinity=False)


@hsettings(max_examples=300)
@given(omega=FINITE, dt=FINITE, blades=st.integers(1, 64), cells=st.integers(4, 2**20))
def test_history_limits_is_bounded_and_right_for_any_magnitude(omega, dt, blades, cells):
    def ok(d, k):
        return not (1.5 * omega * d > 2.0 * math.pi / (blades * k))

    started = time.perf_counter()
    lim = history_limits(omega, dt, blades, cells)
    assert time.perf_counter() - started < 0.5  # an unbounded loop took hours for 1e-300
    assert lim["ok"] == ok(dt, cells)
    k = lim["max_history_cells"]
    assert 0 <= k <= 2**52
    if 0 < k:
        assert ok(dt, k)
    if k < 2**52:
        assert not ok(dt, k + 1)
    dt_max = lim["max_dt_s"]
    assert dt_max >= 0 and (dt_max == 0 or math.isinf(dt_max) or ok(dt_max, cells))
    if 1e-300 < dt_max < math.inf:  # normal floats: the estimate's digits are all there
        assert dt_max >= 2.0 * math.pi / (blades * cells * 1.5) / omega * (1 - 1e-12)


NUMERIC_KEYS = sorted({s.full for s in SCHEMA if s.section and s.type in ("float", "int")})
MAGNITUDES = st.one_of(st.sampled_from([1e308, -1e308, 1e-300, -1e-300, 5e-324, 1e300, 0.0, 10**30]),
                       st.floats(allow_nan=True, allow_infinity=True))


@hsettings(max_examples=200)
@given(preset=st.sampled_from(["table4.1-sim2", "lab-single-strong"]), key=st.sampled_from(NUMERIC_KEYS),
       value=MAGNITUDES)
def test_any_magnitude_of_any_key_is_accepted_or_refused_at_once(preset, key, value):
    started = time.perf_counter()
    try:
        load_config({"preset": preset}, {key: value})
    except ConfigError:
        pass  # the only exception a value may raise: no OverflowError, no hang
    assert time.perf_counter() - started < 5.0


RISER_KEYS = ["riser.water_depth_m", "riser.segments", "riser.top_tension_factor", "riser.pipe_density_kg_m3",
              "riser.water_density_kg_m3", "numerics.duration_s", "numerics.save_dt_s", "numerics.step_s",
              "numerics.max_steps", "analysis.depth_m"]


@hsettings(max_examples=100)
@given(key=st.sampled_from(RISER_KEYS), value=MAGNITUDES, solver=st.sampled_from(["kvaerno5", "sdirk3"]))
def test_any_magnitude_of_a_riser_key_is_accepted_or_refused_at_once(key, value, solver):
    started = time.perf_counter()
    try:
        load_riser_config({"preset": "appendix-c-table1"}, {key: value, "numerics.solver": solver})
    except ConfigError:
        pass
    assert time.perf_counter() - started < 5.0


@pytest.mark.parametrize("command", ["simulate", "map"])
@pytest.mark.parametrize("section, key, value, fragments", [
    ("numerics", "dt_s", "1e-300", ["numerics.dt_s = 1e-300", "steps, more than 1e+12", "numerics.dt_s >= "]),
    ("numerics", "duration_s", "1e308", ["numerics.duration_s = 1e+308", "inf steps", "numerics.duration_s <= "]),
])
def test_a_tiny_step_or_a_huge_duration_is_refused_before_any_compute(tmp_path, capsys, command, section, key,
                                                                       value, fragments):
    config = _write(tmp_path, f'preset = "table4.1-sim2"\n[{section}]\n{key} = {value}\n')
    started = time.perf_counter()
    code, err = _run(_command(command, config, tmp_path / "o"), capsys)
    assert code == 2 and time.perf_counter() - started < 30
    assert "run.toml" in err and all(f in err for f in fragments), err
    assert not (tmp_path / "o").exists()


def test_a_tiny_omega_is_refused_at_once():
    # It hung in history_limits once; then it was accepted and ran to d = -3e295 m (exit 0).
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r"operation.omega_rad_s = 1e-300 .*>= 0.01"):
        load_config({"preset": "table4.1-sim2"}, {"operation.omega_rad_s": 1e-300})
    assert time.perf_counter() - started < 5.0


# --------------------------------------------------------------------------- only regular files, never empty

@pytest.mark.parametrize("command", ["simulate", "map", "riser"])
def test_a_named_pipe_as_the_config_is_refused_not_waited_on(tmp_path, capsys, command):
    fifo = tmp_path / "config.toml"
    os.mkfifo(fifo)
    rescued = []

    def rescue():  # had the read blocked, a writer ends it (and the test fails) instead of hanging the suite
        rescued.append(True)
        with open(fifo, "w") as fh:
            fh.write('preset = "hang"\n')

    timer = threading.Timer(20.0, rescue)
    timer.start()
    try:
        code, err = _run(_command(command, fifo, tmp_path / "o"), capsys)
    finally:
        timer.cancel()
    assert not rescued and code == 2
    assert f"{fifo}: not a regular file (a named pipe)" in err


@pytest.mark.parametrize("command", ["simulate", "map", "riser"])
@pytest.mark.parametrize("text", ["", "\n# only a comment\n\n"])
def test_an_empty_config_is_refused_by_every_command_alike(tmp_path, capsys, command, text):
    config = _write(tmp_path, text, "empty.toml")
    code, err = _run(_command(command, config, tmp_path / "o"), capsys)
    assert code == 2 and "empty.toml: the config is empty (no keys); give " in err and "preset" in err
    assert not (tmp_path / "o").exists()


def test_a_folder_as_the_config_is_refused(tmp_path, capsys):
    code, err = _run(["simulate", str(tmp_path), "--out", str(tmp_path / "o"), "--quiet"], capsys)
    assert code == 2 and "not a regular file (a folder)" in err


# --------------------------------------------------------------------------- absurd values name their key

@pytest.mark.parametrize("command, text, fragments", [
    ("simulate", 'preset = "lab-single-strong"\n[operation]\nbhp_psi = 1e308\n',
     ["operation.bhp_psi = 1e+308", "hydraulic force"]),
    ("simulate", 'preset = "table4.1-sim2"\n[contact]\nc2 = 1e308\n', ["contact.c2 = 1e+308", "[-1000, 1000]"]),
    ("riser", 'kind = "riser"\npreset = ["appendix-c-table1"]\n', ["preset (", "a string", "appendix-c-table1"]),
    ("riser", 'kind = "riser"\n[riser]\ntop_tension_factor = 1e-300\n',
     ["riser.top_tension_factor (", "= 1e-300", "bottom tension is -2.45e+06 N", "allowed [1, 10]"]),
])
def test_absurd_values_are_refused_naming_the_key(tmp_path, capsys, command, text, fragments):
    config = _write(tmp_path, text)
    code, err = _run(_command(command, config, tmp_path / "o"), capsys)
    assert code == 2 and "internal error" not in err and all(f in err for f in fragments), err


def test_the_riser_tension_is_refused_below_the_bottom_weight_and_accepted_at_it():
    # k = 1 (Table 2's first column) leaves the bottom just tension-free; below it the bottom is compressed.
    assert load_riser_config({"preset": "appendix-c-table1"}, {"riser.top_tension_factor": 1.0})
    with pytest.raises(ConfigError, match="riser.top_tension_factor"):
        load_riser_config({"preset": "appendix-c-table1"}, {"riser.top_tension_factor": 0.99})
    # A riser lighter than the water it displaces has no tension to give at any k.
    with pytest.raises(ConfigError, match="the riser floats"):
        load_riser_config({"preset": "appendix-c-table1"}, {"riser.pipe_density_kg_m3": 500.0,
                                                            "riser.mud_density_kg_m3": 0.0})


def test_a_fixed_step_riser_with_a_tiny_step_is_refused():
    with pytest.raises(ConfigError, match=r"numerics.step_s .* steps .* more than 1e\+08"):
        load_riser_config({"preset": "appendix-c-table1"}, {"numerics.solver": "sdirk3", "numerics.step_s": 1e-300,
                                                            "numerics.save_dt_s": 0.1})


# --------------------------------------------------------------------------- output sets: all or nothing

def test_a_folder_in_the_way_of_an_output_leaves_no_file_of_the_set(tmp_path, capsys):
    config = _write(tmp_path, QUICK)
    out = tmp_path / "clash"
    (out / "summary.json").mkdir(parents=True)
    (out / "summary.json" / "mine.txt").write_text("a user's file")
    code, err = _run(["simulate", str(config), "--out", str(out), "--quiet"], capsys)
    assert code == 1 and "Nothing was written" in err
    assert "a folder stands where this run writes the file summary.json; move the folder away" in err
    assert str(out / "summary.json") in err
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]  # no plot.png, no lock, no temporary
    assert (out / "summary.json" / "mine.txt").read_text() == "a user's file"


def test_a_set_that_fails_half_way_puts_the_previous_set_back(tmp_path, monkeypatch):
    out = tmp_path / "o"
    with outputs.output_set(out) as tmp:
        for name in ("a.txt", "b.txt", "c.txt"):
            (tmp / name).write_text(f"old {name}")
    real_replace = os.replace

    def failing_replace(src, dst):
        if Path(src).name == "c.txt" and outputs.TEMP_MARK in str(src) and ".set." in str(src):
            raise OSError(errno.EIO, "Input/output error", str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="Input/output error"):
        with outputs.output_set(out) as tmp:
            for name in ("a.txt", "b.txt", "c.txt", "d.txt"):
                (tmp / name).write_text(f"new {name}")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt", "c.txt"]
    assert [(out / n).read_text() for n in ("a.txt", "b.txt", "c.txt")] == ["old a.txt", "old b.txt", "old c.txt"]


def test_a_set_writes_nothing_beside_its_folder(tmp_path):
    # A writable folder in a read-only parent: the set's temporary folder lives inside the folder.
    parent = tmp_path / "parent"
    out = parent / "out"
    out.mkdir(parents=True)
    with outputs.output_set(out) as tmp:
        assert tmp.parent == out and sorted(p.name for p in parent.iterdir()) == ["out"]
        (tmp / "x.txt").write_text("x")
    assert sorted(p.name for p in parent.iterdir()) == ["out"] and (out / "x.txt").read_text() == "x"
    assert sorted(p.name for p in out.iterdir()) == ["x.txt"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through any permission")
def test_a_writable_out_in_a_read_only_parent_is_written(tmp_path, capsys):
    config = _write(tmp_path, QUICK)
    parent = tmp_path / "ro"
    (parent / "out").mkdir(parents=True)
    parent.chmod(0o555)
    try:
        code, _ = _run(["simulate", str(config), "--out", str(parent / "out"), "--quiet"], capsys)
    finally:
        parent.chmod(0o755)
    assert code == 0 and (parent / "out" / "summary.json").exists()


def test_out_on_a_dangling_symlink_is_refused_naming_it(tmp_path, capsys):
    config = _write(tmp_path, QUICK)
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere")
    code, err = _run(["simulate", str(config), "--out", str(link), "--quiet"], capsys)
    assert code == 2 and "File exists" not in err
    assert f"{link} is a symbolic link to {tmp_path / 'nowhere'}, which does not exist" in err
    assert "Nothing was computed" in err and not (tmp_path / "nowhere").exists()


# --------------------------------------------------------------------------- locks

def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    return int(done.stdout)


@pytest.mark.parametrize("content", ["", "   \n", "pid 12", "0", "-5", "1" * 40, "dead"])
def test_a_lock_that_names_no_running_process_is_taken_over(tmp_path, content):
    out = tmp_path / "o"
    out.mkdir()
    lock = out / outputs.LOCK_NAME
    lock.write_text(str(_dead_pid()) if content == "dead" else content)
    with outputs.folder_lock(out):
        assert lock.read_text().split(" ")[0] == str(os.getpid())
    assert not lock.exists() and list(out.iterdir()) == []


def _start_ticks(pid: int) -> str:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return stat[stat.rfind(")") + 2:].split()[19]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc for process start times")
def test_a_lock_whose_pid_now_runs_another_process_is_taken_over(tmp_path):
    # The lock of a writer killed long ago names a pid the system has since given to another process: its
    # start time differs, so the lock is stale. The same pid with its own start time is a live holder.
    out = tmp_path / "o"
    out.mkdir()
    lock = out / outputs.LOCK_NAME
    parent = os.getppid()
    lock.write_text(f"{parent} {int(_start_ticks(parent)) + 1}")
    with outputs.folder_lock(out):
        assert lock.read_text() == f"{os.getpid()} {_start_ticks(os.getpid())}"
    assert not lock.exists()
    lock.write_text(f"{parent} {_start_ticks(parent)}")
    with pytest.raises(outputs.OutputBusy, match=f"pid {parent}"):
        with outputs.folder_lock(out):
            pass


def test_a_live_holder_is_named_and_its_lock_kept(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    lock = out / outputs.LOCK_NAME
    lock.write_text(str(os.getppid()))
    with pytest.raises(outputs.OutputBusy, match=f"pid {os.getppid()}"):
        with outputs.folder_lock(out):
            pass
    assert lock.read_text() == str(os.getppid())


def test_a_full_disk_leaves_no_lock(tmp_path, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    real_fdopen = os.fdopen

    class Full:
        def __init__(self, fd):
            self.handle = real_fdopen(fd, "w")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()

        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fdopen", lambda fd, *a, **k: Full(fd))
    with pytest.raises(OSError, match="cannot write the lock .drilljax.lock: No space left on device"):
        with outputs.folder_lock(out):
            pass
    monkeypatch.undo()
    assert list(out.iterdir()) == []  # neither a 0-byte lock nor its temporary file
    with outputs.folder_lock(out):  # space freed: the next run takes the folder
        pass


def test_simulate_takes_over_an_empty_lock(tmp_path, capsys):
    config = _write(tmp_path, QUICK)
    out = tmp_path / "o"
    out.mkdir()
    (out / outputs.LOCK_NAME).write_bytes(b"")
    code, err = _run(["simulate", str(config), "--out", str(out), "--quiet"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "plot.png", "summary.json", "timeseries.csv"]


# --------------------------------------------------------------------------- signals

@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals need the main thread")
@pytest.mark.parametrize("signum, code, word", [(signal.SIGTERM, EXIT_TERMINATED, "terminated"),
                                                (signal.SIGINT, EXIT_INTERRUPTED, "interrupted"),
                                                (signal.SIGHUP, 129, "terminated")])  # it left the lock
def test_sigterm_exits_143_and_sigint_130_writing_nothing(tmp_path, capsys, monkeypatch, signum, code, word):
    import drilljax.cli as cli

    def signalled_run(config, out_dir, **kwargs):
        with outputs.output_set(out_dir) as tmp:
            (tmp / "summary.json").write_text("{}")
            os.kill(os.getpid(), signum)
            time.sleep(5)  # the signal arrives here
        raise AssertionError("not interrupted")

    monkeypatch.setattr(cli, "run_simulation", signalled_run)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # a test runner's worker may ignore it
    assert (EXIT_TERMINATED, EXIT_INTERRUPTED) == (128 + signal.SIGTERM, 128 + signal.SIGINT)
    config = _write(tmp_path, QUICK)
    try:
        exit_code, err = _run(["simulate", str(config), "--out", str(tmp_path / "o"), "--quiet"], capsys)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert exit_code == code and f"drilljax simulate: {word};" in err
    assert not (tmp_path / "o").exists()


def _catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (``/proc/PID/status``'s SigCgt mask)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    except OSError:
        pass
    return False


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc to see the handler installed")
@pytest.mark.parametrize("after_s", [1.0])
def test_sigterm_during_the_compile_or_the_run_exits_143_without_a_segfault(tmp_path, after_s):
    # "terminated" was printed and the process then died of SIGSEGV (exit 139) in the interpreter's
    # finalisation while XLA's threads still ran: 5 of 9 runs signalled in their first seconds. The signal
    # is sent once the command's handler is installed (before that the default action ends it, exit -15),
    # and after_s later: in the compile, then in the run.
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "drilljax", "simulate", "examples/lab_single_strong.toml",
                             "--set", "numerics.duration_s=60", "--out", str(out), "--quiet"],
                            cwd=Path(__file__).resolve().parents[1], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not _catches(proc.pid, signal.SIGTERM) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the command ended before its handler was seen"
    time.sleep(after_s)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert not out.exists() or not any(out.iterdir())
