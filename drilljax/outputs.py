"""Atomic output writing: every file goes to a temporary sibling, then is renamed.

A crash or an error mid-write never leaves a half-written CSV, JSON or PNG behind:
either the old file (or none) or the complete new one is there.

A command's outputs are a set (:func:`output_set`), labelled with the command that wrote it in the
folder's :data:`SET_MARKER` (``.drilljax-set``: the command and the set's files). A command refuses a
folder that holds another command's set (:class:`OutputClash`) unless forced (``--force``), and a set
replaces the earlier set of its folder whole: its files, and the earlier set's files it does not
write again. The command line names the command for every set written while it runs
(:func:`command_scope`); a library call may pass it, or write an unlabelled set as before.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import io
import json
import math
import os
import stat
import tempfile
from pathlib import Path

# In the names of this module's temporary files and folders, so that a later run can tell
# its own debris (left by SIGKILL or a power cut) from a user's files.
TEMP_MARK = "drilljax-tmp-"


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{TEMP_MARK}", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); give it the permissions open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_json(path, data) -> Path:
    """JSON with NaN/inf written as null (strict JSON readers reject NaN)."""
    return write_text(path, json.dumps(_json_safe(data), indent=2, sort_keys=False) + "\n")


def write_csv(path, frame) -> Path:
    """A pandas DataFrame as CSV (no index), atomically."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.10g")
    return Path(path)


def render_figure(figure, dpi: int = 120, fmt: str = "png") -> bytes:
    """A matplotlib figure as the bytes of an image file: the one place figures are rendered (120 dpi,
    tight bounding box), for :func:`save_figure` and for output sets built in memory first."""
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=dpi, bbox_inches="tight", format=fmt)
    return buffer.getvalue()


def save_figure(path, figure, dpi: int = 120) -> Path:
    """A figure as an image file (format from the suffix, default PNG), atomically."""
    data = render_figure(figure, dpi, Path(path).suffix.lstrip(".") or "png")
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)


def unwritable_reason(out_dir) -> str | None:
    """Why ``out_dir`` could not receive a command's outputs, or None if it can.

    Checked before any compute (a run that cannot save its results should not start):
    an empty name, a path through a file, a symbolic link to nothing, or a folder (or, where
    it does not exist yet, its nearest existing parent) without write and search permission.
    Only the folder itself needs them: an output set's temporary files live inside it.
    """
    if str(out_dir).strip() == "":
        return "the output folder is empty; give a folder name"
    path = Path(out_dir).absolute()
    probe = path
    while not probe.exists():
        if probe.is_symlink():  # mkdir would fail on it with a bare "File exists"
            return (f"{probe} is a symbolic link to {os.readlink(probe)}, which does not exist"
                    + ("" if probe == path else f" (a parent of {path})")
                    + "; create the folder it points to, remove the link, or choose another --out")
        if probe.parent == probe:
            return f"{path}: no existing parent folder"
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a folder (a file)" + ("" if probe == path else f", and a parent of {path}")
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"{probe} is not writable" + ("" if probe == path else f" (the nearest existing parent of {path})")
    return None


class OutputBusy(RuntimeError):
    """Another writer holds the output folder."""


class OutputClash(OutputBusy):
    """The output folder holds another command's output set (:data:`SET_MARKER`); ``--force`` replaces it."""


# ---------------------------------------------------------------- which command's set a folder holds

SET_MARKER = ".drilljax-set"
# The command writing, and whether it may replace another command's set: set by the command line
# around a command's run (command_scope), read by output_set and output_claim.
_COMMAND = contextvars.ContextVar("drilljax_output_command", default=(None, False))


@contextlib.contextmanager
def command_scope(command: str | None, *, force: bool = False):
    """Label every output set written in the block as ``command``'s (``drilljax.cli.main`` wraps each
    command's run in it); ``force``: it may replace another command's set."""
    token = _COMMAND.set((command, bool(force)))
    try:
        yield
    finally:
        _COMMAND.reset(token)


def _resolve(command, force):
    scope_command, scope_force = _COMMAND.get()
    return (scope_command if command is None else command), (scope_force if force is None else bool(force))


def _safe_name(name) -> bool:
    """A plain file name of a set (no folder part, no lock, marker or temporary)."""
    return (isinstance(name, str) and name not in ("", ".", "..") and Path(name).name == name and "/" not in name
            and "\\" not in name and name not in (SET_MARKER, LOCK_NAME) and TEMP_MARK not in name)


def read_set_marker(out_dir) -> dict | None:
    """``{"command": name, "files": [...]}`` of the set in ``out_dir``, or None: no marker (no set, or one
    written before sets were labelled, or by a library call), or one that cannot be read."""
    marker = Path(out_dir) / SET_MARKER
    try:
        if not marker.is_file():  # absent, or a FIFO that would block the read
            return None
        data = json.loads(marker.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("command"), str):
        return None
    files = data.get("files")
    return {"command": data["command"], "files": [f for f in files if _safe_name(f)] if isinstance(files, list) else []}


def clash_reason(out_dir, command: str | None = None, force: bool | None = None) -> str | None:
    """Why ``command`` may not write into ``out_dir`` (another command's set is there, and no ``force``),
    or None. ``command`` and ``force`` default to the :func:`command_scope`'s."""
    command, force = _resolve(command, force)
    marker = read_set_marker(out_dir)
    if command is None or force or marker is None or marker["command"] == command:
        return None
    files = ", ".join(marker["files"][:6]) + (", ..." if len(marker["files"]) > 6 else "")
    return (f"{out_dir} holds the output set of `drilljax {marker['command']}` ({files or 'its files'}; named in "
            f"{SET_MARKER}); writing `drilljax {command}`'s outputs there would mix the two: choose another --out "
            f"(each command's default is its own folder), or give --force to replace that set")


def refuse_clash(out_dir, command: str | None = None, force: bool | None = None) -> None:
    """Raise :class:`OutputClash` with :func:`clash_reason`'s message, if any."""
    reason = clash_reason(out_dir, command, force)
    if reason is not None:
        raise OutputClash(reason)


def _marker_text(command: str, files) -> str:
    return json.dumps({"command": command, "files": sorted(files),
                       "note": f"the output set of `drilljax {command}`; another command refuses this folder "
                               "unless given --force"}, indent=2) + "\n"


@contextlib.contextmanager
def output_claim(out_dir, files, *, command: str | None = None, force: bool | None = None):
    """Label ``out_dir`` as ``command``'s for a command that writes its files into it as it goes (a map's
    CSV grows chunk by chunk, and a rerun resumes it), not as one :func:`output_set`.

    Under the folder's lock: refused (:class:`OutputClash`) if another command's set is there and not
    ``force``; a forced one's files are moved aside, removed if the block succeeds and put back if it
    fails. The marker naming ``files`` is written first, so that an interrupted run's files are labelled
    too; it is taken back if the block fails before any of ``files`` exists.
    """
    import shutil

    out_dir = Path(out_dir)
    command, force = _resolve(command, force)
    with folder_lock(out_dir):
        if command is None:
            yield out_dir
            return
        refuse_clash(out_dir, command, force)
        marker = out_dir / SET_MARKER
        previous = read_set_marker(out_dir)
        old_marker = marker.read_bytes() if previous is not None else None
        aside = None
        if previous is not None and previous["command"] != command:  # forced: the other set goes
            aside = Path(tempfile.mkdtemp(prefix=f".old.{TEMP_MARK}", dir=out_dir))
            for name in previous["files"]:
                if os.path.lexists(out_dir / name) and not (out_dir / name).is_dir():
                    os.replace(out_dir / name, aside / name)
        try:
            write_text(marker, _marker_text(command, files))
            yield out_dir
        except BaseException:
            if aside is not None:
                for item in aside.iterdir():
                    with contextlib.suppress(OSError):
                        os.replace(item, out_dir / item.name)
            if aside is not None or not any(os.path.lexists(out_dir / name) for name in files):
                with contextlib.suppress(OSError):
                    if old_marker is None:
                        marker.unlink()
                    else:
                        with atomic_path(marker) as tmp:
                            tmp.write_bytes(old_marker)
            raise
        finally:
            if aside is not None:
                shutil.rmtree(aside, ignore_errors=True)


_HELD: set = set()  # output folders whose lock this process holds
LOCK_NAME = ".drilljax.lock"


@contextlib.contextmanager
def folder_lock(out_dir):
    """Hold ``out_dir/.drilljax.lock`` while the block runs: one writer per output folder.

    The lock holds its owner's pid and start time from the moment it exists (:func:`_take_lock`). A
    live owner's lock raises ``OutputBusy`` naming its pid; a stale one is taken over: its pid no
    longer runs (a killed writer), runs a process started at another time (the pid reused), or it
    holds no pid at all (0 bytes, text). The folder is
    created. Re-entrant within a process. On taking it, a killed writer's temporary files are
    removed.
    """
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    key = out_dir.resolve()
    if key in _HELD:  # this process holds it already (a command locks before its compute)
        yield out_dir
        return
    lock = out_dir / LOCK_NAME
    try:
        _take_lock(lock)
    except BaseException:
        if created:
            with contextlib.suppress(OSError):  # a refused or failed run leaves no empty folder behind
                out_dir.rmdir()
        raise
    _remove_debris(out_dir)
    _HELD.add(key)
    try:
        yield out_dir
    finally:
        _HELD.discard(key)
        if _lock_pid(lock) == os.getpid():  # never another's lock, had ours been taken over
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()
        if created:
            with contextlib.suppress(OSError):  # a failed first run leaves no empty folder behind
                out_dir.rmdir()


def _process_start(pid: int):
    """The start time of process ``pid`` in clock ticks since boot (``/proc/PID/stat``, field 22), as text;
    None where the system does not say (no /proc) or no such process runs. With the pid it names one
    process for the machine's uptime: a pid the system gave to another process since is not the owner."""
    try:
        with open(f"/proc/{int(pid)}/stat", "rb") as fh:
            stat = fh.read().decode("ascii", "replace")
    except (OSError, ValueError, OverflowError):
        return None
    fields = stat[stat.rfind(")") + 2:].split()  # after the command name, which may hold spaces
    return fields[19] if len(fields) > 19 and fields[19].isdigit() else None


def _owner_text() -> str:
    """What a lock holds: this process's pid and, where the system gives it, its start time."""
    start = _process_start(os.getpid())
    return f"{os.getpid()} {start}" if start else str(os.getpid())


def _lock_owner(lock: Path):
    """(pid, start time or None) that a lock file holds; None if it holds no pid (0 bytes, text) or is gone."""
    try:
        text = lock.read_text(errors="replace").strip()
    except FileNotFoundError:
        return None
    parts = text.split(" ")
    if not (1 <= len(parts) <= 2 and all(p.isascii() and p.isdigit() for p in parts) and int(parts[0]) > 0):
        return None
    return int(parts[0]), (parts[1] if len(parts) == 2 else None)


def _lock_pid(lock: Path):
    """The pid a lock file holds; None if it holds none (0 bytes, text) or is gone."""
    owner = _lock_owner(lock)
    return None if owner is None else owner[0]


def _owner_runs(owner) -> bool:
    """Whether the lock's owner still runs: its pid does and, where both are known, started when the lock says
    (a pid reused by another process since does not hold the lock)."""
    pid, start = owner
    if not _pid_runs(pid):
        return False
    now = _process_start(pid) if start is not None else None
    return start is None or now is None or now == start


def _pid_runs(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it runs, as another user
        return True
    except OverflowError:  # a pid no system has
        return False
    return True


def _take_lock(lock: Path) -> None:
    """Create ``lock`` holding this process's pid, atomically, or raise ``OutputBusy``.

    The pid is written to a temporary file first, which is then hard-linked as the lock: the
    link either fails (a lock exists) or makes a lock that already holds the pid, so a full
    disk or a kill can never leave an empty lock behind. A stale lock is renamed aside before
    it is removed, and put back if it no longer holds what was judged stale, so that a process
    taking over a stale lock does not remove the fresh one another took meanwhile.
    """
    for _ in range(4):
        fd, tmp = tempfile.mkstemp(prefix=f"{lock.name}.{TEMP_MARK}", dir=lock.parent)
        try:
            try:
                with os.fdopen(fd, "w") as fh:
                    fh.write(_owner_text())
            except OSError as err:  # a full disk: name what could not be written
                raise OSError(err.errno, f"cannot write the lock {lock.name}: {err.strerror}",
                              str(lock.parent)) from None
            os.chmod(tmp, 0o644)
            try:
                os.link(tmp, lock)
                return
            except FileExistsError:
                pass
            except FileNotFoundError:  # the holder's debris sweep took our temporary file: look again
                continue
            except OSError as err:
                if err.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS, errno.EXDEV):
                    raise
                # A file system without hard links: an exclusive create, briefly empty (a reader that
                # sees it so takes it for stale; the window is the one write below).
                try:
                    lock_fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
                except FileExistsError:
                    pass
                else:
                    with os.fdopen(lock_fd, "w") as fh:
                        fh.write(_owner_text())
                    return
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        owner = _lock_owner(lock)
        if owner is not None and _owner_runs(owner):
            raise OutputBusy(f"{lock.parent}: another drilljax process (pid {owner[0]}) is writing there; wait "
                             f"for it or choose another --out (if no such process runs, remove {lock})")
        _remove_stale(lock, owner)
    raise OutputBusy(f"{lock.parent}: cannot take the lock {lock}: other processes keep taking it; "
                     f"wait for them or choose another --out")


def _remove_stale(lock: Path, owner) -> None:
    """Remove ``lock``, judged stale while it held ``owner`` (None: no pid), unless it changed since."""
    aside = lock.with_name(f"{lock.name}.{TEMP_MARK}stale-{os.getpid()}")
    try:
        os.replace(lock, aside)
    except FileNotFoundError:  # another process removed it first
        return
    if _lock_owner(aside) != owner:  # a fresh lock was taken meanwhile: put it back
        with contextlib.suppress(OSError):
            os.link(aside, lock)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(aside)


def _remove_debris(out_dir: Path) -> None:
    """Remove what a killed writer of ``out_dir`` left: its temporary files and output sets' temporary
    folders inside it, and such folders beside it (only the lock holder, the caller, makes them)."""
    import shutil

    for item in out_dir.glob(f".*.{TEMP_MARK}*"):
        if item.is_dir() and not item.is_symlink():
            shutil.rmtree(item, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                item.unlink()
    for item in out_dir.parent.glob(f".{out_dir.name}.{TEMP_MARK}*"):  # where sets were once made
        shutil.rmtree(item, ignore_errors=True)


@contextlib.contextmanager
def output_set(out_dir, *, command: str | None = None, force: bool | None = None):
    """Write a command's outputs as a set (SPEC §5): one writer per folder, all or nothing.

    Yields a temporary folder inside ``out_dir``; write every output there. On success the
    set is committed (:func:`_commit`): every file of it replaces its namesake in ``out_dir``,
    or, if any cannot, none does. On any error nothing is, and the temporary folder is
    removed. The folder is locked meanwhile (:func:`folder_lock`).

    ``command`` (default: the :func:`command_scope`'s; None: an unlabelled set) labels the set: its
    :data:`SET_MARKER` is committed with it, a folder holding another command's set is refused
    (:class:`OutputClash`, before the block runs) unless ``force``, and the earlier labelled set's
    files that this one does not write again are removed with the commit (put back if it fails).
    """
    import shutil

    out_dir = Path(out_dir)
    command, force = _resolve(command, force)
    with folder_lock(out_dir):
        refuse_clash(out_dir, command, force)
        previous = read_set_marker(out_dir) if command is not None else None
        tmp = Path(tempfile.mkdtemp(prefix=f".set.{TEMP_MARK}", dir=out_dir))
        try:
            yield tmp
            stale = ()
            if command is not None:
                names = [p.name for p in tmp.iterdir() if p.name != SET_MARKER]
                _refuse_foreign(out_dir, names, previous, command, force)
                write_text(tmp / SET_MARKER, _marker_text(command, names))
                stale = [n for n in (previous or {}).get("files", ()) if n not in names]
            _commit(tmp, out_dir, stale)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


def _refuse_foreign(out_dir: Path, names, previous, command: str, force: bool) -> None:
    """Refuse (:class:`OutputClash`) to replace a file that no labelled set in ``out_dir`` wrote (the user's
    own ``summary.json``, say), unless ``force``: nothing of the set is written then."""
    ours = set((previous or {}).get("files", ()))
    foreign = [n for n in names if n not in ours and os.path.lexists(out_dir / n) and not (out_dir / n).is_dir()]
    if foreign and not force:
        raise OutputClash(f"{out_dir} holds {', '.join(foreign)}, which no drilljax output set there wrote (none is "
                          f"named in its {SET_MARKER}); `drilljax {command}` would replace "
                          f"{'them' if len(foreign) > 1 else 'it'}: move {'them' if len(foreign) > 1 else 'it'} "
                          "away, choose another --out, or give --force. Nothing was written")


def _in_the_way(item: Path, target: Path):
    """The error of a target that the set's ``item`` must not replace, or None."""
    try:
        mode = os.lstat(target).st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISDIR(mode) and not item.is_dir():
        # A user's folder, not an earlier output: replacing it would delete what it holds.
        return IsADirectoryError(errno.EISDIR, f"a folder stands where this run writes the file {item.name}; "
                                 "move the folder away or choose another --out", str(target))
    if item.is_dir() and not stat.S_ISDIR(mode):
        return NotADirectoryError(errno.ENOTDIR, f"a file stands where this run writes the folder {item.name}; "
                                  "move the file away or choose another --out", str(target))
    return None


def _commit(tmp: Path, out_dir: Path, stale=()) -> None:
    """Move the set in ``tmp`` into ``out_dir``, all or nothing.

    Every target is checked before any is touched (a folder where a file goes is refused);
    then each earlier output is moved aside and the new one renamed in, and the ``stale``
    files (the earlier set's that this one does not write; never a folder) are moved aside
    too. If any step fails, or a signal arrives, the new files moved so far are removed and
    the earlier ones put back, so ``out_dir`` holds the previous set or this one, never a mix.
    """
    import shutil

    items = sorted(tmp.iterdir())
    for item in items:
        problem = _in_the_way(item, out_dir / item.name)
        if problem is not None:
            raise problem
    old = Path(tempfile.mkdtemp(prefix=f".old.{TEMP_MARK}", dir=out_dir))
    done = []  # [target, where its earlier version went (or None), whether the new one is in place]
    try:
        for item in items:
            target = out_dir / item.name
            entry = [target, None, False]
            done.append(entry)
            if os.path.lexists(target):
                os.replace(target, old / item.name)
                entry[1] = old / item.name
            os.replace(item, target)
            entry[2] = True
        for name in stale:
            target = out_dir / name
            if _safe_name(name) and os.path.lexists(target) and not stat.S_ISDIR(os.lstat(target).st_mode):
                done.append([target, old / name, False])
                os.replace(target, old / name)
    except BaseException:
        for target, earlier, placed in reversed(done):
            with contextlib.suppress(OSError):
                if placed:
                    if target.is_dir() and not target.is_symlink():
                        shutil.rmtree(target)
                    else:
                        target.unlink()
                if earlier is not None:
                    os.replace(earlier, target)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)
