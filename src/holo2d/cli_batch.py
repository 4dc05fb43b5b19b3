"""``holo2d batch``: the command line of a batch (:func:`holo2d.batch.run_batch`).

Its options are ``holo2d extract``'s own click options (shared, not copied),
those that :func:`holo2d.extraction.extract_file` takes and a batch passes on
to every raw, and the batch's own (OUT, the scheduler, the output types).
"""
from __future__ import annotations

import sys
import time

import click

from holo2d.batch.execution import run_batch
from holo2d.batch.report import report
from holo2d.batch.settings import Settings, _extract_names
from holo2d.cli import common_options, extract
from holo2d.io import WRITE_SUFFIXES
from holo2d.video import VIDEO_SUFFIXES


def settings_from_args(args=(), **kwargs) -> Settings:
    """:class:`Settings` from ``holo2d batch`` options as on the command line.

    >>> settings_from_args(["--pitch", "20", "--height", "48"]).extract["pitch"]
    20.0
    """
    ctx = batch_command.make_context("batch", ["IN", "-o", "OUT", *map(str, args)])
    names = _extract_names()
    return Settings(extract={k: v for k, v in ctx.params.items() if k in names},
                    patch_map=ctx.params["patch_map"], suffix=ctx.params["suffix"],
                    video_suffix=ctx.params["video_suffix"], **kwargs)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("inputs", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", "out", required=True, type=click.Path(file_okay=False),
              help="Output folder: the outputs mirror the inputs' paths; OUT/batch.json "
                   "is the manifest.")
@click.option("--scheduler", help="Address of a running Dask scheduler (tcp://HOST:8786); "
                                  "default: local worker processes.")
@click.option("-j", "--jobs", "workers", type=click.IntRange(min=1),
              help="Local worker processes (default one per core).")
@click.option("--to", "suffix", type=click.Choice(list(WRITE_SUFFIXES)), default=".png",
              show_default=True, help="Output type of still raws.")
@click.option("--video-to", "video_suffix", type=click.Choice(list(VIDEO_SUFFIXES)),
              default=".mp4", show_default=True, help="Output type of videos.")
@click.option("--patch-map", is_flag=True,
              help="Also write each patch-size map as <stem>_patch_map.npy (and .png).")
@common_options
def batch_command(inputs, out, scheduler, workers, suffix, video_suffix, patch_map, **extract):
    """Extract many raws on Dask (local processes, or a cluster), resumable.

    INPUT is a raw or video file, a folder (walked recursively) or a quoted
    glob.  Every raw gets what 'holo2d extract RAW -o OUT/<its path>' with
    the same options gives; outputs mirror the inputs' paths in OUT, and
    OUT/batch.json records each input's status, time, camera and settings.
    A <stem>.toml or camera.toml beside a raw is its camera (--camera: one
    for all), otherwise the grid is detected.  The same command again skips
    what is done and unchanged.  Workers read and write the files
    themselves: on a cluster, OUT and the inputs must be on a filesystem
    shared at the same path (docs/batch.md).  Exit status 2 if any input
    failed.

    \b
    Examples:
      holo2d batch dataset/ -o out/                        (local, one process per core)
      holo2d batch 'shots/*/raw.png' -o out/ -j 2 --height 720
      holo2d batch dataset/ -o /shared/out --scheduler tcp://head:8786
    """
    settings = Settings(extract=extract, patch_map=patch_map, suffix=suffix,
                        video_suffix=video_suffix)
    t0 = time.perf_counter()
    try:
        res = run_batch(inputs, out, settings, scheduler=scheduler, workers=workers,
                        echo=lambda line: click.echo(f"holo2d: {line}", err=True))
    except KeyboardInterrupt:
        click.echo(f"holo2d: stopped; what is done is kept in '{out}': give the same command "
                   "to go on", err=True)
        sys.exit(130)
    report(res, out, time.perf_counter() - t0, click.echo)
    if res.failed:
        sys.exit(2)


# the options of `holo2d extract`, shared (not copied): a raw gets exactly what extract gives
batch_command.params[-2:-2] = [p for p in extract.params if p.name in _extract_names()]
