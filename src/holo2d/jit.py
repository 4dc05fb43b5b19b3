"""The numba kernels' first run: said once on stderr, with the time it has taken so far.

The default extraction runs on the compiled core (Cython, built at install
time: :mod:`holo2d.render._projection`, :mod:`holo2d.patches._similarity`,
...), which needs no compilation at run time.  Some methods still have numba
kernels cached on disk (``cache=True``): the depth methods' data terms, the
per-pixel gather, AQI, the synthetic renderer.  Their first run after an
install compiles them (tens of seconds, more on a busy machine) and every
later run loads them in milliseconds.  :func:`first_run` wraps the first
computation of a process: when a kernel it names has no cache entry yet, one
line says what is happening and that it happens once, and a ticking progress
line shows the time taken.
"""
from __future__ import annotations

import contextlib
import logging
import os
import threading

__all__ = ["is_compiled", "first_run"]

log = logging.getLogger("holo2d")
_done = {"said": False}


def is_compiled(kernel) -> bool:
    """True when numba's on-disk cache holds ``kernel`` (a ``cache=True`` dispatcher)."""
    try:
        return os.path.exists(kernel._cache._cache_file._index_path)
    except AttributeError:  # not a cached numba dispatcher: nothing to compile
        return True


@contextlib.contextmanager
def first_run(kernels, what: str = "the extraction kernels"):
    """Say once per process on stderr that ``kernels`` are being compiled, if they are.

    Parameters
    ----------
    kernels : sequence of numba dispatchers
    what : str
        What they are, for the message.
    """
    if _done["said"] or all(is_compiled(k) for k in kernels):
        yield
        return
    _done["said"] = True
    log.warning("first run: compiling %s once (about a minute; later runs start at "
                "once)", what)
    from holo2d.progress import progress

    stop = threading.Event()
    bar = progress(total=None, desc="compiling (once)", unit="s")

    def tick():
        while not stop.wait(1.0):
            bar.update(1)

    t = threading.Thread(target=tick, daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join()
        bar.close()
