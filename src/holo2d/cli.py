"""The ``holo2d`` command line: a thin layer over :mod:`holo2d.api`.

The options every command shares (:func:`common_options`) and the
``extract`` command, the package's own, live here (its work is
:func:`holo2d.extraction.extract_file`); every other subcommand lives in a
``cli_<name>`` module beside this one (:mod:`holo2d.cli_synth`,
:mod:`holo2d.cli_metrics`, :mod:`holo2d.cli_batch`, ...) and is loaded
lazily, so that ``holo2d --help`` stays fast and a subcommand's heavy imports
(web framework, plotting) are paid only when it runs.  No library module
imports the command line (``lint-imports``, docs/architecture.md).

Exit codes: 0 success, 2 bad input or usage (one line on stderr), 1 a bug.
"""
from __future__ import annotations

import os

# NumPy's OpenBLAS starts a thread per core that spins for about 0.1 s of CPU when NumPy is
# imported, in every process, and holo2d's linear algebra is too small to gain from threads
# (calibrating a 6000 x 3996 raw: the same wall time on one BLAS thread, 0.6-1.0 s less CPU).
# The command line's own process keeps that core for the compiled core; a value the user
# set is kept.  Read when NumPy loads: set before anything imports it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# NumPy asks the kernel for huge pages for every big array; where transparent huge pages are
# "madvise" with direct compaction (a common default), each 2 MiB fault compacts and zeroes
# memory on the spot: on a 6000 x 3996 raw 0.3-0.7 s more system time than 4 KiB pages, and
# no kernel ran faster with them (a 1080p frame: the same time either way).
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

import functools
import importlib
import logging
import sys
from pathlib import Path

import click

from holo2d.errors import InputError
from holo2d.methods import DEFAULT
from holo2d.progress import set_quiet

log = logging.getLogger("holo2d")

def _read_ahead(path):
    """Start reading and decoding a PNG file in a thread; a function that returns
    ``(image, data)``: the float32 image (:func:`holo2d.png.read_float`), else the
    file's bytes, else ``(None, None)``.

    The interpreter spends 0.1-0.2 s loading NumPy and holo2d before a raw is
    needed: the file is read meanwhile (110 MB for a 6000 x 3996 raw at 16 bits)
    and, once NumPy has loaded, decoded, the inflating and the row filters
    releasing the GIL while this thread imports the rest (on a 1296 x 864 raw,
    the decode's 15-25 ms come off the command's time).  Anything unusual (not a
    plain .png file, an error, a PNG layout that :func:`read_float` leaves to
    imagecodecs) gives what could be done, and :func:`holo2d.io.read_image` reads
    the rest, and reports its problem, as usual.
    """
    import threading

    p = Path(path)
    try:
        if p.suffix.lower() != ".png" or not p.is_file():
            return lambda: (None, None)
    except OSError:
        return lambda: (None, None)
    box = []

    def read():
        try:
            data = p.read_bytes()
        except OSError:
            return
        try:
            from holo2d import png
            image = png.read_float(data)
        except Exception:   # anything odd: read_image decodes again and names the problem
            image = None
        box.append((image, None) if image is not None else (None, data))

    thread = threading.Thread(target=read, name="holo2d-read-ahead", daemon=True)
    thread.start()

    def result():  # handed over once, not kept: the bytes are freed once decoded
        thread.join()
        return box.pop() if box else (None, None)

    return result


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


#: subcommand name -> ("module:attribute" of its click command, its one-line help).
#: The help is kept here so that ``holo2d --help`` lists the commands without
#: importing them (tests/test_cli_extract.py checks it matches each command).
SUBCOMMANDS = {
    "extract": ("holo2d.cli:extract",
                "Extract 2D image(s) from a holoscopic image RAW."),
    "calibrate": ("holo2d.cli_calibrate:calibrate_command",
                  "Detect the micro-lens grid of RAW: pitch, offset, rotation, grid, inversion, crop, "
                  "aperture."),
    "synth": ("holo2d.cli_synth:synth_command",
              "Render a synthetic holoscopic SCENE with its ground truth into DIR."),
    "metrics": ("holo2d.cli_metrics:metrics_command",
                "Rate 2D images with NIQE, BRISQUE and AQI (and PSNR/SSIM, seam index)."),
    "study": ("holo2d.cli_study:study_command",
              "The evaluation study of the thesis (chapters 5-6), rerunnable."),
    "acr": ("holo2d.cli_acr:acr_group",
            "Subjective ACR tests (ITU-T P.910, thesis §5.3) in a browser."),
    "view": ("holo2d.cli_view:view_command",
             "Explore RAW in the browser: method, focus, point of view, depth of field."),
    "batch": ("holo2d.cli_batch:batch_command",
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


# ---------------------------------------------------------------- holo2d extract
@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("raw", type=click.Path())
@click.option("-o", "--output", "out", required=True, type=click.Path(),
              help="Output image (.png, .tif, .bmp); for a video or frame sequence RAW, "
                   "a folder or a video file (.mp4, .mkv, ...).")
@click.option("-m", "--method", default=None,
              help=f"ave, vsbe, sspe, sspbe, dme, dbe, dapbe, rpbe or refocus "
                   f"[default: {DEFAULT} for plenoptic 2.0, refocus for plenoptic 1.0]")
@click.option("--optics", type=click.Choice(["auto", "p1", "p2"]), default="auto", show_default=True,
              help="Plenoptic 1.0 (micro-images image the pupil: light-field microscopes, "
                   "Lytro) or 2.0 (focused: micro-images hold scene patches); auto detects it.")
@click.option("--camera", type=click.Path(dir_okay=False),
              help="Camera TOML file (SPEC §2), or a Raytrix RayCalibData .xml (also used when beside RAW).")
@click.option("--pitch", type=float, help="Micro-image pitch in pixels (both axes).")
@click.option("--pitch-x", type=float, help="Pitch along a row.")
@click.option("--pitch-y", type=float, help="Pitch between rows.")
@click.option("--offset", help="X,Y centre of micro-image (0, 0), continuous pixels.")
@click.option("--rotation", type=float, help="Grid rotation in degrees.")
@click.option("--grid", type=click.Choice(["square", "hex"]), help="Micro-lens grid.")
@click.option("--inverted/--upright", default=None, help="Micro-images rotated 180° (Keplerian).")
@click.option("--rotate180", is_flag=True, help="Rotate the whole image 180° (thesis Eq. 8).")
@click.option("--crop", help="U,D,L,R samples removed from each side (thesis Eq. 7).")
@click.option("--pov", default="0,0", show_default=True, help="X,Y point of view in samples.")
@click.option("--patch", help="Patch size M, or START:STOP:STEP for a focal stack.")
@click.option("--shift", type=float, default=None,
              help="refocus: shift in micro-lenses per sample (default: the main subject's).")
@click.option("--aperture", type=float, default=None, help="Blending aperture (sigma / PS).")
@click.option("--lens-types/--ignore-lens-types", "lens_types", default=None,
              help="Multi-focus camera: weight micro-images by how sharp their lens type is "
                   "(rpbe: on by default; sspbe, dapbe: off by default).")
@click.option("--bayer", type=click.Choice(["RGGB", "BGGR", "GRBG", "GBRG"]),
              help="RAW is a Bayer mosaic with this pattern (dbe demosaics in the projection).")
@click.option("--height", type=click.IntRange(min=1), default=None,
              help="Output height in pixels.  Default: the method's native resolution, never "
                   "taller than the raw; --height 1080 is the thesis's test condition.")
@click.option("--fit", type=click.Choice(["crop", "pad", "none"]), default="crop",
              show_default=True, help="Meet the holoscopic aspect by cutting or black bars.")
@click.option("--bits", type=click.Choice(["8", "16"]), default="8", show_default=True)
@click.option("--exposure", type=click.Choice(["auto", "raw"]), default="auto", show_default=True,
              help="auto: a raw whose white point (99.9th percentile) is below half of full "
                   "scale is scaled to it, one gain for every view and frame; raw: absolute values.")
@click.option("--flip", type=click.Choice(["h", "v"]), default=None,
              help="Mirror the output left-right (h) or top-bottom (v), for mirrored captures.")
@click.option("--patch-map", type=click.Path(dir_okay=False),
              help="Write the patch-size map: X.png (colour, at the output's size, with a "
                   "scale) and X.npy (the numbers, one per micro-image); give either name.")
@click.option("--focus", type=float, help="Depth of field: the patch size M in focus "
              "[default: the median of the patch-size map].")
@click.option("--dof", type=click.FloatRange(min=0), help="Depth of field: aperture A, a point "
              "of patch size M blurs by a disc of A*|M - focus| samples; 0 = all in focus.")
@click.option("--stereo", type=float, help="Write a left/right pair BASELINE samples apart.")
@click.option("--side-by-side", is_flag=True, help="With --stereo: also a side-by-side image.")
@click.option("--anaglyph", is_flag=True, help="With --stereo: also a red-cyan anaglyph.")
@click.option("--zero-parallax/--no-zero-parallax", default=True, show_default=True,
              help="Anaglyph: shift the views so that the main subject (the median disparity) "
                   "is at zero parallax.")
@click.option("--views", help="RxC grid of PoVs (autostereoscopic displays).")
@click.option("--view-step", type=float, default=1.0, show_default=True,
              help="PoV spacing in samples for --views.")
@click.option("--fps", type=click.FloatRange(min=0.01), default=None,
              help="Video output: frame rate (default the input video's, 25 for image files).")
@click.option("--crf", type=click.IntRange(0, 51), default=18, show_default=True,
              help="Video output: H.264/VP9 quality (lower is better).")
@click.option("--save-camera", type=click.Path(dir_okay=False),
              help="Save the camera used (detected or given) as TOML.")
@click.option("--white", type=click.Path(dir_okay=False),
              help="White image of the same camera: the grid and lens aperture are detected on it.")
@click.option("-y", "--overwrite", is_flag=True,
              help="Replace outputs that exist (images, videos, folders, patch maps); "
                   "without it an existing output is refused.")
@common_options
def extract(**options):
    """Extract 2D image(s) from a holoscopic image RAW.

    RAW may also be a holoscopic video (.mp4, .mov, .mkv, .avi, .webm), a
    folder of frames or a quoted glob ('frames/*.png'): every frame is
    extracted with one camera, into a folder or a video file; a stopped run
    resumes when the same command is given again.

    The output has the method's native resolution (never taller than RAW)
    unless --height is given; a dim raw is scaled to its white point unless
    --exposure raw; plenoptic 1.0 raws are detected and refocused.  -v says
    what was detected and chosen.

    \b
    Examples:
      holo2d extract raw.png -o out.png              (grid and optics detected, default method)
      holo2d extract raw.png -o out.png --pitch 75 --inverted --patch-map pm.png
      holo2d extract raw.png -o f.png --method sspbe --patch 6:14:0.5 --camera cam.toml
      holo2d extract raw.png -o s.png --camera cam.toml --stereo 6 --anaglyph
      holo2d extract raw.png -o v.png --camera cam.toml --views 3x3 --view-step 4
      holo2d extract raw.png -o out.png --height 1080        (the thesis's output size)
      holo2d extract shot.mp4 -o shot_2d.mp4 --camera cam.toml       (video)
      holo2d extract 'frames/*.png' -o frames_2d/ --pitch 28        (sequence)
    """
    ahead = _read_ahead(options["raw"])  # while NumPy and holo2d load
    from holo2d.extraction import SequenceStopped, extract_file

    try:
        extract_file(**options, read_ahead=ahead, on_output=lambda path: click.echo(str(path)))
    except SequenceStopped as exc:
        if str(exc):
            click.echo(f"holo2d: {exc}", err=True)
        sys.exit(130)
