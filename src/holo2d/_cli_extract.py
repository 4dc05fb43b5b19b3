"""``holo2d extract``: one holoscopic image in, 2D image(s) out."""
from __future__ import annotations

import logging
import sys
from pathlib import Path

import click
import numpy as np

from holo2d._cli_common import common_options
from holo2d.errors import InputError

log = logging.getLogger("holo2d")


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
    from holo2d.camera import Camera
    geometry = {k: o[k] for k in ("pitch", "pitch_x", "pitch_y", "offset", "rotation", "grid",
                                  "inverted", "rotate180", "crop") if o[k] not in (None, False)}
    if o["camera"]:
        cam = Camera.load(o["camera"])
    elif "pitch" in geometry or "pitch_x" in geometry:
        cam = None
    else:
        if geometry:
            raise InputError("geometry options need --pitch (or --camera FILE); "
                             "or give none and let holo2d detect the grid")
        return None
    fields = {}
    if "pitch" in geometry:
        fields["pitch_x"] = fields["pitch_y"] = geometry["pitch"]
    for key in ("pitch_x", "pitch_y", "rotation", "grid", "inverted", "rotate180"):
        if key in geometry:
            fields[key] = geometry[key]
    if "grid" in fields and fields["grid"] == "hex" and "pitch" in geometry and "pitch_y" not in geometry:
        fields["pitch_y"] = None
    if "offset" in geometry:
        fields["offset_x"], fields["offset_y"] = _floats(geometry["offset"], 2, "--offset")
    if "crop" in geometry:
        fields["crop"] = tuple(int(v) for v in _floats(geometry["crop"], 4, "--crop"))
    if cam is None:
        return Camera(**fields)
    return cam.replace(**fields)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("raw", type=click.Path())
@click.option("-o", "--output", "out", required=True, type=click.Path(),
              help="Output image (.png, .tif, .bmp); for a video or frame sequence RAW, "
                   "a folder or a video file (.mp4, .mkv, ...).")
@click.option("-m", "--method", default="dapbe", show_default=True,
              help="ave, vsbe, sspe, sspbe, dme, dbe or dapbe.")
@click.option("--camera", type=click.Path(dir_okay=False), help="Camera TOML file (SPEC §2).")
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
@click.option("--aperture", type=float, default=None, help="Blending aperture (sigma / PS).")
@click.option("--bayer", type=click.Choice(["RGGB", "BGGR", "GRBG", "GBRG"]),
              help="RAW is a Bayer mosaic with this pattern (dbe demosaics in the projection).")
@click.option("--height", type=int, default=1080, show_default=True, help="Output height.")
@click.option("--fit", type=click.Choice(["crop", "pad", "none"]), default="crop",
              show_default=True, help="Meet the holoscopic aspect by cutting or black bars.")
@click.option("--bits", type=click.Choice(["8", "16"]), default="8", show_default=True)
@click.option("--patch-map", type=click.Path(dir_okay=False),
              help="Write the patch-size map (.npy and a viewable .png beside it).")
@click.option("--stereo", type=float, help="Write a left/right pair BASELINE samples apart.")
@click.option("--side-by-side", is_flag=True, help="With --stereo: also a side-by-side image.")
@click.option("--anaglyph", is_flag=True, help="With --stereo: also a red-cyan anaglyph.")
@click.option("--views", help="RxC grid of PoVs (autostereoscopic displays).")
@click.option("--view-step", type=float, default=1.0, show_default=True,
              help="PoV spacing in samples for --views.")
@click.option("--fps", type=click.FloatRange(min=0.01), default=None,
              help="Video output: frame rate (default the input video's, 25 for image files).")
@click.option("--crf", type=click.IntRange(0, 51), default=18, show_default=True,
              help="Video output: H.264/VP9 quality (lower is better).")
@click.option("--save-camera", type=click.Path(dir_okay=False),
              help="Save the camera used (detected or given) as TOML.")
@common_options
def extract(raw, out, method, camera, pitch, pitch_x, pitch_y, offset, rotation, grid,
            inverted, rotate180, crop, pov, patch, aperture, bayer, height, fit, bits, patch_map,
            stereo, side_by_side, anaglyph, views, view_step, fps, crf, save_camera):
    """Extract 2D image(s) from a holoscopic image RAW.

    RAW may also be a holoscopic video (.mp4, .mov, .mkv, .avi, .webm), a
    folder of frames or a quoted glob ('frames/*.png'): every frame is
    extracted with one camera, into a folder or a video file; a stopped run
    resumes when the same command is given again.

    \b
    Examples:
      holo2d extract raw.png -o out.png                       (detect grid, DAPBe)
      holo2d extract raw.png -o out.png --pitch 75 --inverted --patch-map pm.npy
      holo2d extract raw.png -o f.png --method sspbe --patch 6:14:0.5 --camera cam.toml
      holo2d extract raw.png -o s.png --camera cam.toml --stereo 6 --anaglyph
      holo2d extract raw.png -o v.png --camera cam.toml --views 3x3 --view-step 4
      holo2d extract shot.mp4 -o shot_2d.mp4 --camera cam.toml       (video)
      holo2d extract 'frames/*.png' -o frames_2d/ --pitch 28        (sequence)
    """
    from holo2d import api
    from holo2d.io import check_output_path, tagged_path, write_image

    opts = dict(pitch=pitch, pitch_x=pitch_x, pitch_y=pitch_y, offset=offset, rotation=rotation,
                grid=grid, inverted=inverted, rotate180=rotate180, crop=crop, camera=camera)
    from holo2d.sequence import is_sequence

    out = Path(out)
    sequence = is_sequence(raw)
    if not sequence:
        check_output_path(out, [raw])
    if patch_map:
        pm = Path(patch_map)
        if pm.suffix.lower() != ".npy":
            raise InputError(f"--patch-map must end in .npy, got '{pm}'")
        if not (pm.parent if str(pm.parent) else Path(".")).is_dir():
            raise InputError(f"cannot write '{pm}': folder '{pm.parent}' does not exist; create it first")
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
    m = api.get_method(method)
    options = {}
    if aperture is not None:
        options["aperture"] = aperture
    if bayer is not None:
        options["bayer"] = bayer
    if sequence:
        _extract_sequence(raw, out, method, _camera_from_options(opts), pov_xy, patches,
                          options, height, fit, int(bits), stereo, grid_views, view_step,
                          side_by_side or anaglyph, patch_map, save_camera, fps, crf)
        return

    image = api.read(raw)
    cam = _camera_from_options(opts)
    lf = api.prepare(image, cam)
    log.info("camera: %s", lf.camera.to_dict())
    log.info("%d x %d complete micro-images of %d x %d samples", *lf.grid_shape[::-1],
             *lf.samples[::-1])

    results = []  # (path, image)
    pmap = None
    from holo2d.progress import progress
    jobs = [(v_tag, v_pov, p) for v_tag, v_pov in api.view_povs(stereo, grid_views, view_step, pov_xy)
            for p in (patches or [None])]
    for v_tag, v_pov, p in progress(jobs, desc=method, unit="image"):
        ex = api.render(lf, method, pov=v_pov, patch=p, height=height, fit=fit,
                        patch_map=bool(patch_map) and m.has_patch_map, **options)
        tag = v_tag
        if patches is not None and len(patches) > 1:
            tag = "_".join(t for t in (tag, f"M{p:g}") if t)
        results.append((tagged_path(out, tag), ex.image))
        if ex.patch_map is not None and pmap is None:
            pmap = ex.patch_map
    if stereo is not None and (side_by_side or anaglyph):
        left = next(img for path, img in results if path.stem.endswith("_left"))
        right = next(img for path, img in results if path.stem.endswith("_right"))
        if side_by_side:
            results.append((tagged_path(out, "sbs"), np.concatenate([left, right], axis=1)))
        if anaglyph:
            results.append((tagged_path(out, "anaglyph"), api.anaglyph(left, right)))
    for path, img in results:
        write_image(path, img, bits=int(bits), inputs=[raw])
        click.echo(str(path))
    if patch_map:
        if pmap is None:
            raise InputError(f"method '{method}' has no patch-size map; use dapbe, dme or dbe")
        write_patch_map(Path(patch_map), pmap, inputs=[raw])
        click.echo(str(patch_map))
    if save_camera:
        lf.camera.save(save_camera)


def _extract_sequence(raw, out, method, cam, pov_xy, patches, options, height, fit, bits,
                      stereo, grid_views, view_step, combined, patch_map, save_camera, fps, crf):
    """``extract`` on a video or frame sequence (:func:`holo2d.sequence.extract_sequence`)."""
    from holo2d import api
    from holo2d.sequence import extract_sequence, work_folder

    if patches is not None and len(patches) > 1:
        raise InputError("a --patch range gives several images per frame; give one M for a "
                         "video or sequence")
    if combined:
        raise InputError("--side-by-side and --anaglyph work on single images; extract the "
                         "left and right videos with --stereo and combine them")
    if patch_map:
        raise InputError("--patch-map works on single images; extract one frame to see its map")
    views = api.view_povs(stereo, grid_views, view_step, pov_xy)
    try:
        res = extract_sequence(raw, out, cam, method, views=views,
                               patch=None if patches is None else patches[0], height=height,
                               fit=fit, bits=bits, fps=fps, crf=crf, **options)
    except KeyboardInterrupt:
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


def write_patch_map(path: Path, pmap: np.ndarray, inputs=()) -> None:
    """Write a patch-size map as .npy and as a viewable 8-bit PNG beside it."""
    import io as _io

    from holo2d.io import atomic_write, write_image
    buf = _io.BytesIO()
    np.save(buf, np.asarray(pmap, dtype=np.float32))
    atomic_write(path, buf.getvalue())
    lo, hi = float(np.nanmin(pmap)), float(np.nanmax(pmap))
    vis = (np.asarray(pmap, np.float64) - lo) / (hi - lo) if hi > lo else np.zeros_like(pmap)
    write_image(path.with_suffix(".png"), np.nan_to_num(vis), bits=8, inputs=inputs)
