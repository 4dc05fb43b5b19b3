"""Progress reporting shared by the library and the command line.

Progress bars go to stderr and are shown only when stderr is a terminal and
the user did not ask for ``--quiet``.  Library code wraps long loops in
:func:`progress`; nothing else about progress is global.
"""
from __future__ import annotations

import sys

_state = {"quiet": False}


def set_quiet(quiet: bool) -> None:
    """Switch progress bars off (``--quiet``) or back on."""
    _state["quiet"] = bool(quiet)


class _Hidden:
    """A bar that is not shown: the wrapped iterable, and ``update``/``close`` that do nothing."""

    def __init__(self, iterable):
        self._iterable = () if iterable is None else iterable

    def __iter__(self):
        return iter(self._iterable)

    def update(self, n=1):
        pass

    def close(self):
        pass


def progress(iterable=None, *, total=None, desc=None, unit="it"):
    """Wrap ``iterable`` in a progress bar on stderr when that is a terminal.

    Without a terminal (or with ``--quiet``) nothing is shown and tqdm is not
    even imported (40 ms of a small extraction's start-up).
    """
    if _state["quiet"] or not sys.stderr.isatty():
        return _Hidden(iterable)
    from tqdm import tqdm  # imported on use: a command without a bar does not pay for it

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                dynamic_ncols=True)
