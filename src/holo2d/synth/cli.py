"""``holo2d synth``: render a named synthetic scene and its ground truth to a folder."""
from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import click
import numpy as np

from holo2d.cli import common_options
from holo2d.camera import GRIDS, Camera
from holo2d.errors import InputError
from holo2d.io import atomic_write, check_new, write_image
from holo2d.output import write_patch_map
from holo2d.synth.catalogue import SCENES
from holo2d.synth.synthetic import DEFAULT_MICRO_IMAGES, DEFAULT_PITCH, synthesize

log = logging.getLogger("holo2d")

FILES = ("raw.png", "gt.png", "patch_map.npy", "patch_map.png", "camera.toml", "scene.json")


def _number(name, text, *, integer=False, minimum=None, positive=False):
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InputError(f"--{name} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise InputError(f"--{name} must be finite, got {text!r}")
    if integer:
        if not value.is_integer():
            raise InputError(f"--{name} must be a whole number, got {text!r}")
        value = int(value)
    if positive and value <= 0:
        raise InputError(f"--{name} must be > 0, got {text!r}")
    if minimum is not None and value < minimum:
        raise InputError(f"--{name} must be >= {minimum}, got {text!r}")
    return value


def _pair(name, text, sep=",", integer=False, positive=False):
    parts = str(text).lower().replace("x", sep).split(sep) if sep == "x" else str(text).split(sep)
    if len(parts) != 2:
        example = "640x480" if sep == "x" else "1.5,-2"
        raise InputError(f"--{name} must be two numbers like {example}, got {text!r}")
    return tuple(_number(name, p.strip(), integer=integer, positive=positive) for p in parts)


def _scene_options(items):
    out = {}
    for item in items:
        if "=" not in item:
            raise InputError(f"--set must be KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


@click.command("synth", epilog="""\b
Examples:
  holo2d synth --list
  holo2d synth three_planes -o scene/
  holo2d synth slanted -o s/ --pitch 35.5 --inverted --noise 0.01 --seed 3
  holo2d synth random -o r/ --grid hex --rotation 2 --bayer --vignetting 0.3 --shape 720x540
  holo2d synth random -o mf/ --grid hex --pitch 32,27.7128 --aperture 0.95 --lens-types 6,9,12
  holo2d extract scene/raw.png -o out.png --camera scene/camera.toml
""")
@click.argument("scene", required=False)
@click.option("-o", "--output", "out", metavar="DIR", help="Output folder (created if missing).")
@click.option("--list", "list_scenes", is_flag=True, help="List the named scenes and exit.")
@click.option("--pitch", default=str(int(DEFAULT_PITCH)), show_default=True,
              help="Micro-image pitch in px, or PX,PY (elliptical micro-images).")
@click.option("--grid", default="square", show_default=True, help="square or hex.")
@click.option("--inverted", is_flag=True, help="Micro-images rotated 180° (Keplerian).")
@click.option("--rotation", default="0", show_default=True, help="Grid rotation, degrees.")
@click.option("--offset", default=None, metavar="X,Y", help="Centre of micro-image (0, 0); default pitch/2.")
@click.option("--shape", default=None, metavar="WxH",
              help=f"Raw size in px; default {DEFAULT_MICRO_IMAGES[0]}x{DEFAULT_MICRO_IMAGES[1]} micro-images.")
@click.option("--micro-images", default=None, metavar="KxL", help="Micro-images across and down (default shape).")
@click.option("--border", default="0", show_default=True, help="Px of incomplete micro-images added around (cropped by camera.toml).")
@click.option("--noise", default="0", show_default=True, help="Gaussian sensor noise, std in [0, 1] units.")
@click.option("--poisson", default=None, metavar="PHOTONS", help="Shot noise: photons at full scale.")
@click.option("--bayer", is_flag=True, help="Write an RGGB Bayer mosaic as raw.png.")
@click.option("--vignetting", default="0", show_default=True, help="Micro-lens vignetting strength (0-1).")
@click.option("--aperture", default="0", show_default=True, help="Circular micro-images: radius / half pitch (0 = off).")
@click.option("--defocus", default="0", show_default=True, help="Blur sigma in samples per sample of |M - focus|.")
@click.option("--focus", default=None, metavar="M", help="In-focus patch size (default mid-range).")
@click.option("--lens-types", default=None, metavar="M1,M2,M3",
              help="Multi-focus micro-lenses: the focus patch size of each type, one type per "
                   "sub-lattice (hex: 3 types); thin-lens disc of |M - Mt| samples.")
@click.option("--supersample", default="4", show_default=True, help="Sub-samples per pixel and axis.")
@click.option("--seed", default="0", show_default=True, help="Seed of the random scene and the noise.")
@click.option("--pov", default="0,0", show_default=True, metavar="X,Y", help="Point of view of gt.png and the patch maps.")
@click.option("--gt-height", default=None, metavar="H", help="Height of gt.png (area-averaged); default X resolution.")
@click.option("--gray", is_flag=True, help="Gray scene instead of RGB.")
@click.option("--set", "scene_set", multiple=True, metavar="KEY=VALUE",
              help="A scene option, e.g. --set patch_size=8 (plane) or --set m_range=[6,13] (slanted).")
@click.option("-y", "--overwrite", is_flag=True, help="Replace the files of an earlier run in DIR.")
@common_options
def synth_command(scene, out, list_scenes, pitch, grid, inverted, rotation, offset, shape, micro_images,
                  border, noise, poisson, bayer, vignetting, aperture, defocus, focus, lens_types, supersample, seed,
                  pov, gt_height, gray, scene_set, overwrite):
    """Render a synthetic holoscopic SCENE with its ground truth into DIR.

    Writes raw.png (16-bit raw image), gt.png (all-in-focus ground truth at
    the PoV), patch_map.npy (patch size per micro-image, L x K), patch_map.png
    (the per-pixel patch-size map, colour-coded), camera.toml (the true
    geometry, with its lens types) and scene.json (every option).
    """
    if list_scenes:
        width = max(len(n) for n in SCENES)
        for name, builder in SCENES.items():
            click.echo(f"{name:<{width}}  {builder.description}")
        return
    if not scene:
        raise InputError("give a SCENE name (holo2d synth --list shows them)")
    if scene not in SCENES:
        raise InputError(f"unknown scene '{scene}'; choose one of {', '.join(SCENES)}")
    if not out:
        raise InputError("give an output folder with -o DIR")
    if grid not in GRIDS:
        raise InputError(f"--grid must be square or hex, got {grid!r}")
    if "," in pitch:
        px, py = _pair("pitch", pitch, positive=True)
    else:
        px, py = _number("pitch", pitch, positive=True), None
    cam_kw = {"pitch_x": px, "pitch_y": py, "grid": grid, "inverted": inverted,
              "rotation": _number("rotation", rotation)}
    if offset is not None:
        cam_kw["offset_x"], cam_kw["offset_y"] = _pair("offset", offset)
    if lens_types is not None:
        focus_m = [_number("lens-types", v.strip(), positive=True) for v in str(lens_types).split(",")]
        cam_kw["lens_types"] = [{"offset": (i, 0), "focus_patch": m} for i, m in enumerate(focus_m)]
    camera = Camera(**cam_kw)
    kw = {}
    if shape is not None:
        w, h = _pair("shape", shape, sep="x", integer=True, positive=True)
        kw["shape"] = (h, w)
    if micro_images is not None:
        if shape is not None:
            raise InputError("give --shape or --micro-images, not both")
        kw["micro_images"] = _pair("micro-images", micro_images, sep="x", integer=True, positive=True)
    if poisson is not None:
        kw["poisson"] = _number("poisson", poisson, positive=True)
    if focus is not None:
        kw["focus"] = _number("focus", focus, positive=True)
    options = dict(
        border=_number("border", border, integer=True, minimum=0),
        noise=_number("noise", noise, minimum=0), bayer=bayer,
        vignetting=_number("vignetting", vignetting, minimum=0),
        aperture=_number("aperture", aperture, minimum=0),
        defocus=_number("defocus", defocus, minimum=0),
        supersample=_number("supersample", supersample, integer=True, positive=True),
        seed=_number("seed", seed, integer=True, minimum=0), **kw)
    if gray:
        options["gray"] = True
    options.update(_scene_options(scene_set))
    pov_xy = _pair("pov", pov)
    half = min(camera.pitch_x, camera.pitch_y) / 2
    if max(abs(v) for v in pov_xy) > half:
        raise InputError(f"--pov {pov} is outside the micro-image (|x|, |y| <= {half:g})")
    gt_h = None if gt_height is None else _number("gt-height", gt_height, integer=True, positive=True)

    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"cannot write to '{out_dir}': it is a file, not a folder")
    for name in FILES:      # the one overwrite rule (holo2d.io.check_new)
        check_new(out_dir / name, overwrite)

    syn = synthesize(scene, camera=camera, **options)
    out_dir.mkdir(parents=True, exist_ok=True)
    log.info("rendered %s: %dx%d raw, %s micro-images", scene, syn.shape[1], syn.shape[0],
             "x".join(str(v) for v in syn.metadata["grid_shape"][::-1]))
    gt = syn.gt(pov=pov_xy, out_height=gt_h)
    pm = syn.patch_map(pov=pov_xy, per="micro_image")
    pix = syn.patch_map(pov=pov_xy, per="pixel")

    write_image(out_dir / "raw.png", syn.raw, bits=16)
    write_image(out_dir / "gt.png", gt, bits=16)
    write_patch_map(out_dir / "patch_map.png", pm, pix.shape, picture=pix)
    syn.camera.save(out_dir / "camera.toml")
    meta = dict(syn.metadata)
    meta["pov"] = list(pov_xy)
    meta["files"] = {
        "raw.png": {"shape": list(syn.raw.shape), "bits": 16,
                    "content": "raw sensor image" + (f", {meta['bayer_pattern']} Bayer mosaic" if bayer else "")},
        "gt.png": {"shape": list(gt.shape), "bits": 16, "pov": list(pov_xy), "out_height": gt_h,
                   "content": "all-in-focus ground truth over the extent of the complete micro-images"},
        "patch_map.npy": {"shape": list(pm.shape), "content": "patch size M per complete micro-image [l, k]"},
        "patch_map.png": {"shape": list(pix.shape), "range": [float(np.nanmin(pix)), float(np.nanmax(pix))],
                          "content": "per-pixel patch size, viridis from min to max, scale bar at the bottom"},
        "camera.toml": {"content": "the true camera (SPEC §2)"},
    }
    atomic_write(out_dir / "scene.json", (json.dumps(meta, indent=2) + "\n").encode())
    click.echo(f"wrote {', '.join(FILES)} to {out_dir}")
