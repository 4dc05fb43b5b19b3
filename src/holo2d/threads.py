"""How many threads the compiled core uses (both cores in every stage).

The compiled kernels (Cython with OpenMP, ``holo2d._*`` modules) take their
thread count from :func:`num_threads`: the machine's usable cores by default,
or ``HOLO2D_NUM_THREADS`` (else ``OMP_NUM_THREADS``) when set.  The setting
is per Python thread, so a batch worker running tasks in threads can give
each task one thread (:func:`limited`).  Results never depend on it: every
kernel writes each output element from one thread, in a fixed order.
"""
from __future__ import annotations

import contextlib
import os
import threading

__all__ = ["num_threads", "set_num_threads", "limited", "default_threads"]

_local = threading.local()


def default_threads() -> int:
    """The process default: ``HOLO2D_NUM_THREADS``, ``OMP_NUM_THREADS`` or the usable cores."""
    for key in ("HOLO2D_NUM_THREADS", "OMP_NUM_THREADS"):
        value = os.environ.get(key, "").split(",")[0].strip()
        if value.isdigit() and int(value) > 0:
            return int(value)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


_default = default_threads()


def num_threads() -> int:
    """The thread count the compiled kernels use now, in this Python thread."""
    return getattr(_local, "n", _default)


def set_num_threads(n: int) -> None:
    """Set this Python thread's count for the compiled kernels (at least 1)."""
    n = int(n)
    if n < 1:
        raise ValueError(f"the thread count must be at least 1, got {n}")
    _local.n = n


@contextlib.contextmanager
def limited(n: int):
    """Run a block with at most ``n`` compiled-kernel threads in this Python thread."""
    before = num_threads()
    set_num_threads(min(before, max(1, int(n))))
    try:
        yield
    finally:
        set_num_threads(before)
