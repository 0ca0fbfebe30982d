"""Atomic file writes: write beside the target, then rename over it, so a reader or an
interrupted run never sees half a file."""

from __future__ import annotations

import os
import shutil
from pathlib import Path


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write text or bytes to `path` atomically, creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


def copy_atomic(src: str | Path, dst: str | Path) -> None:
    """Copy a file to `dst` atomically, creating its folder."""
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)
