"""Silence what C code prints: pybullet writes its build time and "argv[0]=" straight to file
descriptors 1 and 2, past Python's streams, so in a notebook they land in cell outputs in
chunks that depend on timing, and an executed notebook's bytes differ from run to run."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


def _flush_all() -> None:
    """Python's streams and C's stdio buffers: a C printf to a pipe sits in its buffer until a
    flush, so without this it would come out after the block, unsilenced."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def quiet_c_output() -> Iterator[None]:
    """Within the block, file descriptors 1 and 2 go to /dev/null (for this whole process,
    every thread: keep the block short). Where they cannot be redirected nothing changes."""
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:
        yield
        return
    _flush_all()
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _flush_all()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
