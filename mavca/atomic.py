"""Atomic file writes: write a uniquely named temporary file beside the target, fsync it, then
rename it over the target, so a reader, a concurrent writer or an interrupted run never sees
half a file.

Every file the project writes goes through here. Temporary names come from `tempfile.mkstemp`
in the target's folder (two writers of one target never share a temporary file), and the
result gets the permissions an ordinary `open()` would give (0666 minus the umask), not
mkstemp's 0600.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO

_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    """The process umask (reading it means setting it; the lock keeps threads consistent)."""
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (best effort: not every file system allows it)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a unique temporary path beside `path`; on success it replaces `path`.

    For writers that want a file name (papermill, SB3's `save`): the temporary name keeps the
    target's suffix, so a library that appends a missing ".zip" or ".pkl" appends nothing. On
    an exception the temporary file is removed and `path` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}"
    )
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """`open(path, mode)` for writing, atomically: the target appears only if the block ends
    without an exception. `mode` is "w" (text; kwargs go to `open`) or "wb"."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes a whole file: mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as f:
        yield f
        f.flush()
        os.fsync(f.fileno())


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write text (UTF-8) or bytes to `path` atomically, creating its folder."""
    with atomic_open(path, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


def copy_atomic(src: str | Path, dst: str | Path) -> None:
    """Copy a file to `dst` atomically, creating its folder."""
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def savez_atomic(target: str | Path, /, **arrays) -> None:
    """`numpy.savez_compressed` to `target`, atomically (any array name may be used)."""
    import numpy as np

    with atomic_open(target, "wb") as f:
        np.savez_compressed(f, **arrays)
