"""An exclusive lock on an output folder, so that two processes never write one campaign.

The lock is an ``flock`` on ``<folder>/.twin.lock``: the kernel drops it when the holder exits,
killed or not, so a stale lock never blocks a resume. The file names the holder's pid for the
message the second process prints.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from twin.core.errors import TwinError

LOCK_NAME = ".twin.lock"


class OutDirBusy(TwinError):
    """Another process holds the folder's lock."""


@contextlib.contextmanager
def hold_out_dir(out_dir: Path, what: str = "twin sweep") -> Iterator[Path]:
    """Create ``out_dir`` if needed and hold its lock for the ``with`` block.

    Raises
    ------
    OutDirBusy
        Another process holds the lock (its pid is in the message).
    TwinError
        The folder cannot be created or the lock file cannot be written.
    """
    path = out_dir / LOCK_NAME
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise TwinError(f"cannot use {out_dir} for output: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EACCES):
                raise TwinError(f"cannot lock {path}: {exc.strerror or exc}") from None
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "?"
            raise OutDirBusy(
                f"{out_dir} is in use by another {what} (pid {holder}); wait for it to finish "
                "or use another --out"
            ) from None
        with contextlib.suppress(OSError):  # the pid is only for the message
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield out_dir
    finally:
        os.close(fd)
