"""``holo2d calibrate``: the command line of the calibration.
"""
from __future__ import annotations

import json
import logging
import math

import click

from holo2d.cli import common_options
from holo2d.errors import InputError
from holo2d.calibrate.pipeline import calibrate

log = logging.getLogger("holo2d.calibrate")


@click.command("calibrate")
@click.argument("raw", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True,
              help="Print the camera (SPEC §2 keys) and its confidence as JSON.")
@click.option("--white", type=click.Path(dir_okay=False), default=None,
              help="White / flat-field image of the same camera: the lens grid and aperture are measured on it.")
@click.option("--save-camera", type=click.Path(dir_okay=False), default=None,
              help="Write the detected camera (with its lens-aperture keys) as TOML, for --camera FILE.")
@click.option("--pitch", type=float, default=None,
              help="The micro-image pitch, if known: held fixed, the rest detected.")
@click.option("--grid", type=click.Choice(["square", "hex"]), default=None,
              help="The grid type, if known: held fixed, the rest detected.")
@click.option("--rotation", type=float, default=None, help="The grid rotation (degrees), if known.")
@click.option("--inverted/--upright", default=None, help="Inverted (Keplerian) micro-images, if known.")
@click.option("--camera", "camera_file", type=click.Path(dir_okay=False), default=None,
              help="Camera TOML or Raytrix RayCalibData .xml: what it gives is held (its lens types too), "
                   "the rest detected.")
@common_options
def calibrate_command(raw, as_json, white, save_camera, pitch, grid, rotation, inverted, camera_file=None):
    """Detect the micro-lens grid of RAW: pitch, offset, rotation, grid, inversion, crop, aperture.

    What is given (--pitch, --grid, --rotation, --inverted/--upright) is held
    and the rest detected.  An ambiguous grid is refused with both candidates
    and the options that choose one.

    \b
    Examples:
      holo2d calibrate raw.png
      holo2d calibrate raw.png --json
      holo2d calibrate raw.png --pitch 74.7 -v
      holo2d calibrate raw.png --white white.png --save-camera camera.toml
    """
    from holo2d import api
    from holo2d.io import read_image

    if pitch is not None and not (math.isfinite(pitch) and pitch > 0):
        raise InputError(f"--pitch must be a positive finite number of pixels, got {pitch}")
    given = {k: v for k, v in (("pitch", pitch), ("grid", grid), ("rotation", rotation),
                               ("inverted", inverted)) if v is not None}
    image = read_image(raw)
    if camera_file:
        given = dict(_camera_keys(camera_file, image), **given)
    wimg = read_image(white) if white else None
    result = calibrate(image, white=wimg, given=given)
    d = result.diagnostics
    if given:
        log.info("given: %s; detected: %s", ", ".join(d["given"]), ", ".join(d["detected"]))
    log.info("calibration diagnostics: %s", json.dumps(d, default=float))
    api.warn_if_contradicted(result)
    api.warn_if_uncertain(result)
    alt = d.get("family", {}).get("alternative")
    if result.confidence < api.UNCERTAIN and alt:
        log.warning("warning: the other candidate grid is pitch %.3f x %.3f px, %s; choose it with %s",
                    alt["pitch_x"], alt["pitch_y"], alt["grid"], alt["option"])
    if save_camera:
        result.camera.save(save_camera)
    if as_json:
        click.echo(json.dumps(result.to_dict()))
        return
    cam = result.camera
    click.echo(f"grid        {cam.grid}")
    click.echo(f"pitch       {cam.pitch_x:.3f} x {cam.pitch_y:.3f} px")
    click.echo(f"rotation    {cam.rotation:.3f} deg")
    click.echo(f"offset      ({cam.offset_x:.2f}, {cam.offset_y:.2f}) px in the cropped image")
    click.echo(f"crop        {list(cam.crop)} (up, down, left, right)")
    click.echo(f"inverted    {'yes' if cam.inverted else 'no'}")
    click.echo("aperture    " + (f"radius {cam.aperture_radius:.2f} px (dark gaps between the micro-images)"
                                 if cam.aperture_radius is not None else "none (the micro-images fill their cells)"))
    click.echo(f"confidence  {result.confidence:.2f}")
    lt = d.get("lens_types", {})
    click.echo("lens types  " + (", ".join(f"{list(t.offset)} focus {t.focus_patch:.2f}" for t in cam.lens_types)
                                 + f" (confidence {lt.get('confidence', 0):.2f}, {lt.get('from')})"
                                 if cam.lens_types else "one (all micro-images alike)"))


def _camera_keys(path, image) -> dict:
    """The keys a camera file gives (TOML, or RayCalibData XML for this raw), as a prior."""
    from pathlib import Path

    from holo2d import raycalib
    from holo2d.camera import Camera, tomllib
    if raycalib.is_raycalib(path):
        return raycalib.camera_keys(path, image)
    Camera.load(path)                                  # checks the file
    d = dict(tomllib.loads(Path(path).read_text()))
    for key in ("confidence", "lens_types_confidence"):
        d.pop(key, None)
    return d
