"""What an input file must be: a regular file, opened so that nothing blocks.

A named pipe given where a config or a data file is expected blocks ``open()`` until some
process writes to it, and a device such as ``/dev/zero`` reads forever; so only regular
files (or links to one) are read. This module is the one place of that rule: the configs
(``drilljax.config``, ``drilljax.riser``) read through :func:`read_regular_file`, and a
reader that opens the file itself asks :func:`regular_file_problem` first.
"""

from __future__ import annotations

import errno
import os
import stat

__all__ = ["NotRegularFileError", "read_regular_file", "regular_file_problem"]


class NotRegularFileError(OSError):
    """An input path that exists but is not a regular file (a folder, a named pipe, a device...)."""


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "a special file"


def _not_regular(mode: int) -> str:
    return f"not a regular file ({_kind(mode)})"


def regular_file_problem(path) -> str | None:
    """Why ``path`` cannot be read as an input file, or None if it is a regular file.

    "no such file" (also for a link to nothing), "not a regular file (a named pipe)" and the
    like, or the system's reason ("Too many levels of symbolic links"). Only ``stat``s the
    path: it never opens it, so it cannot block.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "no such file"
    except OSError as err:
        return err.strerror or str(err)
    except ValueError as err:  # a NUL byte in the name
        return str(err)
    return None if stat.S_ISREG(mode) else _not_regular(mode)


def read_regular_file(path) -> bytes:
    """The bytes of the regular file ``path``.

    Opened non-blocking (a named pipe opens at once instead of waiting for a writer), then
    checked on the open descriptor, so a path swapped between a check and the read cannot
    slip through. Raises :class:`NotRegularFileError` (an ``OSError`` whose ``strerror`` is
    "not a regular file (a named pipe)" and the like) or the ``OSError`` of the open, e.g.
    ``FileNotFoundError``.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise NotRegularFileError(errno.EINVAL, _not_regular(mode), os.fspath(path))
        with os.fdopen(fd, "rb") as handle:
            fd = -1  # the file object closes it
            return handle.read()
    finally:
        if fd >= 0:
            os.close(fd)
