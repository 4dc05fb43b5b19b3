"""The ``holo2d`` command line: a thin layer over :mod:`holo2d.api`.

The options every command shares (:func:`common_options`) and the
``extract`` command, the package's own, live here; every other subcommand
lives in a ``cli_<name>`` module beside this one (:mod:`holo2d.cli_synth`,
:mod:`holo2d.cli_metrics`, ...; ``batch`` in :mod:`holo2d.batch.command`)
and is loaded lazily, so that ``holo2d --help`` stays fast and a
subcommand's heavy imports (web framework, plotting) are paid only when it
runs.  No library module imports the command line (``lint-imports``,
docs/architecture.md).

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

import contextlib
import functools
import importlib
import logging
import math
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


# ---------------------------------------------------------------- holo2d extract
def _floats(text, n, name):
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{name} must be {n} comma-separated numbers, got '{text}'") from None
    if len(vals) != n:
        raise InputError(f"{name} must be {n} comma-separated numbers, got '{text}'")
    return vals


def _patches(text):
    """``M`` or a focal-stack range ``start:stop:step`` (stop included)."""
    import numpy as np

    if text is None:
        return None
    if ":" not in text:
        (m,) = _floats(text, 1, "--patch")
        return [m]
    parts = text.split(":")
    if len(parts) != 3:
        raise InputError(f"--patch range must be START:STOP:STEP, got '{text}'")
    a, b, s = (_floats(p, 1, "--patch")[0] for p in parts)
    if s <= 0 or b < a:
        raise InputError(f"--patch range {text} is empty; use START <= STOP and STEP > 0")
    return list(np.round(np.arange(a, b + s / 2, s), 6))


def _camera_from_options(o):
    """The camera of the options: a :class:`Camera`, or None to detect it all.

    ``--camera FILE`` and the geometry options are a prior: what they give
    is held, and what they leave out of pitch, offset, rotation, grid and
    inversion is detected on RAW (:func:`holo2d.api.detect_camera`, with
    ``--white`` where given; ``-v`` logs what was given and detected).  A
    raw that shows no grid to detect the rest on gets the defaults (offset
    pitch / 2, rotation 0), with a warning.
    """
    from holo2d import api
    from holo2d.camera import Camera
    geometry = {k: o[k] for k in ("pitch", "pitch_x", "pitch_y", "offset", "rotation", "grid",
                                  "inverted", "rotate180", "crop") if o[k] is not None and o[k] is not False}
    if o.get("inverted") is False:
        geometry["inverted"] = False           # --upright is given too
    given = {}
    from holo2d import raycalib
    xml = o["camera"] if o["camera"] and raycalib.is_raycalib(o["camera"]) else None
    if not o["camera"] and not geometry and not o.get("white"):
        xml = raycalib.beside(o["raw"])
        if xml:
            log.info("camera: %s, the RayCalibData file beside the raw", xml)
    if xml:
        given = raycalib.camera_keys(xml, _first_image(o["raw"]))
    elif o["camera"]:
        Camera.load(o["camera"])               # checks the file
        from holo2d.camera import tomllib
        given = dict(tomllib.loads(Path(o["camera"]).read_text()))
        given.pop("confidence", None)
        if "pitch" in given:
            given.setdefault("pitch_x", given["pitch"])
            if given.get("grid") == "square":
                given.setdefault("pitch_y", given["pitch"])
            given.pop("pitch")
    if not given and not geometry and not o.get("white"):
        return None
    for key in ("pitch_x", "pitch_y", "rotation", "grid", "inverted", "rotate180"):
        if key in geometry:
            given[key] = geometry[key]
    if "pitch" in geometry:
        # both pitches on a square grid; on a hexagonal one (given or detected) p_x sqrt(3) / 2
        given["pitch_x"] = geometry["pitch"]
        given.pop("pitch_y", None)
        if given.get("grid") == "square":
            given["pitch_y"] = geometry["pitch"]
        if "pitch_y" in geometry:
            given["pitch_y"] = geometry["pitch_y"]
    if "offset" in geometry:
        given["offset_x"], given["offset_y"] = _floats(geometry["offset"], 2, "--offset")
    if "crop" in geometry:
        given["crop"] = tuple(int(v) for v in _floats(geometry["crop"], 4, "--crop"))
    if "pitch_y" in given and "pitch_x" not in given:
        raise InputError("--pitch-y needs --pitch-x (or --pitch); or give none and let holo2d "
                         "detect the grid")
    if all(k in given for k in ("pitch_x", "offset_x", "rotation", "grid", "inverted")) and not o.get("white"):
        log.info("camera given: %s; detected: nothing", ", ".join(f"{k} {given[k]}" for k in sorted(given)))
        return Camera.from_dict(given)
    image = _first_image(o["raw"])
    white = api.read(o["white"]) if o.get("white") else None
    if "pitch_x" not in given:
        return api.detect_camera(image, given=given, white=white)
    try:
        return api.detect_camera(image, given=given, white=white)
    except InputError as exc:
        log.warning("warning: the rest of the camera could not be detected (%s); using offset "
                    "pitch / 2 and rotation 0: give --offset and --rotation", exc)
        return Camera.from_dict(given)


def _first_image(raw):
    """RAW, or the first frame of a video or sequence RAW, for the detection."""
    from holo2d import api
    from holo2d.sequence import frame_source, is_sequence
    if not is_sequence(raw):
        return api.read(raw)
    first = next(iter(frame_source(raw).frames()), None)
    if first is None:
        raise InputError(f"'{raw}' holds no frame to detect the camera on")
    return first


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
def extract(raw, out, method, optics, camera, pitch, pitch_x, pitch_y, offset, rotation, grid,
            inverted, rotate180, crop, pov, patch, shift, aperture, lens_types, bayer, height, fit,
            bits, exposure, flip, patch_map, focus, dof, stereo, side_by_side, anaglyph, zero_parallax,
            views,
            view_step, fps, crf, save_camera, white, overwrite):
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
    ahead = _read_ahead(raw)  # while NumPy and holo2d load
    import numpy as np

    from holo2d import api
    from holo2d.sequence import is_sequence

    for name, value in (("pitch_x", pitch), ("pitch_x", pitch_x), ("pitch_y", pitch_y)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{name} must be a positive finite number of pixels, got {value}; "
                             "give the micro-image pitch, e.g. --pitch 75")
    opts = dict(pitch=pitch, pitch_x=pitch_x, pitch_y=pitch_y, offset=offset, rotation=rotation,
                grid=grid, inverted=inverted, rotate180=rotate180, crop=crop, camera=camera,
                raw=raw, white=white)
    sequence = is_sequence(raw)
    out_text, out = str(out), Path(out)
    if not sequence and (out_text.endswith(("/", os.sep)) or out.is_dir()):
        raise InputError(f"cannot write '{out_text}': it is a folder; give an image file "
                         f"name such as '{out / 'out.png'}'")
    if views is not None:
        try:
            rows, cols = (int(v) for v in views.lower().split("x"))
        except ValueError:
            raise InputError(f"--views must be RxC, e.g. 3x3, got '{views}'") from None
        if rows < 1 or cols < 1:
            raise InputError(f"--views must be at least 1x1, got '{views}'")
        grid_views = (rows, cols)
    else:
        grid_views = None
    if (side_by_side or anaglyph) and stereo is None:
        raise InputError("--side-by-side and --anaglyph need --stereo BASELINE")
    pov_xy = _floats(pov, 2, "--pov")
    patches = _patches(patch)
    options = {k: v for k, v in (("aperture", aperture), ("bayer", bayer), ("shift", shift),
                                 ("lens_types", lens_types)) if v is not None}
    # a method's options are checked before anything is read; without --method the
    # method depends on the raw's optics, and neither automatic one takes --patch
    if method is not None:
        api.check_options(method, None if patches is None else patches[0], **options)
    elif patches is not None:
        api.check_options(DEFAULT, patches[0])
    if method is not None and patch_map and not api.get_method(method).has_patch_map:
        raise InputError(f"method '{method}' has no patch-size map; use dapbe, dme or dbe")
    if save_camera:
        from holo2d.io import check_new, check_output_path
        check_output_path(save_camera, [raw], suffixes=None)
        check_new(save_camera, overwrite)
    if focus is not None and not dof:
        raise InputError("--focus needs --dof A (the aperture); without it all is in focus")
    if sequence and dof:
        raise InputError("--dof works on single images; extract one frame to see it")
    if sequence:
        _extract_sequence(raw, out, method, optics, opts, pov_xy, patches, options, height,
                          fit, int(bits), stereo, grid_views, view_step,
                          side_by_side or anaglyph, patch_map, save_camera, fps, crf,
                          exposure, flip, overwrite)
        return

    outputs = _single_outputs(raw, out, api.view_povs(stereo, grid_views, view_step, pov_xy),
                              patches, side_by_side, anaglyph, patch_map, overwrite)
    from holo2d.io import read_image
    image, data = ahead()
    if image is None:
        image = read_image(raw, data=data)
    del data
    cam = _camera(opts)
    gain = _gain(image, exposure)
    lf = api.prepare(image, cam, owned=True)  # read's own float image: no copy
    del image  # the 4D view holds what is needed
    log.info("camera: %s", lf.camera.to_dict())
    log.info("%d x %d complete micro-images of %d x %d samples", *lf.grid_shape[::-1],
             *lf.samples[::-1])
    method = _choose_method(lf, method, optics)
    api.check_options(method, None if patches is None else patches[0], **options)
    m = api.get_method(method)
    if patch_map and not m.has_patch_map:
        raise InputError(f"method '{method}' has no patch-size map; use dapbe, dme or dbe, "
                         "or --optics p2")

    results = []  # (path, image)
    pmap = None
    from holo2d.progress import progress
    for (v_tag, v_pov, p), path in progress(outputs["views"], desc=method, unit="image"):
        ex = api.render(lf, method, pov=v_pov, patch=p, height=height, fit=fit,
                        patch_map=bool(patch_map), exposure=gain, flip=flip, focus=focus,
                        dof=dof, **options)
        results.append((path, ex.image))
        if ex.patch_map is not None and pmap is None:
            pmap = ex.patch_map
    camera = lf.camera
    del lf  # the 4D view is not needed to write: its memory is free for the encoder
    if stereo is not None and (side_by_side or anaglyph):
        left, right = results[0][1], results[1][1]
        if side_by_side:
            results.append((outputs["sbs"], np.concatenate([left, right], axis=1)))
        if anaglyph:
            results.append((outputs["anaglyph"], api.anaglyph(left, right, zero_parallax)))
    from holo2d.io import write_image
    from holo2d.output import write_patch_map
    for path, img in results:
        write_image(path, img, bits=int(bits), inputs=[raw])
        click.echo(str(path))
    if patch_map:
        for path in write_patch_map(patch_map, pmap, results[0][1].shape[:2], inputs=[raw]):
            click.echo(str(path))
    if save_camera:
        camera.save(save_camera)


def _camera(opts):
    """:func:`_camera_from_options`, an error from a camera file naming the file."""
    try:
        return _camera_from_options(opts)
    except InputError as exc:
        if opts["camera"] and str(opts["camera"]) not in str(exc):
            raise InputError(f"camera file '{opts['camera']}': {exc}") from None
        raise


def _gain(image, exposure: str) -> float:
    """The exposure gain of ``--exposure`` for this raw (one for all its views / frames)."""
    from holo2d.preprocess import DIM, WHITE_PERCENTILE, exposure_gain, white_point
    if exposure == "raw":
        log.info("exposure: raw values kept (--exposure raw)")
        return 1.0
    wp = white_point(image)
    gain = exposure_gain(image, white=wp)
    if gain == 1.0:
        log.info("exposure: raw values kept (white point %.3f of full scale, at least %g)",
                 wp, DIM)
    else:
        log.info("exposure: the raw uses %.1f %% of its range: scaled by %.2f to its white "
                 "point (%gth percentile, %.4f of full scale), the same for every view and "
                 "frame; --exposure raw keeps absolute values", 100 * wp, gain,
                 WHITE_PERCENTILE, wp)
    return gain


def _choose_method(lf, method, optics: str) -> str:
    """The method to run: the user's, or the default of the raw's (detected) optics."""
    from holo2d.render.plenoptic1 import P1_MAX_SAMPLES, P1_THRESHOLD, detect_optics
    if optics == "auto":
        kind, score = detect_optics(lf)
        if math.isnan(score):  # micro-images too wide for plenoptic 1.0: no score needed
            log.info("optics: plenoptic 2.0 (%d samples across a micro-image, more than "
                     "plenoptic 1.0's %d); --optics p1|p2 overrides", max(lf.samples),
                     P1_MAX_SAMPLES)
        else:
            log.info("optics: plenoptic %s detected (micro-image dissimilarity %.3f, %d "
                     "samples across; plenoptic 1.0 below %g and at most %d); --optics p1|p2 "
                     "overrides", "1.0" if kind == "p1" else "2.0", score, max(lf.samples),
                     P1_THRESHOLD, P1_MAX_SAMPLES)
    else:
        kind = optics
        log.info("optics: plenoptic %s (--optics %s)", "1.0" if kind == "p1" else "2.0", optics)
    if method is None:
        method = "refocus" if kind == "p1" else DEFAULT
        why = ("shift-and-add of the sub-aperture views, refocused on the main subject"
               if kind == "p1" else "all in focus")
        log.info("method: %s (%s; --method overrides)", method, why)
    else:
        log.info("method: %s (--method)", method)
    return method


def _single_outputs(raw, out: Path, views, patches, side_by_side, anaglyph, patch_map,
                    overwrite) -> dict:
    """Every path a single-image extraction will write, checked before any work.

    Returns ``{"views": [((tag, pov, patch), path), ...], "sbs": path,
    "anaglyph": path}``; an existing one is refused unless ``overwrite``.
    """
    from holo2d.io import check_output_path, check_new, tagged_path
    from holo2d.output import patch_map_paths

    check_output_path(out, [raw])
    items = []
    for v_tag, v_pov in views:
        for p in (patches or [None]):
            tag = v_tag
            if patches is not None and len(patches) > 1:
                tag = "_".join(t for t in (tag, f"M{p:g}") if t)
            items.append(((v_tag, v_pov, p), tagged_path(out, tag)))
    res = {"views": items}
    paths = [path for _, path in items]
    if side_by_side:
        res["sbs"] = tagged_path(out, "sbs")
        paths.append(res["sbs"])
    if anaglyph:
        res["anaglyph"] = tagged_path(out, "anaglyph")
        paths.append(res["anaglyph"])
    if patch_map:
        for pm in patch_map_paths(patch_map):
            check_output_path(pm, [raw], suffixes=None)
            paths.append(pm)
    for path in paths:
        check_new(path, overwrite)
    return res


def _extract_sequence(raw, out, method, optics, opts, pov_xy, patches, options, height, fit,
                      bits, stereo, grid_views, view_step, combined, patch_map, save_camera,
                      fps, crf, exposure, flip, overwrite):
    """``extract`` on a video or frame sequence (:func:`holo2d.sequence.extract_sequence`)."""
    from holo2d import api
    from holo2d.sequence import extract_sequence, frame_source, is_video, work_folder

    if patches is not None and len(patches) > 1:
        raise InputError("a --patch range gives several images per frame; give one M for a "
                         "video or sequence")
    if combined:
        raise InputError("--side-by-side and --anaglyph work on single images; extract the "
                         "left and right videos with --stereo and combine them")
    if patch_map:
        raise InputError("--patch-map works on single images; extract one frame to see its map")
    views = api.view_povs(stereo, grid_views, view_step, pov_xy)
    from holo2d.io import tagged_path
    from holo2d.sequence import check_output_place
    check_output_place(out, frame_source(raw))      # before anything is replaced (-y)
    dests = [tagged_path(out, tag) for tag, _ in views] if is_video(out) else [out]
    existing = [d for d in dests if d.exists() and not (d.is_dir() and not any(d.iterdir()))]
    if existing and not overwrite:
        from holo2d.io import check_new
        check_new(existing[0], overwrite)
    cam = _camera(opts)
    first = next(iter(frame_source(raw).frames()), None)
    gain = 1.0 if first is None else _gain(first, exposure)
    if method is None:
        if first is None:
            method = DEFAULT
        else:     # the optics of the first frame; a grid detected on it serves every frame
            lf = api.prepare(first, cam)
            cam = lf.camera
            method = _choose_method(lf, None, optics)
    render_options = dict(options)
    if gain != 1.0:
        render_options["exposure"] = gain
    if flip is not None:
        render_options["flip"] = flip
    with _set_aside(existing) as aside:
        try:
            res = extract_sequence(raw, out, cam, method, views=views,
                                   patch=None if patches is None else patches[0], height=height,
                                   fit=fit, bits=bits, fps=fps, crf=crf, **render_options)
        except KeyboardInterrupt:
            aside.restore()
            work = work_folder(out)
            if work.is_dir():
                n = len(list(work.glob("*.png"))) // len(views)
                click.echo(f"holo2d: stopped; {n} extracted frame(s) kept in '{work}': give the "
                           "same command to resume", err=True)
            sys.exit(130)
    if res.already_done:
        log.info("%d frames were already extracted; %d more now", res.already_done, res.written)
    for path in res.outputs:
        click.echo(str(path))
    if save_camera:
        res.camera.save(save_camera)


class _Aside:
    def __init__(self, moved):
        self.moved = moved     # [(original, temporary)]

    def restore(self):
        for orig, tmp in self.moved:
            if not orig.exists():
                os.replace(tmp, orig)
        self.moved = []


@contextlib.contextmanager
def _set_aside(paths):
    """Move existing outputs (``--overwrite``) aside; remove them on success, restore on error."""
    import shutil
    import tempfile

    moved = []
    for p in paths:
        tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.old-", dir=p.parent))
        os.replace(p, tmp / p.name)
        moved.append((p, tmp / p.name))
    aside = _Aside(moved)
    try:
        yield aside
    except BaseException:
        aside.restore()
        for _, tmp in moved:
            shutil.rmtree(tmp.parent, ignore_errors=True)
        raise
    for orig, tmp in aside.moved:
        if tmp.is_dir():
            shutil.rmtree(tmp)
        else:
            tmp.unlink(missing_ok=True)
        shutil.rmtree(tmp.parent, ignore_errors=True)
