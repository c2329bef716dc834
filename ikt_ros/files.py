"""Open a regular file, optionally inside its folder, and read it with a size bound.

One helper for every reader of a user's file (bags, bundle and dataset files, profiles and
parameter files; issue 13, class 5): a FIFO, a socket or a device (or a symbolic link to one,
such as ``/dev/zero``) is refused at once, before any read, so no reader hangs on a FIFO or reads
forever from a device. With ``inside=FOLDER`` a file whose real path leaves ``FOLDER`` (a
symlink into the rest of the file system) is refused too. :func:`read_bounded` refuses a file
larger than a bound before reading it.

The FIFO is opened with ``O_NONBLOCK`` so that the ``open`` itself cannot block waiting for a
writer; the flag is cleared again for a regular file.
"""

from __future__ import annotations

import fcntl
import os
import stat
from pathlib import Path
from typing import BinaryIO

from ikt_ros.errors import IktError, error_reason

PathLike = str | os.PathLike[str]


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def _check_inside(path: Path, inside: PathLike, error: type[IktError]) -> None:
    folder = Path(inside).resolve()
    real = path.resolve()
    if real != folder and folder not in real.parents:
        raise error(f"{path}: is a link that leaves its folder {folder} (to {real}); refused")


def open_regular(path: PathLike, *, error: type[IktError], inside: PathLike | None = None,
                 what: str = "file") -> BinaryIO:
    """Open ``path`` for binary reading if it is a regular file (after following links).

    Raises ``error`` naming the path for a missing file, a folder, a FIFO, a device or a
    socket, and (with ``inside``) for a file whose real path is outside that folder.
    """
    file = Path(path)
    if inside is not None:
        _check_inside(file, inside, error)
    try:
        fd = os.open(file, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except OSError as err:
        raise error(f"{file}: cannot read the {what} ({error_reason(err)})") from err
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise error(f"{file}: is {_kind(mode)}, not a regular {what}; refused")
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def check_regular(path: PathLike, *, error: type[IktError], inside: PathLike | None = None,
                  what: str = "file") -> Path:
    """:func:`open_regular` without keeping the file open (for readers that take a path)."""
    with open_regular(path, error=error, inside=inside, what=what):
        return Path(path)


def read_bounded(path: PathLike, limit: int, *, error: type[IktError],
                 inside: PathLike | None = None, what: str = "file") -> bytes:
    """The whole content of regular file ``path``, refused (before reading) above ``limit``."""
    with open_regular(path, error=error, inside=inside, what=what) as handle:
        size = os.fstat(handle.fileno()).st_size
        if size > limit:
            raise error(f"{path}: {size} bytes, more than the {limit}-byte limit for a {what}; "
                        "refused")
        data = handle.read(limit + 1)
    if len(data) > limit:  # grew while we read it
        raise error(f"{path}: more than the {limit}-byte limit for a {what}; refused")
    return data
