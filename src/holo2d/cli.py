"""The ``holo2d`` command line: a thin layer over :mod:`holo2d.api`.

Every subcommand lives in the module of its concern and is loaded lazily, so
that ``holo2d --help`` stays fast and a subcommand's heavy imports (web
framework, plotting) are paid only when it runs.

Exit codes: 0 success, 2 bad input or usage (one line on stderr), 1 a bug.
"""
from __future__ import annotations

import importlib
import logging
import sys

import click

from holo2d.errors import InputError

#: subcommand name -> "module:attribute" of its click command
SUBCOMMANDS = {
    "extract": "holo2d._cli_extract:extract",
    "calibrate": "holo2d.calibrate:calibrate_command",
    "synth": "holo2d.synth:synth_command",
    "metrics": "holo2d.metrics.cli:metrics_command",
    "study": "holo2d.study.cli:study_command",
    "acr": "holo2d.acr.cli:acr_group",
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx):
        return [name for name in SUBCOMMANDS if self._load(name) is not None]

    def get_command(self, ctx, name):
        return self._load(name)

    @staticmethod
    def _load(name):
        target = SUBCOMMANDS.get(name)
        if target is None:
            return None
        module, attr = target.split(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError):
            if logging.getLogger("holo2d").isEnabledFor(logging.DEBUG):
                raise
            return None


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="holo2d")
def cli():
    """holo2d: all-in-focus 2D images from 3D holoscopic (plenoptic 2.0) images.

    \b
    Examples:
      holo2d synth three_planes -o scene/
      holo2d extract scene/raw.png -o out.png --camera scene/camera.toml
      holo2d extract raw.png -o out.png            (geometry detected automatically)
      holo2d metrics out.png --reference scene/gt.png --json
      holo2d calibrate raw.png --json
    """


def main(argv=None):
    """Entry point of the ``holo2d`` console script."""
    try:
        cli.main(args=argv, prog_name="holo2d", standalone_mode=False)
    except InputError as exc:
        click.echo(f"holo2d: error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("holo2d: aborted", err=True)
        sys.exit(1)
    except click.UsageError as exc:
        cmd = exc.ctx.command_path if exc.ctx is not None else "holo2d"
        click.echo(f"holo2d: error: {exc.format_message()}; see '{cmd} --help'", err=True)
        sys.exit(2)
    except click.ClickException as exc:
        click.echo(f"holo2d: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code if exc.exit_code else 1)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except OSError as exc:
        # full disk, permission denied, ...: the user's environment, not a bug
        click.echo(f"holo2d: error: {exc.strerror or exc} ({exc.filename or ''}); "
                   "check free space and permissions", err=True)
        sys.exit(2)
    sys.exit(0)
