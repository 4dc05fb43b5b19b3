"""``holo2d metrics``: rate 2D extractions (SPEC §8)."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import sys

import click

from holo2d.cli import common_options
from holo2d.errors import InputError

#: metric name -> (needs, format for the text table)
METRICS = {
    "niqe": (None, "{:.4f}"),
    "brisque": (None, "{:.4f}"),
    "aqi": (None, "{:.6f}"),
    "psnr": ("reference", "{:.2f}"),
    "ssim": ("reference", "{:.4f}"),
    "seam": ("camera", "{:.3f}"),
    "hiq": (None, "{:.4f}"),
    "reprojection": ("raw", "{:.4f}"),
}


def parse_shape(text: str) -> tuple:
    """``'HxW'`` -> ``(H, W)``."""
    try:
        h, w = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--source-shape '{text}' is not HxW (e.g. 3744x5616, height first)") \
            from None
    if h <= 0 or w <= 0:
        raise InputError(f"--source-shape '{text}' must be positive (HxW, height first)")
    return h, w


def load_camera(path):
    """The camera of a TOML file (:meth:`holo2d.camera.Camera.load`, imported when needed)."""
    from holo2d.camera import Camera

    return Camera.load(path)


def rate(image, names, reference=None, camera=None, source_shape=None, border=0,
         extent=None, niqe_model=None, brisque_model=None, light_field=None) -> dict:
    """The metrics ``names`` of one image, as a dict name -> value.

    The 8-bit levels and MATLAB gray image that NIQE, BRISQUE and AQI start
    from are computed once here; the metrics give the same numbers on them
    as on ``image`` itself.
    """
    from holo2d import metrics as m
    from holo2d.metrics._input import check_image
    from holo2d.metrics._matlab import im2uint8, rgb2gray

    out = {}
    levels = gray = None
    if {"niqe", "brisque", "aqi"} & set(names):
        levels = im2uint8(check_image(image))
        gray = rgb2gray(levels) if levels.ndim == 3 else levels
    for name in names:
        if name == "niqe":
            out[name] = m.niqe(gray, model=niqe_model)
        elif name == "brisque":
            out[name] = m.brisque(gray, model=brisque_model)
        elif name == "aqi":
            out[name] = m.aqi(levels)
        elif name == "psnr":
            out[name] = m.psnr(image, reference, border=border)
        elif name == "ssim":
            out[name] = m.ssim(image, reference, border=border)
        elif name == "seam":
            out[name] = m.seam_index(image, camera, source_shape, extent=extent)
        elif name == "hiq":
            out[name] = m.hiq(image)
        elif name == "reprojection":
            out[name] = m.reprojection_score(image, light_field)
    return out


_WORKER = {}


_SETTINGS = ("names", "reference", "camera", "source_shape", "border", "extent", "niqe_model",
             "brisque_model", "light_field")


def _init_worker(names, reference, camera, source_shape, border, extent, niqe_model=None,
                 brisque_model=None, light_field=None, quiet=None) -> None:
    """Set what every image is rated with (in this process, or in a worker process)."""
    if quiet is not None:
        from holo2d.progress import set_quiet
        set_quiet(quiet)
    _WORKER.update(names=names, reference=reference, camera=camera,
                   source_shape=source_shape, border=border, extent=extent,
                   niqe_model=niqe_model, brisque_model=brisque_model,
                   light_field=light_field)


def _rate_file(path) -> dict:
    """Read and rate one file (in this process or in a worker); InputError names the file."""
    from holo2d.io import read_image

    w = _WORKER
    image = read_image(path)
    try:
        values = rate(image, *(w[k] for k in _SETTINGS))
    except InputError as exc:
        raise InputError(f"cannot rate '{path}': {exc}") from None
    return {"file": str(path), **values}


def _rate_files(paths, jobs: int) -> list:
    """Rate ``paths`` in order, in ``jobs`` worker processes (1: in this process)."""
    from holo2d.progress import progress

    if jobs <= 1 or len(paths) <= 1:
        return [_rate_file(p) for p in progress(paths, total=len(paths), desc="metrics",
                                                 unit="img")]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    init = tuple(_WORKER[k] for k in _SETTINGS) + (True,)
    with ProcessPoolExecutor(max_workers=min(jobs, len(paths)),
                             mp_context=multiprocessing.get_context("spawn"),
                             initializer=_init_worker, initargs=init) as pool:
        results = pool.map(_rate_file, paths)
        return list(progress(results, total=len(paths), desc="metrics", unit="img"))


def _json_value(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _format(rows, names, fmt) -> str:
    if fmt == "json":
        return json.dumps([{k: _json_value(v) for k, v in row.items()} for row in rows],
                          indent=2, allow_nan=False) + "\n"
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=["file", *names], lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
        return buf.getvalue()
    table = [["file", *names]]
    for row in rows:
        table.append([row["file"]] + [METRICS[n][1].format(row[n]) for n in names])
    widths = [max(len(r[i]) for r in table) for i in range(len(table[0]))]
    lines = ["  ".join(c.ljust(widths[0]) if i == 0 else c.rjust(widths[i])
                       for i, c in enumerate(r)) for r in table]
    return "\n".join(lines) + "\n"


def train_niqe_files(folder, out) -> int:
    """``--train-niqe DIR -o model.npz``: fit NIQE's pristine model on the images of DIR."""
    from pathlib import Path

    from holo2d.io import atomic_write, read_image
    from holo2d.metrics.niqe import train_niqe

    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"--train-niqe '{folder}' is not a folder; give a folder of pristine "
                         "images")
    suffixes = {".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp"}
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in suffixes and p.is_file())
    if not files:
        raise InputError(f"no image (png, tif, jpg, bmp) in '{folder}'; give a folder of "
                         "pristine images")

    def images():
        for p in files:
            try:
                yield read_image(p)
            except InputError as exc:
                raise InputError(f"cannot read '{p}': {exc}") from None
    try:
        mu, cov = train_niqe(images())
    except InputError as exc:
        raise InputError(f"--train-niqe: {exc}") from None
    buf = io.BytesIO()
    import numpy as np
    np.savez(buf, mu_pris_param=mu, cov_pris_param=cov)
    atomic_write(out, buf.getvalue())
    return len(files)


@click.command("metrics")
@click.argument("images", nargs=-1, required=False, metavar="IMG...")
@click.option("-r", "--reference", metavar="GT",
              help="Ground-truth image: adds PSNR and SSIM.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list (SPEC §8 keys).")
@click.option("--csv", "as_csv", is_flag=True, help="Print CSV.")
@click.option("--normalise", "--normalize", "normalise", is_flag=True,
              help="Min-max normalise every metric over the given images (thesis §5.2).")
@click.option("--camera", metavar="FILE.toml",
              help="Camera of the raw image: adds the patch-seam index (key 'seam') of "
                   "extractions as 'holo2d extract --fit none' writes them.")
@click.option("--source-shape", metavar="HxW",
              help="Size of the pre-processed raw image, height first (with --camera).")
@click.option("--raw", metavar="RAW",
              help="The raw image the extractions came from (with --camera): adds the "
                   "raw-referenced score (key 'reprojection').")
@click.option("--border", type=click.IntRange(min=0), default=0, show_default=True,
              help="Pixels ignored at each edge by PSNR and SSIM.")
@click.option("-j", "--jobs", type=click.IntRange(min=0), default=1, show_default=True,
              help="Worker processes for many images (0: one per CPU core).")
@click.option("-m", "--metric", "chosen", multiple=True, type=click.Choice(list(METRICS)),
              help="Only these metrics (repeatable). Default: niqe, brisque, aqi, plus "
                   "psnr/ssim with --reference and seam with --camera.")
@click.option("--niqe-model", metavar="MODEL.npz",
              help="NIQE with another pristine model: 'synthetic' (fitted on synthetic "
                   "ground truths, shipped) or a file written by --train-niqe.")
@click.option("--brisque-model", metavar="MODEL",
              help="BRISQUE with another SVR: 'synthetic' (fitted on synthetic extractions, "
                   "shipped) or a libsvm model file with MODEL.range beside it.")
@click.option("--train-niqe", "train_dir", metavar="DIR",
              help="Fit NIQE's pristine model on the images in DIR; write it to -o.")
@click.option("-o", "--output", metavar="MODEL.npz", help="Where --train-niqe writes the model.")
@common_options
def metrics_command(images, reference, as_json, as_csv, normalise, camera, source_shape, raw,
                    border, jobs, chosen, niqe_model, brisque_model, train_dir, output):
    """Rate 2D images with NIQE, BRISQUE and AQI (and PSNR/SSIM, seam index).

    \b
    NIQE and BRISQUE: lower is better; AQI, PSNR, SSIM, hiq: higher is better;
    seam: 1 = no patch seams.
    \b
    Examples:
      holo2d metrics out/*.png
      holo2d metrics out.png --reference scene/gt.png --json
      holo2d metrics out.png --camera scene/camera.toml --source-shape 1080x1920
      holo2d metrics study/*.png --normalise --csv -j 0 > scores.csv
      holo2d metrics out/*.png -m hiq -m niqe --niqe-model synthetic
      holo2d metrics out/*.png --raw raw.png --camera camera.toml -m reprojection
      holo2d metrics --train-niqe pristine/ -o model.npz
    """
    from holo2d.io import read_image
    from holo2d.metrics import normalise_minmax

    if train_dir is not None:
        if images:
            raise InputError("--train-niqe fits a model and rates nothing; drop the images "
                             "or --train-niqe")
        if output is None:
            raise InputError("--train-niqe needs -o MODEL.npz, where to write the model")
        n = train_niqe_files(train_dir, output)
        sys.stderr.write(f"NIQE model fitted on {n} images written to {output}\n")
        return
    if output is not None:
        raise InputError("-o goes with --train-niqe; metrics are printed to stdout")
    if not images:
        raise InputError("give the images to rate (IMG...), or --train-niqe DIR -o MODEL.npz")
    if as_json and as_csv:
        raise InputError("give --json or --csv, not both")
    if camera is None and source_shape is not None:
        raise InputError("--source-shape goes with --camera; give the camera file too")
    if raw is not None and camera is None:
        raise InputError("--raw needs the camera of the raw; give --camera FILE.toml too")
    lf = None
    if raw is not None:
        from holo2d import api
        lf = api.prepare(raw, load_camera(camera))
        if source_shape is None:
            source_shape = "x".join(str(v) for v in lf.shape[:2])
    if camera is not None and source_shape is None:
        raise InputError("--camera needs --source-shape HxW, the size of the pre-processed "
                         "raw image the extractions came from")
    names = list(dict.fromkeys(chosen)) or (
        ["niqe", "brisque", "aqi"] + (["psnr", "ssim"] if reference else [])
        + (["seam"] if camera else []) + (["reprojection"] if raw else []))
    for name in names:
        need = METRICS[name][0]
        if need == "reference" and reference is None:
            raise InputError(f"{name} needs a ground truth; give --reference GT")
        if need == "camera" and camera is None:
            raise InputError("seam needs the camera; give --camera FILE.toml --source-shape HxW")
        if need == "raw" and raw is None:
            raise InputError("reprojection needs the raw and its camera; give --raw RAW "
                             "--camera FILE.toml")
    ref = read_image(reference) if reference is not None else None
    cam = load_camera(camera) if camera is not None else None
    shape = parse_shape(source_shape) if source_shape is not None else None

    if jobs == 0:
        jobs = os.cpu_count() or 1
    extent = None
    if cam is not None:
        from holo2d.metrics.seam import complete_extent
        # holo2d extract renders the cells of the complete micro-images
        extent = complete_extent(cam, shape)
    from holo2d.metrics._model import brisque_range, brisque_svr, niqe_pristine
    if niqe_model is not None:
        niqe_pristine(niqe_model)              # a bad model file: one error, before any image
    if brisque_model is not None:
        brisque_svr(brisque_model)
        brisque_range(brisque_model)
    _init_worker(names, ref, cam, shape, border, extent, niqe_model, brisque_model, lf)
    rows = _rate_files(list(images), jobs)
    if normalise:
        for name in names:
            try:
                scaled = normalise_minmax([row[name] for row in rows])
            except InputError as exc:
                raise InputError(f"--normalise {name}: {exc}") from None
            for row, value in zip(rows, scaled):
                row[name] = float(value)
    sys.stdout.write(_format(rows, names, "json" if as_json else "csv" if as_csv else "text"))
