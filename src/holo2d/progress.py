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


def progress(iterable=None, *, total=None, desc=None, unit="it"):
    """Wrap ``iterable`` in a progress bar on stderr when that is a terminal."""
    disable = _state["quiet"] or not sys.stderr.isatty()
    from tqdm import tqdm  # imported on use: a command without a bar does not pay for it

    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=disable,
                file=sys.stderr, leave=False, dynamic_ncols=True)
