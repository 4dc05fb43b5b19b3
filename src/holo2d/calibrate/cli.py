"""``holo2d calibrate``: the command line of the calibration.
"""
from __future__ import annotations

import json
import logging

import click

from holo2d._cli_common import common_options
from holo2d.calibrate.pipeline import calibrate

log = logging.getLogger("holo2d.calibrate")


@click.command("calibrate")
@click.argument("raw", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True,
              help="Print the camera (SPEC §2 keys) and its confidence as JSON.")
@click.option("--white", type=click.Path(dir_okay=False), default=None,
              help="White / flat-field image of the same camera: the lens grid is measured on it.")
@click.option("--save-camera", type=click.Path(dir_okay=False), default=None,
              help="Write the detected camera as TOML, for reuse with --camera FILE.")
@common_options
def calibrate_command(raw, as_json, white, save_camera):
    """Detect the micro-lens grid of RAW: pitch, offset, rotation, grid, inversion, crop.

    \b
    Examples:
      holo2d calibrate raw.png
      holo2d calibrate raw.png --json
      holo2d calibrate raw.png --white white.png --save-camera camera.toml
    """
    from holo2d.api import warn_if_uncertain
    from holo2d.io import read_image

    image = read_image(raw)
    wimg = read_image(white) if white else None
    result = calibrate(image, white=wimg)
    log.info("calibration diagnostics: %s", json.dumps(result.diagnostics, default=float))
    warn_if_uncertain(result)     # the rule of holo2d extract (holo2d.api.UNCERTAIN)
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
    click.echo(f"confidence  {result.confidence:.2f}")
