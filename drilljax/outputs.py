"""Atomic output writing: every file goes to a temporary sibling, then is renamed.

A crash or an error mid-write never leaves a half-written CSV, JSON or PNG behind:
either the old file (or none) or the complete new one is there.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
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
    an empty name, a path through a file, or a folder (or, where it does not exist yet,
    its nearest existing parent) without write and search permission.
    """
    if str(out_dir).strip() == "":
        return "the output folder is empty; give a folder name"
    path = Path(out_dir).absolute()
    probe = path
    while not probe.exists():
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


_HELD: set = set()  # output folders whose lock this process holds


@contextlib.contextmanager
def folder_lock(out_dir):
    """Hold ``out_dir/.drilljax.lock`` (created exclusively, holding this process's pid) while the
    block runs: one writer per output folder. A lock whose process is gone (killed) is taken
    over; a live one raises ``OutputBusy`` naming its pid. The folder is created. Re-entrant
    within a process. On taking it, a killed writer's temporary files are removed."""
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    key = out_dir.resolve()
    if key in _HELD:  # this process holds it already (a command locks before its compute)
        yield out_dir
        return
    lock = out_dir / ".drilljax.lock"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            break
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
                os.kill(pid, 0)
            except (ValueError, ProcessLookupError, FileNotFoundError):
                with contextlib.suppress(FileNotFoundError):
                    lock.unlink()
                continue
            except PermissionError:
                pass
            raise OutputBusy(f"{out_dir}: another drilljax process (pid {pid}) is writing there; wait for it "
                             f"or choose another --out (if no such process runs, remove {lock})") from None
    else:
        raise OutputBusy(f"{out_dir}: cannot take the lock {lock}")
    with os.fdopen(fd, "w") as fh:
        fh.write(str(os.getpid()))
    _remove_debris(out_dir)
    _HELD.add(key)
    try:
        yield out_dir
    finally:
        _HELD.discard(key)
        with contextlib.suppress(FileNotFoundError):
            lock.unlink()
        if created:
            with contextlib.suppress(OSError):  # a failed first run leaves no empty folder behind
                out_dir.rmdir()


def _remove_debris(out_dir: Path) -> None:
    """Remove what a killed writer of ``out_dir`` left: temporary files inside it and its output sets'
    temporary folders beside it (only the lock holder, the caller, makes either)."""
    import shutil

    for item in out_dir.glob(f".*.{TEMP_MARK}*"):
        with contextlib.suppress(OSError):
            item.unlink()
    for item in out_dir.parent.glob(f".{out_dir.name}.{TEMP_MARK}*"):
        shutil.rmtree(item, ignore_errors=True)


@contextlib.contextmanager
def output_set(out_dir):
    """Write a command's outputs as a set (SPEC §5): one writer per folder, all or nothing.

    Yields a temporary folder beside ``out_dir``; write every output there. On success
    each file is renamed into ``out_dir`` (atomic per file); on any error nothing is, and
    the temporary folder is removed. The folder is locked meanwhile (:func:`folder_lock`).
    """
    import shutil

    out_dir = Path(out_dir)
    with folder_lock(out_dir):
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.{TEMP_MARK}", dir=out_dir.parent))
        try:
            yield tmp
            for item in sorted(tmp.iterdir()):
                target = out_dir / item.name
                if item.is_dir() and target.is_dir():
                    # a folder of the set (synth's drilloff/): the previous run's goes first; os.replace
                    # cannot replace a non-empty folder
                    shutil.rmtree(target)
                os.replace(item, target)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
