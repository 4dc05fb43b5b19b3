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

#: subcommand name -> ("module:attribute" of its click command, its one-line help).
#: The help is kept here so that ``holo2d --help`` lists the commands without
#: importing them (tests/test_cli_extract.py checks it matches each command).
SUBCOMMANDS = {
    "extract": ("holo2d._cli_extract:extract",
                "Extract 2D image(s) from a holoscopic image RAW."),
    "calibrate": ("holo2d.calibrate:calibrate_command",
                  "Detect the micro-lens grid of RAW: pitch, offset, rotation, grid, inversion, crop, "
                  "aperture."),
    "synth": ("holo2d.synth:synth_command",
              "Render a synthetic holoscopic SCENE with its ground truth into DIR."),
    "metrics": ("holo2d.metrics.cli:metrics_command",
                "Rate 2D images with NIQE, BRISQUE and AQI (and PSNR/SSIM, seam index)."),
    "study": ("holo2d.study.cli:study_command",
              "The evaluation study of the thesis (chapters 5-6), rerunnable."),
    "acr": ("holo2d.acr.cli:acr_group",
            "Subjective ACR tests (ITU-T P.910, thesis §5.3) in a browser."),
    "batch": ("holo2d.batch:batch_command",
              "Extract many raws on Dask (local processes, or a cluster), resumable."),
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx):
        return list(SUBCOMMANDS)

    def get_command(self, ctx, name):
        return self._load(name)

    def format_commands(self, ctx, formatter):
        """List the subcommands from :data:`SUBCOMMANDS`, importing none of them."""
        with formatter.section("Commands"):
            formatter.write_dl([(name, help_) for name, (_, help_) in SUBCOMMANDS.items()])

    @staticmethod
    def _load(name):
        entry = SUBCOMMANDS.get(name)
        if entry is None:
            return None
        module, attr = entry[0].split(":")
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
        click.echo(f"holo2d: error: {exc.format_message().rstrip('.')}; see '{cmd} --help'",
                   err=True)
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
