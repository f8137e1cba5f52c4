"""Stability maps (issue 4): Table 4.1 as map cells, the WOB boundary, batch = loop, sharding,
resume, validation and the ``drilljax map`` command."""

import argparse
import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest
from helpers import preset_config

from drilljax import simulate, summary_dict
from drilljax._cli_map import add_map_command, parse_axis
from drilljax.config import ConfigError, load_config
from drilljax.maps import (
    SUMMARY_KEYS,
    MapResumeError,
    map_columns,
    mse_pa,
    plot_map,
    sidecar_path,
    stability_map,
    sweepable_keys,
)

WOB, OMEGA = "operation.wob_n", "operation.omega_rad_s"
FLOAT_KEYS = [k for k in SUMMARY_KEYS if k != "regime"]


# --------------------------------------------------------------------------- Table 4.1

@pytest.fixture(scope="module")
def table41_map():
    """Omega_o {10, 19.15, 21.28, 63.83} rad/s x WOB_o {30, 50, 76.9, 90} kN, 40 s per cell.

    Holds Table 4.1 sims 1-6 (sim 1: 63.83/76.9, sim 2: 21.28/76.9, sim 3: 19.15/76.9,
    sims 4-6: 21.28 at 30/50/90 kN) and the stick-slip speed 10 rad/s.
    """
    cfg = preset_config("table4.1-sim2", numerics__duration_s=40.0)
    return stability_map(cfg, (OMEGA, [10.0, 19.15, 21.28, 63.83]), (WOB, [30e3, 50e3, 76.9e3, 90e3]),
                         progress=False)


def _cell(frame, wob, omega):
    row = frame[(frame[WOB] == wob) & (frame[OMEGA] == omega)]
    assert len(row) == 1
    return row.iloc[0]


# Measured over 40 s (analysis window 20-40 s), dt = 1e-5, K = 1024, "surface":
# sim  Omega_o  WOB_o    regime                  severity  stick fraction
#  1   63.83    76.9 kN  steady                  0.0108    0
#  2   21.28    76.9 kN  steady                  0.0104    0
#  3   19.15    76.9 kN  torsional-oscillation   0.0846    0   (0.0627 over 30 s; 0.148 over 120 s)
#  4   21.28    30 kN    steady                  0.0101    0
#  5   21.28    50 kN    steady                  0.0102    0
#  6   21.28    90 kN    steady                  0.0105    0
#  -   10       76.9 kN  stick-slip+bit-bounce   1.405     0.183  (first stick at 4.88 s)
# "steady" holds the 1 % start kick (severity ~0.01, growing by 0.2-0.6 % per 10 s).
TABLE41_MEASURED = {
    1: (76.9e3, 63.83, "steady", 0.0108, 0.0),
    2: (76.9e3, 21.28, "steady", 0.0104, 0.0),
    # The growing torsional oscillation (severity >= 0.05) with the bit standing still axially
    # at times while it cuts: SPEC §6 ranks axial-stick-slip above torsional-oscillation.
    3: (76.9e3, 19.15, "axial-stick-slip", 0.0846, 0.0),
    4: (30e3, 21.28, "steady", 0.0101, 0.0),
    5: (50e3, 21.28, "steady", 0.0102, 0.0),
    6: (90e3, 21.28, "steady", 0.0105, 0.0),
}


@pytest.mark.parametrize("sim", sorted(TABLE41_MEASURED))
def test_table41_sims_as_map_cells(table41_map, sim):
    wob, omega, regime, severity, stick = TABLE41_MEASURED[sim]
    row = _cell(table41_map, wob, omega)
    assert row["regime"] == regime
    assert row["fault"] == ""
    assert row["stick_slip_severity"] == pytest.approx(severity, rel=0.05)
    assert row["stick_fraction"] == stick
    assert np.isnan(row["first_stick_time_s"])
    assert row["rop_m_s"] > 0 and row["mse_pa"] > 0


def test_lowering_omega_at_76_9_kn_goes_steady_then_growing_oscillation_then_stick_slip(table41_map):
    steady = _cell(table41_map, 76.9e3, 21.28)
    growing = _cell(table41_map, 76.9e3, 19.15)
    sticking = _cell(table41_map, 76.9e3, 10.0)
    assert steady["regime"] == "steady" and steady["stick_slip_severity"] < 0.011  # holds the 1 % kick
    assert growing["regime"] == "axial-stick-slip" and growing["stick_slip_severity"] >= 0.05
    assert growing["stick_fraction"] == 0 and growing["axial_stick_fraction"] > 0
    assert sticking["regime"].startswith("stick-slip")
    # Stick-slip at 10 rad/s is chaotic: the round-off of another XLA program (another loop
    # layout, measured) grows macroscopic within 2 s and moves the stick fraction from 0.183 to
    # 0.106. A range, not a value, is what the model determines here.
    assert 0.05 < sticking["stick_fraction"] < 0.35
    assert sticking["stick_slip_severity"] > 1.0 and sticking["first_stick_time_s"] < 10.0
    # "Growing": sim 3 over 30 s (window 15-30 s) is smaller than over 40 s (20-40 s), and both
    # exceed the 1 % kick many times over. 30 s is long enough to label it (0.0627 >= 0.05;
    # 20 s gives 0.0268 and 25 s 0.0426, still "steady").
    cfg = preset_config("table4.1-sim3", numerics__duration_s=30.0)
    short = summary_dict(simulate(cfg.params, cfg.settings).summary)
    assert short["regime"] in ("torsional-oscillation", "axial-stick-slip")
    assert short["stick_slip_severity"] == pytest.approx(0.0627, rel=0.05)
    assert 0.05 < short["stick_slip_severity"] < growing["stick_slip_severity"]


def test_oscillation_onset_between_19_15_and_21_28_at_every_table41_wob(table41_map):
    # The onset does not move with WOB: 19.15 rad/s oscillates and 21.28 holds at 30-90 kN.
    for wob in (30e3, 50e3, 76.9e3, 90e3):
        oscillating = _cell(table41_map, wob, 19.15)
        assert oscillating["stick_slip_severity"] >= 0.05 and oscillating["stick_fraction"] == 0
        assert oscillating["regime"] in ("torsional-oscillation", "axial-stick-slip")
        assert _cell(table41_map, wob, 21.28)["regime"] == "steady"
        assert _cell(table41_map, wob, 63.83)["regime"] == "steady"
        assert _cell(table41_map, wob, 10.0)["regime"].startswith("stick-slip")


# Lowest Omega_o [rad/s] on the grid 11, 12, ..., 16 at and above which no cell sticks (60 s per
# cell, stick judged over the window 30-60 s); None: no stick anywhere on the grid. Measured:
BOUNDARY_MEASURED = {10e3: None, 30e3: 12.0, 50e3: 14.0, 76.9e3: 15.0, 90e3: 16.0}


def test_lower_wob_moves_the_stick_slip_boundary_down(tmp_path):
    # Fig. 4.4's claim, "a decrease in the applied weight can eliminate stick slip", holds in this
    # model as a trend: from 90 to 30 kN the boundary falls by 4 rad/s, and at 10 kN (just above
    # the wearflat contact force a l sigma = 8.65 kN) nothing sticks at all. The onset of the
    # growing oscillation (19.15-21.28 rad/s) does not move, so at Table 4.1's 21.28 rad/s
    # (sims 4-6) no WOB sticks: there the model cannot show the claim. A finer and wider survey
    # is in docs/maps.md.
    cfg = preset_config("table4.1-sim2", numerics__duration_s=60.0)
    omegas = np.arange(11.0, 17.0)
    frame = stability_map(cfg, (OMEGA, omegas), (WOB, list(BOUNDARY_MEASURED)), progress=False)
    boundary = {}
    for wob in BOUNDARY_MEASURED:
        rows = frame[frame[WOB] == wob].sort_values(OMEGA)
        sticks = (rows["stick_fraction"] > 0).to_numpy() | (rows["fault"] != "").to_numpy()  # torsional stick
        hit = np.flatnonzero(sticks)
        boundary[wob] = None if hit.size == 0 else float(omegas[hit[-1] + 1]) if hit[-1] + 1 < omegas.size \
            else np.inf
    # At 10 kN nothing sticks torsionally; the bit does stand still axially at times (SPEC §6:
    # axial-stick-slip), just above the wearflat contact force.
    low = frame[frame[WOB] == 10e3]
    assert boundary[10e3] is None and (low["stick_fraction"] == 0).all()
    assert set(low["regime"]) <= {"steady", "axial-oscillation", "axial-stick-slip"}
    for wob, expected in BOUNDARY_MEASURED.items():
        if expected is not None:  # chaotic cells: allow one grid step on another CPU
            assert abs(boundary[wob] - expected) <= 1.0, (wob, boundary)
    assert boundary[30e3] + 2 <= boundary[90e3]
    values = [boundary[w] for w in (30e3, 50e3, 76.9e3, 90e3)]
    assert all(a <= b + 1 for a, b in zip(values, values[1:], strict=False))


# --------------------------------------------------------------------------- batch against loop

@pytest.mark.parametrize("strategy", ["map", "vmap"])
def test_map_cells_equal_single_simulate_runs(strategy):
    # The batched program is the single-trajectory one inside lax.map or vmap: XLA fuses it
    # differently, so results agree to round-off, not bit for bit. Measured over 2.5 s: the
    # cells that never stick within 3e-12 relative; once a bit sticks the dynamics are chaotic
    # and amplify it (6e-8 after 0.3 s of stick-slip), and a few steps with Omega ~ 0 change
    # sign (backward_rotation_fraction differs by ~4 of 125000 steps).
    cfg = preset_config("table4.1-sim2", numerics__duration_s=2.5)
    frame = stability_map(cfg, (OMEGA, [6.0, 19.15]), (WOB, [50e3, 76.9e3]), progress=False,
                          strategy=strategy, chunk_cells=4)
    assert list(frame.columns) == map_columns(OMEGA, WOB)
    # 6 rad/s bounces at 50 kN and sticks at 76.9 kN (from 2.16 s); 19.15 rad/s has not grown
    # past the 0.05 severity threshold within 2.5 s.
    assert list(frame["regime"]) == ["bit-bounce", "steady", "stick-slip+bit-bounce", "steady"]
    for _, row in frame.iterrows():
        one = cfg.replace({OMEGA: row[OMEGA], WOB: row[WOB]})
        s = summary_dict(simulate(one.params, one.settings).summary)
        assert row["regime"] == s["regime"]
        stuck = s["first_stick_time_s"] is not None
        for key in FLOAT_KEYS:
            want = np.nan if s.get(key) is None else s[key]  # tool_deflection_std_m: variant 2 only
            if key in ("stick_fraction", "bit_bounce_fraction", "first_stick_time_s"):
                np.testing.assert_array_equal(row[key], want, err_msg=key)
            elif stuck and key == "backward_rotation_fraction":
                np.testing.assert_allclose(row[key], want, atol=1e-4, err_msg=key)
            else:
                # The WOB's spread is set by its spikes (to 1 MN in stick-slip): round-off grows more.
                loose = 1e-4 if key in ("wob_std_n", "axial_severity") else 1e-6  # measured 1.3e-5
                np.testing.assert_allclose(row[key], want, rtol=loose if stuck else 1e-9, atol=1e-15,
                                           err_msg=key)
        area = np.pi * one.params.radius_m**2
        if row["rop_m_s"] > 0:
            assert row["mse_pa"] == pytest.approx(row["wob_n"] / area + row[OMEGA] * row["tob_nm"] /
                                                  (area * row["rop_m_s"]), rel=1e-14)
        else:  # the 6 rad/s, 50 kN cell backs out over its window (ROP < 0): MSE undefined
            assert np.isnan(row["mse_pa"])


def test_mse_is_teale_and_undefined_without_penetration():
    a = 0.108
    area = np.pi * a**2
    got = mse_pa([7.69e4, 7.69e4, 7.69e4], [3500.0, 3500.0, 3500.0], 21.28, [0.03, 0.0, -0.01], a)
    assert got[0] == pytest.approx(7.69e4 / area + 21.28 * 3500.0 / (area * 0.03), rel=1e-14)
    assert np.isnan(got[1]) and np.isnan(got[2])


# --------------------------------------------------------------------------- sharding

SHARD_GRID = ((OMEGA, [6.0, 12.0, 21.28]), (WOB, [30e3, 76.9e3, 90e3]))
SHARD_SCRIPT = textwrap.dedent(f"""
    import sys
    import drilljax, jax
    from drilljax.config import load_config
    from drilljax.maps import stability_map
    if len(sys.argv) > 2:  # one of two processes, one CPU device each, JAX's distributed runtime
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=sys.argv[2], num_processes=2,
                                   process_id=int(sys.argv[3]))
        assert jax.process_count() == 2 and len(jax.local_devices()) == 1
    assert len(jax.devices()) in (2, 4), jax.devices()
    cfg = load_config({{"preset": "table4.1-sim2"}}, {{"numerics.duration_s": 5.0}})
    stability_map(cfg, {SHARD_GRID[0]!r}, {SHARD_GRID[1]!r}, out_csv=sys.argv[1], progress=False,
                  chunk_cells=4)
""")


def _env(devices: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "DRILLJAX_CPU_DEVICES")}
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return env


@pytest.fixture(scope="module")
def one_device_csv(tmp_path_factory):
    """The 3 x 3 shard grid over 5 s on one CPU device: stick-slip, bounce and steady cells."""
    cfg = preset_config("table4.1-sim2", numerics__duration_s=5.0)
    path = tmp_path_factory.mktemp("one") / "map.csv"
    frame = stability_map(cfg, *SHARD_GRID, out_csv=path, progress=False, devices=1)
    assert "stick-slip" in " ".join(frame["regime"])  # chaotic cells: the strictest comparison
    return path


def test_four_forced_cpu_devices_give_the_same_csv_as_one(tmp_path, one_device_csv):
    # The test process has already initialised its devices: four need a fresh process.
    four = tmp_path / "map.csv"
    subprocess.run([sys.executable, "-c", SHARD_SCRIPT, str(four)], check=True, env=_env(4), timeout=300)
    assert four.read_text() == one_device_csv.read_text()
    assert json.loads(sidecar_path(four).read_text()) == json.loads(sidecar_path(one_device_csv).read_text())


def test_two_processes_with_jax_distributed_give_the_same_csv(tmp_path, one_device_csv):
    # The multi-host path (docs/maps.md) on one machine: two processes, one CPU device each,
    # jax.distributed.initialize; process 0 writes the CSV.
    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        port = sock.getsockname()[1]
    out = tmp_path / "map.csv"
    procs = [subprocess.Popen([sys.executable, "-c", SHARD_SCRIPT, str(out), f"localhost:{port}", str(i)],
                              env=_env(1), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(2)]
    try:
        logs = [p.communicate(timeout=300)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert [p.returncode for p in procs] == [0, 0], logs
    assert out.read_text() == one_device_csv.read_text()


def test_results_do_not_depend_on_chunk_size():
    cfg = preset_config("table4.1-sim2", numerics__duration_s=5.0)
    args = ((OMEGA, [6.0, 12.0, 21.28]), (WOB, [30e3, 76.9e3]))
    a = stability_map(cfg, *args, progress=False, chunk_cells=1)
    b = stability_map(cfg, *args, progress=False, chunk_cells=1000)
    assert a.equals(b)


# --------------------------------------------------------------------------- chunks and resume

GRID = ((OMEGA, [10.0, 15.0, 21.28]), (WOB, [30e3, 50e3, 76.9e3, 90e3]))


class _Crash(RuntimeError):
    pass


@pytest.fixture(scope="module")
def reference_csv(tmp_path_factory):
    cfg = preset_config("table4.1-sim2", numerics__duration_s=1.0)
    path = tmp_path_factory.mktemp("ref") / "map.csv"
    frame = stability_map(cfg, *GRID, out_csv=path, progress=False, chunk_cells=4)
    return cfg, path, frame


def test_crash_after_one_chunk_then_resume_gives_the_same_csv(tmp_path, reference_csv):
    cfg, ref, ref_frame = reference_csv
    path = tmp_path / "map.csv"

    def crash(done, total):
        raise _Crash(f"after {done} of {total}")

    with pytest.raises(_Crash):
        stability_map(cfg, *GRID, out_csv=path, progress=False, chunk_cells=4, on_chunk=crash)
    assert len(path.read_text().splitlines()) == 1 + 4  # header and the first chunk, complete
    calls = []
    frame = stability_map(cfg, *GRID, out_csv=path, progress=False, chunk_cells=4,
                          on_chunk=lambda done, total: calls.append(done))
    assert calls == [8, 12]  # only the missing cells ran
    assert path.read_text() == ref.read_text()
    assert frame.equals(ref_frame)


def test_truncated_last_line_is_ignored_and_recomputed(tmp_path, reference_csv):
    cfg, ref, ref_frame = reference_csv
    path = tmp_path / "map.csv"
    lines = ref.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:6]) + lines[6][: len(lines[6]) // 2])  # header, 5 rows, half a row
    sidecar_path(path).write_text(sidecar_path(ref).read_text())
    calls = []
    frame = stability_map(cfg, *GRID, out_csv=path, progress=False, chunk_cells=4,
                          on_chunk=lambda done, total: calls.append(done))
    assert calls == [9, 12]
    assert path.read_text() == ref.read_text()
    assert frame.equals(ref_frame)
    # A complete map is read back, not recomputed.
    again = stability_map(cfg, *GRID, out_csv=path, progress=False, on_chunk=lambda *a: calls.append(-1))
    assert calls == [9, 12] and again.equals(ref_frame)


def test_resume_refuses_another_map(tmp_path, reference_csv):
    cfg, ref, _ = reference_csv
    path = tmp_path / "map.csv"
    path.write_text(ref.read_text())
    with pytest.raises(MapResumeError, match="no map.meta.json"):
        stability_map(cfg, *GRID, out_csv=path, progress=False)
    sidecar_path(path).write_text(sidecar_path(ref).read_text())
    with pytest.raises(MapResumeError, match=r"numerics\.duration_s \(1\.0 -> 2\.0\)"):
        stability_map(cfg.replace({"numerics.duration_s": 2.0}), *GRID, out_csv=path, progress=False)
    with pytest.raises(MapResumeError, match="values differ"):
        stability_map(cfg, (OMEGA, [10.0, 15.0, 22.0]), GRID[1], out_csv=path, progress=False)
    with pytest.raises(MapResumeError, match="x key"):
        stability_map(cfg, GRID[1], GRID[0], out_csv=path, progress=False)
    assert path.read_text() == ref.read_text()  # refusals leave the file alone


def test_frame_layout_and_plot(reference_csv, table41_map):
    _, path, frame = reference_csv
    assert list(frame.columns) == map_columns(OMEGA, WOB)
    assert path.read_text().splitlines()[0] == ",".join(map_columns(OMEGA, WOB))
    assert len(frame) == 12 and list(frame[OMEGA][:3]) == [10.0, 15.0, 21.28]  # y outer, x inner
    assert set(frame["fault"]) == {""} and (frame["variant"] == 1).all()
    fig = plot_map(table41_map, OMEGA, WOB)
    regime_ax, severity_ax = fig.axes[:2]
    assert regime_ax.get_xlabel() == "Ω_o [rad/s]" and regime_ax.get_ylabel() == "WOB_o [kN]"
    marked = {t.get_text() for t in regime_ax.texts}
    assert marked == {f"sim {k}" for k in range(1, 7)}
    assert regime_ax.get_legend() is not None and severity_ax.collections
    # No two labels overlap (sims 2 and 3 share WOB_o, 2.13 rad/s apart: "sim 3" hid "sim 2").
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in (regime_ax, severity_ax):
        boxes = [t.get_window_extent(renderer) for t in ax.texts if t.get_text().startswith("sim ")]
        assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:]), ax.get_title()
    # Near the right edge a label goes left of its point, inside the axes (sim 1 at 63.83 rad/s
    # on a grid that ends at 65 rad/s ran past the frame).
    edge = pd.concat([table41_map, table41_map[table41_map[OMEGA] == 63.83].assign(**{OMEGA: 65.0})])
    fig = plot_map(edge, OMEGA, WOB)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes[:2]:
        frame_box = ax.get_window_extent(renderer)
        boxes = [t.get_window_extent(renderer) for t in ax.texts if t.get_text().startswith("sim ")]
        assert boxes and all(frame_box.x0 <= b.x0 and b.x1 <= frame_box.x1 for b in boxes), ax.get_title()


def test_map_cells_stop_at_the_simulated_range_and_every_regime_has_its_own_colour():
    # Coarse cells painted regimes half a step beyond the simulated values, "steady" and
    # "axial-oscillation" were two greens, and a lab rig's 1.3-2.3 kN weights read in kN.
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb

    from drilljax import REGIMES
    from drilljax.maps import axis_unit

    xs, ys = [8.0, 13.0, 24.0], [30e3, 60e3, 90e3]
    rows = [{OMEGA: x, WOB: y, "regime": REGIMES[(i + 3 * j) % len(REGIMES)], "fault": "",
             "stick_slip_severity": 0.1 * i, "variant": 1}
            for j, y in enumerate(ys) for i, x in enumerate(xs)]
    fig = plot_map(pd.DataFrame(rows), OMEGA, WOB)
    regime_ax = fig.axes[0]
    assert regime_ax.get_xlim() == (8.0, 24.0) and regime_ax.get_ylim() == (30.0, 90.0)
    mesh = regime_ax.collections[0]
    corners = mesh.get_coordinates()  # (ny + 1, nx + 1, 2): the cell edges
    assert corners[..., 0].min() == 8.0 and corners[..., 0].max() == 24.0
    assert corners[0, :, 0].tolist() == [8.0, 10.5, 18.5, 24.0]  # midpoints inside, the range's ends outside
    assert corners[..., 1].min() == 30.0 and corners[..., 1].max() == 90.0
    colours = {h.get_label().removesuffix(" (none)"): to_rgb(h.get_facecolor())
               for h in regime_ax.get_legend().legend_handles}
    assert set(REGIMES) <= set(colours) and len(set(colours.values())) == len(colours)
    plt.close(fig)
    assert axis_unit("operation.applied_weight_n", [1300.0, 2300.0]) == ("applied weight [N]", 1.0)
    assert axis_unit("operation.wob_n", [30e3, 90e3]) == ("WOB_o [kN]", 1e-3)
    assert axis_unit("operation.applied_weight_n") == ("applied weight [kN]", 1e-3)  # no values: by the suffix


# --------------------------------------------------------------------------- validation

@pytest.mark.parametrize("x, message", [
    (("numerics.history_cells", [512, 1024]), "static setting"),
    (("numerics.dt_s", [1e-5, 2e-5]), "static setting"),
    (("operation.wob", [1.0, 2.0]), "did you mean operation.wob_n"),
    (("operation.applied_weight_n", [1e3, 2e3]), "applies to variant 2 only"),
    ((WOB, [3e4, -1.0]), "operation.wob_n = -1 N .* out of range"),
    ((WOB, [3e4, np.nan]), "finite"),
    ((WOB, []), "non-empty"),
    ((WOB, [3e4, 3e4]), "distinct"),
    ((OMEGA, [10.0, 80.0]), "numerics.history_cells"),  # the history rule at the largest Omega_o
])
def test_bad_axes_are_refused_before_compute(x, message):
    cfg = preset_config("table4.1-sim2", numerics__duration_s=1.0)
    with pytest.raises(ConfigError, match=message):
        stability_map(cfg, x, ("rock.sigma_pa", [2e6, 3e6]), progress=False,
                      on_chunk=lambda *a: pytest.fail("computed"))


def test_corners_are_validated():
    # Each value alone is valid, but applied weight 100 N with W_bot 150 N is not.
    cfg = preset_config("lab-single-strong", numerics__duration_s=0.02)
    with pytest.raises(ConfigError, match="corner.*applied_weight_n"):
        stability_map(cfg, ("operation.applied_weight_n", [100.0, 2000.0]),
                      ("rig.weight_bottom_n", [50.0, 150.0]), progress=False)


def test_other_pairs_sweep_the_same_way():
    assert {"rock.epsilon_pa", "rock.sigma_pa", "bit.wearflat_length_m", "rock.zeta"} <= \
        set(sweepable_keys(1))
    assert {"rig.tool_stiffness_n_m", "operation.applied_weight_n"} <= set(sweepable_keys(2))
    lab = preset_config("lab-single-strong", numerics__duration_s=0.05)
    frame = stability_map(lab, ("rig.tool_stiffness_n_m", [2e5, 6e5]),
                          ("operation.applied_weight_n", [1500.0, 2000.0]), progress=False)
    assert (frame["variant"] == 2).all() and set(frame["fault"]) == {""}
    assert frame.groupby("operation.applied_weight_n")["rop_m_s"].mean().is_monotonic_increasing


# --------------------------------------------------------------------------- CLI

def _main(argv):
    parser = argparse.ArgumentParser(prog="drilljax")
    add_map_command(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_parse_axis():
    key, values = parse_axis("operation.wob_n=30000:90000:4")
    assert key == WOB and list(values) == [30e3, 50e3, 70e3, 90e3]
    assert list(parse_axis("rock.zeta=1.1:1.1:1")[1]) == [1.1]


@pytest.mark.parametrize("x, message", [
    ("operation.wob_n=1:2", "expected LO:HI:N"),
    ("operation.wob_n", "expected KEY=LO:HI:N"),
    ("operation.wob_n=a:2:3", "must be numbers"),
    ("operation.wob_n=1:2:0", "N = 0 must be >= 1"),
    ("operation.wob_n=1:2:1", "N = 1 needs LO = HI"),
    ("operation.wob_n=1:2:2.5", "N must be an integer"),
    ("operation.wobn=1:2:3", "did you mean operation.wob_n"),
    ("numerics.history_cells=512:1024:2", "static setting"),
    ("operation.wob_n=-10:10:3", "operation.wob_n = -10 N .*out of range"),
    # a 1e8-value axis spent minutes in the per-value checks
    ("operation.wob_n=30000:90000:100000000", "more than 10,000"),
])
def test_cli_refuses_bad_arguments_before_compute(tmp_path, capsys, x, message):
    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "table4.1-sim2"\n')
    out = tmp_path / "never"
    assert _main(["map", str(cfg), "--x", x, "--y", "operation.omega_rad_s=10:20:3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("drilljax map: ")
    import re

    assert re.search(message, err), err
    assert not out.exists()


def test_cli_refuses_config_errors(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "table4.1-sim2"\n')
    out = tmp_path / "never"
    assert _main(["map", str(cfg), "--x", "operation.wob_n=3e4:9e4:2", "--y", "operation.omega_rad_s=10:20:2",
                  "--set", "numerics.duration=2", "--out", str(out)]) == 2
    assert "numerics.duration_s" in capsys.readouterr().err and not out.exists()
    assert _main(["map", str(tmp_path / "missing.toml"), "--x", "operation.wob_n=3e4:9e4:2",
                  "--y", "operation.omega_rad_s=10:20:2", "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err


def test_cli_writes_csv_and_png_and_resumes(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "table4.1-sim2"\n[numerics]\nduration_s = 1.0\n')
    out = tmp_path / "out"
    argv = ["map", str(cfg), "--x", "operation.wob_n=30000:90000:3", "--y", "operation.omega_rad_s=10:20:2",
            "--out", str(out), "--quiet"]
    assert _main(argv) == 0
    assert (out / "map.png").stat().st_size > 10_000
    assert sorted(p.name for p in out.iterdir()) == ["map.csv", "map.meta.json", "map.png"]
    text = (out / "map.csv").read_text()
    assert len(text.splitlines()) == 1 + 6
    assert "cells" in capsys.readouterr().out
    assert _main(argv) == 0 and (out / "map.csv").read_text() == text  # resumed: nothing to do
    assert _main(argv[:-1] + ["--set", "numerics.duration_s=2", "--quiet"]) == 2  # another map
    assert "belongs to another map" in capsys.readouterr().err


def test_cli_distributed_two_processes_process_0_writes(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.5\n')
    axes = ["--x", "operation.wob_n=30000:90000:3", "--y", "operation.omega_rad_s=10:20:2"]
    script = textwrap.dedent("""
        import argparse, sys
        import drilljax
        from drilljax._cli_map import add_map_command
        parser = argparse.ArgumentParser(prog="drilljax")
        add_map_command(parser.add_subparsers(dest="command", required=True))
        args = parser.parse_args(sys.argv[1:])
        sys.exit(args.func(args))
    """)
    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        port = sock.getsockname()[1]
    out = tmp_path / "out"
    procs = [subprocess.Popen([sys.executable, "-c", script, "map", str(cfg), *axes, "--out", str(out), "--quiet",
                               "--distributed", "--coordinator", f"localhost:{port}", "--num-processes", "2",
                               "--process-id", str(i)],
                              env=_env(1), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(2)]
    try:
        logs = [p.communicate(timeout=300)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert [p.returncode for p in procs] == [0, 0], logs
    assert "cells" in logs[0] and "cells" not in logs[1]  # process 0 reports, the other only computes
    assert sorted(p.name for p in out.iterdir()) == ["map.csv", "map.meta.json", "map.png"]
    single = tmp_path / "single"
    assert _main(["map", str(cfg), *axes, "--out", str(single), "--quiet"]) == 0
    assert (out / "map.csv").read_text() == (single / "map.csv").read_text()


def test_a_lab_map_sees_the_axial_instability_and_plots_any_metric(tmp_path, capsys):
    # The lab rig's instability is axial: a map labelled by Omega and d <= 0 alone called every
    # cell of this grid "steady" while the bit stood still axially at times (SPEC §6).
    out = tmp_path / "lab"
    argv = ["map", "examples/lab_single_strong.toml", "--set", "numerics.duration_s=2",
            "--x", "operation.omega_rad_s=10:30:2", "--y", "operation.applied_weight_n=1300:2300:2",
            "--metric", "axial_severity", "--out", str(out), "--quiet"]
    from pathlib import Path

    import pandas as pd

    here = os.getcwd()
    os.chdir(Path(__file__).resolve().parents[1])
    try:
        assert _main(argv) == 0
        frame = pd.read_csv(out / "map.csv")
        assert {"axial_severity", "axial_stick_fraction", "wob_std_n", "tool_deflection_std_m"} <= set(frame)
        assert (frame["regime"] != "steady").any()
        assert set(frame["regime"]) <= {"steady", "axial-oscillation", "axial-stick-slip"}
        assert (out / "map.png").stat().st_size > 10_000
        assert _main(argv[:-5] + ["--metric", "nope", "--out", str(tmp_path / "x")]) == 2
        assert "--metric 'nope'" in capsys.readouterr().err and not (tmp_path / "x").exists()
    finally:
        os.chdir(here)
    from drilljax.maps import plot_map

    fig = plot_map(frame, "operation.omega_rad_s", "operation.applied_weight_n", metric="wob_std_n")
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "wob_std_n [N]" in labels
    assert labels[0] == "applied weight [N]"  # the lab rig's 1.3-2.3 kN weights in N


def test_map_grid_pivots_a_metric_onto_the_swept_axes(table41_map):
    from drilljax.maps import map_grid

    xs, ys, z = map_grid(table41_map, "stick_slip_severity")
    assert list(xs) == [10.0, 19.15, 21.28, 63.83] and list(ys) == [30e3, 50e3, 76.9e3, 90e3]
    for _, row in table41_map.iterrows():
        i, j = list(xs).index(row[OMEGA]), list(ys).index(row[WOB])
        assert z[j, i] == row["stick_slip_severity"]
    with pytest.raises(KeyError, match="not a column"):
        map_grid(table41_map, "severity")


@pytest.mark.parametrize("extra, fragment", [
    (["--distributed", "--num-processes", "2", "--process-id", "5"], "--process-id 5: must be in 0..1"),
    (["--distributed", "--num-processes", "0"], "--num-processes 0"),
    (["--process-id", "0"], "needs --distributed"),
])
def test_bad_multi_host_arguments_are_refused_before_anything_starts(tmp_path, capsys, extra, fragment):
    from drilljax.cli import main

    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.5\n')
    code = main(["map", str(cfg), "--x", "operation.wob_n=30000:90000:3", "--y", "operation.omega_rad_s=10:20:2",
                 "--out", str(tmp_path / "m"), *extra])
    assert code == 2
    assert fragment in capsys.readouterr().err
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("value", ["abc", "0", "-2"])
def test_a_bad_cpu_device_count_is_one_line_at_import(value):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["DRILLJAX_CPU_DEVICES"] = value
    done = subprocess.run([sys.executable, "-c", "import drilljax"], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode != 0
    assert f"DRILLJAX_CPU_DEVICES = {value!r}" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_second_map_into_a_folder_being_written_is_refused_and_a_dead_writers_lock_taken_over(tmp_path, capsys):
    # Two maps appending to one map.csv interleaved their chunks (18 rows for 9 cells).
    from drilljax.cli import main

    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.2\n')
    out = tmp_path / "m"
    out.mkdir()
    args = ["map", str(cfg), "--x", "operation.wob_n=30000:90000:3", "--y", "operation.omega_rad_s=10:20:2",
            "--out", str(out), "--quiet"]
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / ".drilljax.lock").write_text(str(holder.pid))  # a live writer
        assert main(args) == 2
        err = capsys.readouterr().err
        assert f"pid {holder.pid}" in err and "writing there" in err
        assert not (out / "map.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    # the writer is gone (killed): its lock is stale and taken over
    assert main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "map.csv", "map.meta.json", "map.png"]
    assert len(pd.read_csv(out / "map.csv")) == 6


def test_the_map_and_simulate_bars_print_their_last_line_once(tmp_path, capsys):
    # In a log (no terminal to overwrite the line) the 100 % line appeared twice.
    from drilljax.cli import main

    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.2\n')
    assert main(["map", str(cfg), "--x", "operation.wob_n=30000:90000:3", "--y", "operation.omega_rad_s=10:20:2",
                 "--out", str(tmp_path / "m")]) == 0
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "s")]) == 0
    lines = capsys.readouterr().err.replace("\r", "\n").splitlines()
    assert sum("map: 100%" in line for line in lines) == 1
    assert sum("simulate: 100%" in line for line in lines) == 1


def test_a_map_of_more_than_a_million_cells_is_refused_before_the_per_value_checks():
    from drilljax.maps import validate_grid

    cfg = load_config({"preset": "table4.1-sim2"})
    with pytest.raises(ConfigError, match="2,000 x 1,000 = 2,000,000 cells, more than 1,000,000"):
        validate_grid(cfg, ("operation.wob_n", np.linspace(3e4, 9e4, 2000)),
                      ("operation.omega_rad_s", np.linspace(5, 20, 1000)))
