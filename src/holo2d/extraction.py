"""The extraction of one input to its output files: what ``holo2d extract`` does.

:func:`extract_file` takes a raw (a still image, a holoscopic video, a folder
or glob of frames) and the options of ``holo2d extract`` as keywords, with
the same names, values and defaults as the command line parses them, checks
them all before anything is read, and writes every output: the camera from
the options (:func:`_camera_from_options`), the read, the render of every
point of view and patch size (:func:`holo2d.api.render`), the stereo and
anaglyph images, the patch-size map, the camera file; a video or sequence
goes frame by frame through :func:`holo2d.sequence.extract_sequence`.

The ``extract`` command (:mod:`holo2d.cli`) parses, echoes the paths and
maps errors to exit codes around it; ``holo2d batch`` (:mod:`holo2d.batch`)
calls it on every raw, so that a batch writes what ``holo2d extract`` writes,
byte for byte.  A bad option or input raises :class:`holo2d.errors.InputError`
(one line) before any output is written.
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from holo2d.errors import InputError
from holo2d.methods import DEFAULT

log = logging.getLogger("holo2d")


@dataclass
class Extracted:
    """What :func:`extract_file` wrote.

    Attributes
    ----------
    outputs : list of Path
        Every image, video, frame folder and patch-size map written, in order.
    camera : Camera
        The camera used (given, or detected on the raw).
    """

    outputs: list = field(default_factory=list)
    camera: object = None


class SequenceStopped(KeyboardInterrupt):
    """The extraction of a video or sequence was interrupted; what is done is kept.

    Its text (empty when no frame was kept) says where the extracted frames
    are and that the same extraction resumes there.
    """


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


def extract_file(raw, out, *, method=None, optics="auto", camera=None, pitch=None, pitch_x=None,
                 pitch_y=None, offset=None, rotation=None, grid=None, inverted=None,
                 rotate180=False, crop=None, pov="0,0", patch=None, shift=None, aperture=None,
                 lens_types=None, bayer=None, height=None, fit="crop", bits="8", exposure="auto",
                 flip=None, patch_map=None, focus=None, dof=None, stereo=None, side_by_side=False,
                 anaglyph=False, zero_parallax=True, views=None, view_step=1.0, fps=None, crf=18,
                 save_camera=None, white=None, overwrite=False, read_ahead=None,
                 on_output=None) -> Extracted:
    """Extract the 2D image(s) of the raw at ``raw`` into ``out``: ``holo2d extract RAW -o OUT``.

    The keywords are the options of ``holo2d extract`` (``holo2d extract
    --help``), by the same names and with the values its command line gives
    them (``pov="0,0"``, ``patch="6:14:0.5"``, ``views="3x3"``, ``bits="8"``,
    ``offset``/``crop`` as comma-separated text).  The camera is the one of
    ``camera`` (a TOML file, SPEC §2, or a RayCalibData file) and of the
    geometry options, its missing parts detected on the raw
    (:func:`holo2d.api.detect_camera`); the outputs are conditioned as SPEC §6
    says and written atomically.

    Parameters
    ----------
    raw : str or Path
        A raw image, a holoscopic video, a folder of frames or a glob.
    out : str or Path
        The output image; for a video or sequence, a folder or a video file.
    read_ahead : callable, optional
        Returns ``(image, data)`` when the raw was read ahead: its decoded
        float32 image, else its file's bytes, else ``(None, None)``.
    on_output : callable, optional
        Called with each output's path once it is written.

    Returns
    -------
    Extracted
        The paths written and the camera used.

    Raises
    ------
    InputError
        A bad option or input (one line), before any output is written.
    SequenceStopped
        A video or sequence interrupted; its extracted frames are kept.
    """
    written = Extracted()

    def wrote(path):
        written.outputs.append(Path(path))
        if on_output is not None:
            on_output(path)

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
        written.camera = _extract_sequence(raw, out, method, optics, opts, pov_xy, patches,
                                           options, height, fit, int(bits), stereo, grid_views,
                                           view_step, side_by_side or anaglyph, patch_map,
                                           save_camera, fps, crf, exposure, flip, overwrite,
                                           wrote)
        return written

    outputs = _single_outputs(raw, out, api.view_povs(stereo, grid_views, view_step, pov_xy),
                              patches, side_by_side, anaglyph, patch_map, overwrite)
    from holo2d.io import read_image
    image, data = (None, None) if read_ahead is None else read_ahead()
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
        wrote(path)
    if patch_map:
        for path in write_patch_map(patch_map, pmap, results[0][1].shape[:2], inputs=[raw]):
            wrote(path)
    if save_camera:
        camera.save(save_camera)
    written.camera = camera
    return written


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
                      fps, crf, exposure, flip, overwrite, wrote):
    """``extract`` on a video or frame sequence (:func:`holo2d.sequence.extract_sequence`).

    Calls ``wrote`` with each output; returns the camera used.
    """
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
                raise SequenceStopped(f"stopped; {n} extracted frame(s) kept in '{work}': give "
                                      "the same command to resume") from None
            raise SequenceStopped("") from None
    if res.already_done:
        log.info("%d frames were already extracted; %d more now", res.already_done, res.written)
    for path in res.outputs:
        wrote(path)
    if save_camera:
        res.camera.save(save_camera)
    return res.camera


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
