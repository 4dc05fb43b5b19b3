import os
from pathlib import Path

import pytest

from holo2d.cli import main

REAL_DATA = Path(os.environ.get("HOLO2D_REAL_DATA",
                                Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"))


def run_cli(args):
    """Run the holo2d CLI in-process; return the exit code."""
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    return 0


@pytest.fixture
def cli():
    return run_cli
