"""Shared by the benchmark scripts: attribute wall time to the calls of a method."""

from __future__ import annotations

import time


def wrap_timer(owner: object, name: str, totals: dict[str, float], key: str) -> None:
    """Replace owner.name by a wrapper that adds its wall time to totals[key]."""
    original = getattr(owner, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - t0

    setattr(owner, name, wrapper)
