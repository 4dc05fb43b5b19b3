"""Options shared by every subcommand (``--verbose``, ``--quiet``)."""
from __future__ import annotations

import functools
import logging

import click

from holo2d.progress import set_quiet


def common_options(func):
    """Add ``--verbose`` / ``--quiet`` to a click command and apply them."""

    @click.option("-v", "--verbose", is_flag=True, help="Log what is done (to stderr).")
    @click.option("-q", "--quiet", is_flag=True, help="No progress bars.")
    @functools.wraps(func)
    def wrapper(*args, verbose=False, quiet=False, **kwargs):
        logging.basicConfig(format="holo2d: %(message)s",
                            level=logging.INFO if verbose else logging.WARNING)
        logging.getLogger("holo2d").setLevel(logging.INFO if verbose else logging.WARNING)
        set_quiet(quiet)
        return func(*args, **kwargs)

    return wrapper
