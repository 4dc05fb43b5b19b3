"""The study pipeline: every method over a dataset, conditioned, scored and reported.

:func:`run_study` is thesis §5.1.2-§6.2 as one rerunnable call (and
``holo2d study DATASET -o REPORT_DIR``).  For every holoscopic image of a
dataset it

1. runs DAPBe once (all in focus, ``holo2d.api.render(lf, "dapbe", ...)``);
2. chooses 1-5 focus planes from the scene's patch-size distribution
   (:func:`focus_planes`; the true patch-size map where the dataset has one,
   else DAPBe's map), as the thesis chose the planes of focus per scene
   (Tables 5.7 and 5.8);
3. runs every texture method at those planes: AVe once (it has no focus),
   VSBe at the drifts that focus them (:func:`vsbe_drift`), SSPe at the
   planes rounded to whole samples, SSPBe at the planes;
4. conditions every output to the common test conditions (SPEC §6, thesis
   §5.1.2: one height, the holoscopic image's aspect, crop or pad, central
   PoV, no lossy compression) and writes it as an 8-bit PNG into
   ``out_dir/images/``;
5. scores the written file with :mod:`holo2d.metrics`: NIQE, BRISQUE, AQI and
   holo2d's extraction-quality index ``hiq`` always, PSNR and SSIM against the ground truth where there is one (the
   ground truth is written beside the outputs, as a 16-bit PNG at the same
   size, and the scores are computed on the files as written, so anyone can
   recompute every number from the report folder);
6. keeps the scores of the image in ``out_dir/cache/<image>.json`` (written
   atomically, last), so that a rerun skips the images already done: it
   resumes an interrupted study and recomputes only what changed;

and then hands the records to :func:`holo2d.study.report.write_report`
(Table 6.5, Tables 6.6-6.9, Table 6.10, the ranking against ground truth,
plots, HTML, CSV and JSON), with MOS from ACR votes when a votes file is
given.  Images are processed in parallel (one process per image).

Datasets
--------
* A folder of raws with camera files: each raw ``X.png|tif|tiff|jpg|jpeg|bmp``
  with a ``X.toml`` beside it, or a ``camera.toml`` in its folder (as
  ``holo2d synth SCENE -o DIR`` writes: ``DIR/raw.png``, ``DIR/camera.toml``,
  ``DIR/gt.png``, ``DIR/patch_map.npy``, ``DIR/scene.json``).  The ground
  truth is ``X_gt.<ext>`` (or ``gt.<ext>`` with ``camera.toml``), the true
  patch-size map ``X_patch_map.npy`` (or ``patch_map.npy``), both optional.
* ``"synth:NAME,NAME,..."`` (or ``"synth:all"``, or a list of names):
  synthetic scenes of :mod:`holo2d.synth`, rendered on the fly at their small
  default size (10 x 8 micro-images, pitch 36) with ``scene_seed``.

The dataset's images are found by :mod:`.datasets`, the planes chosen by
:mod:`.planes`, the scores kept by :mod:`.cache`; this module runs them.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import json
import logging
import math
import multiprocessing
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from holo2d.errors import InputError
from holo2d.study.cache import CACHE_FORMAT, _cache_path, _cached, _fingerprint
from holo2d.study.datasets import StudyImage, discover
from holo2d.study.planes import FocusPlane, extraction_plan, focus_planes, vsbe_drift

log = logging.getLogger("holo2d.study")

__all__ = ["run_study", "focus_planes", "vsbe_drift", "extraction_plan", "discover",
           "FocusPlane", "StudyImage", "DEFAULT_METHODS", "MAX_HEIGHT", "MIN_HEIGHT"]


def _default_methods():
    """The thesis's methods (§5.1.2), DAPBe first; holo2d's default method beside DAPBe.

    DAPBe stays (it is the thesis's method); where :data:`holo2d.methods.DEFAULT`
    names another method, that one is rendered right after it.
    """
    from holo2d.methods import DEFAULT

    thesis = ("dapbe", "ave", "vsbe", "sspe", "sspbe")
    return thesis if DEFAULT in thesis else (thesis[0], DEFAULT) + thesis[1:]


#: every method of the thesis's test (§5.1.2), DAPBe first, then holo2d's default method
#: (:data:`holo2d.methods.DEFAULT`) where it is another one
DEFAULT_METHODS = _default_methods()
#: the thesis's common output height (§5.1.2, SPEC §6)
MAX_HEIGHT = 1080
#: the smallest automatic height: two 96-row NIQE blocks (NIQE needs one)
MIN_HEIGHT = 192


# --------------------------------------------------------------------------- one image

def _raw_shape(path):
    try:
        from PIL import Image
        with Image.open(path) as im:
            w, h = im.size
        return h, w
    except Exception:  # noqa: BLE001 - a format PIL cannot parse: read it
        from holo2d.io import read_image
        return read_image(path).shape[:2]


def _x_height(item):
    """Height of the X plane of an image (the complete micro-images), in pixels."""
    from holo2d.camera import Camera
    from holo2d.synth import extent

    if item.kind == "synth":
        from holo2d.synth import DEFAULT_PITCH, default_shape
        cam = item.options.get("camera") or Camera(pitch_x=DEFAULT_PITCH)
        shape = item.options.get("shape") or default_shape(
            cam, item.options.get("micro_images", (10, 8)))
    else:
        cam = Camera.load(item.camera)
        shape = _raw_shape(item.source)
    x0, y0, x1, y1 = extent(cam, shape)
    return y1 - y0


def _load(item):
    """Raw, camera, ground-truth maker (or None) and true patch-size map (or None)."""
    from holo2d.camera import Camera
    from holo2d.io import read_image
    from holo2d.output import condition

    if item.kind == "synth":
        from holo2d.synth import synthesize
        syn = synthesize(item.source, **item.options)

        def gt(height, aspect, fit):
            return condition(syn.gt(out_height=height), height, aspect, fit)
        return syn.raw, syn.camera, gt, syn.patch_map(), "synthetic ground truth"

    raw = read_image(item.source)
    camera = Camera.load(item.camera)
    gt = pm = None
    if item.scene_json:
        try:
            pov = json.loads(Path(item.scene_json).read_text(encoding="utf-8")).get("pov")
        except (OSError, ValueError):
            pov = None
        if pov is not None and any(abs(float(v)) > 1e-9 for v in pov):
            log.warning("%s: the ground truth is for PoV %s, the study uses the central PoV; "
                        "PSNR/SSIM and the true patch sizes are left out", item.id, pov)
            return raw, camera, None, None, None
    if item.gt:
        gt_image = read_image(item.gt)

        def gt(height, aspect, fit):
            return condition(gt_image, height, aspect, fit)
    if item.patch_map:
        pm = np.load(item.patch_map, allow_pickle=False)
    return raw, camera, gt, pm, "ground-truth patch-size map"


def _scores(image, reference):
    from holo2d import metrics

    out, notes = {}, []
    for key in ("niqe", "brisque", "aqi", "hiq"):
        try:
            out[key] = float(getattr(metrics, key)(image))
        except InputError as exc:
            out[key] = None
            notes.append(f"{key}: {exc}")
    if reference is not None:
        for key in ("psnr", "ssim"):
            try:
                out[key] = float(getattr(metrics, key)(image, reference))
            except InputError as exc:
                out[key] = None
                notes.append(f"{key}: {exc}")
    for key, value in out.items():
        if value is not None and not math.isfinite(value):
            out[key] = None              # PSNR of an exact copy: no finite score to rank
            notes.append(f"{key}: {value} (left out)")
    return out, notes


def _study_image(item, settings, out_dir, key):
    """Extract, condition, write and score one holoscopic image; write its cache file."""
    from holo2d import api
    from holo2d.io import atomic_write, read_image, write_image
    from holo2d.methods import get as get_method

    t0 = time.perf_counter()
    out = Path(out_dir)
    height, fit = settings["height"], settings["fit"]
    methods = settings["methods"]
    raw, camera, gt_maker, true_pm, truth = _load(item)
    lf = api.prepare(raw, camera)
    x0, y0, x1, y1 = lf.extent
    aspect = (x1 - x0) / (y1 - y0)

    reference, gt_file = None, None
    if gt_maker is not None:
        gt = gt_maker(height, aspect, fit)
        gt_file = f"images/{item.id}-gt.png"
        write_image(out / gt_file, gt, bits=16)
        reference = read_image(out / gt_file)

    dapbe = None
    if "dapbe" in methods:
        dapbe = api.render(lf, "dapbe", height=height, fit=fit, patch_map=True)
    if true_pm is not None and np.shape(true_pm) != lf.grid_shape:
        log.warning("%s: the true patch-size map is %s, the image has %s micro-images; "
                    "focus planes come from DAPBe", item.id, np.shape(true_pm), lf.grid_shape)
        true_pm = None
    if true_pm is not None:
        distribution, focus_source = true_pm, truth
    elif dapbe is not None:
        distribution, focus_source = dapbe.patch_map, "DAPBe patch-size map"
    else:
        raise InputError(f"{item.id}: no ground-truth patch-size map and DAPBe is not run; "
                         "the focus planes need one of them")
    planes = focus_planes(distribution, settings["planes"], settings["tolerance"],
                          settings["coverage"], settings["min_share"])

    records = []
    for method, param, options, tag in extraction_plan(methods, planes, settings["vsbe_views"]):
        if method == "dapbe":
            image = dapbe.image
        else:
            image = api.render(lf, method, patch=param if get_method(method).takes_patch else None,
                               height=height, fit=fit, **options).image
        rel = f"images/{item.id}-{tag}.png"
        write_image(out / rel, image)
        written = read_image(out / rel)          # score the file as written (8 bits)
        scores, notes = _scores(written, reference)
        rec = {"image": Path(rel).stem, "scene": item.id, "method": method, "param": param,
               "file": rel, **scores, "height": int(written.shape[0]),
               "width": int(written.shape[1]), "focus_source": focus_source}
        if "drift" in options:
            rec["drift"], rec["views"] = options["drift"], options["views"]
        if notes:
            rec["note"] = "; ".join(notes)
            log.warning("%s: %s", rec["image"], rec["note"])
        records.append(rec)

    d = np.asarray(distribution, np.float64)
    d = d[np.isfinite(d)]
    result = {
        "format": CACHE_FORMAT, "key": key, "image": item.id, "kind": item.kind,
        "source": item.source, "camera": camera.to_dict(), "grid_shape": list(lf.grid_shape),
        "height": height, "fit": fit, "gt_file": gt_file,
        "focus": {"source": focus_source, "planes": [asdict(p) for p in planes],
                  "distribution": {q: float(np.percentile(d, p)) for q, p in
                                   (("p5", 5), ("p25", 25), ("median", 50), ("p75", 75),
                                    ("p95", 95))}},
        "records": records, "seconds": round(time.perf_counter() - t0, 3),
    }
    old = _previous_files(out, item)
    atomic_write(_cache_path(out, item),
                 (json.dumps(result, indent=1, allow_nan=False, default=_json_default) + "\n")
                 .encode("utf-8"))
    for rel in old - {gt_file} - {r["file"] for r in records}:
        (out / rel).unlink(missing_ok=True)      # outputs of an earlier run's other planes
    return result


def _previous_files(out, item):
    """Files that an earlier run listed for ``item`` (to remove the ones now gone)."""
    try:
        data = json.loads(_cache_path(out, item).read_text(encoding="utf-8"))
        files = [data.get("gt_file")] + [r.get("file") for r in data.get("records", [])]
    except (OSError, ValueError, AttributeError, TypeError):
        return set()
    return {f for f in files if isinstance(f, str) and f.startswith("images/") and ".." not in f}


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-able: {type(value).__name__}")


def _worker_init(threads, level):
    """Set up a worker process: the parent's log level, a share of the kernels' threads."""
    logging.basicConfig(format="holo2d: %(message)s")
    logging.getLogger("holo2d").setLevel(level)
    from holo2d import threads as kernel_threads

    kernel_threads.set_num_threads(max(1, int(threads)))
    try:
        import numba
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    except Exception:  # noqa: BLE001 - numba threads are an optimisation only
        pass


# --------------------------------------------------------------------------- the study

def run_study(dataset, out_dir, *, methods=DEFAULT_METHODS, planes=5, height=None,
              fit="crop", workers=None, votes=None, vote_scale="auto", screening=True,
              n_boot=2000, seed=0, scene_seed=0, synth_options=None, vsbe_views=5,
              tolerance=1.0, coverage=0.9, min_share=0.05, plots=True,
              title="holo2d evaluation study"):
    """Run the evaluation study of thesis chapters 5-6 on a dataset and write its report.

    Parameters
    ----------
    dataset : str, Path or list of str
        A folder of raws with camera files, ``"synth:NAME,NAME,..."`` (or
        ``"synth:all"``), or a list of synthetic scene names (module docstring).
    out_dir : str or Path
        The report folder: ``images/`` (outputs and ground truths),
        ``cache/`` (scores per image), the files of
        :func:`holo2d.study.report.write_report`, ``extractions.csv``.
    methods : sequence of str
        Methods to run (default DAPBe, AVe, VSBe, SSPe, SSPBe, and
        :data:`holo2d.methods.DEFAULT` right after DAPBe where it is another
        method: DAPBe stays, it is the thesis's method).  A method that
        is not registered in this installation is left out with a warning.
    planes : int
        At most this many focus planes per image, 1-5 (:func:`focus_planes`).
    height : int, optional
        Output height of every extraction.  Default: the thesis's 1080, or
        the X-plane height of the smallest image of the dataset when that is
        lower (extractions are not enlarged beyond the holoscopic image's own
        resolution), but at least 192 (two NIQE blocks).
    fit : {'crop', 'pad'}
        How widths meet the holoscopic image's aspect (SPEC §6; thesis: crop).
    workers : int, optional
        Processes working on images in parallel; default ``min(2, cpu)``.
        1 works in this process.
    votes : str or Path, optional
        ACR votes CSV (``subject,image,vote``; image = an output's file name
        or stem); adds the MOS and the correlations against it.
    vote_scale : {'auto', '1-5', '0-4'}
    screening : bool
        ITU-R BT.500 screening of the subjects.
    n_boot, seed
        Bootstrap resamples and seed of the correlation intervals.
    scene_seed : int
        Seed of the synthetic scenes.
    synth_options : dict, optional
        Options of :func:`holo2d.synth.synthesize` for every synthetic scene
        (e.g. ``{"micro_images": (8, 6)}``).
    vsbe_views : int
        Views per axis of VSBe (the thesis: "typically 5 to 7").
    tolerance, coverage, min_share
        Of :func:`focus_planes`.
    plots : bool
        Draw the report's plots.
    title : str
        Title of the HTML report.

    Returns
    -------
    dict
        ``records`` (the score records), ``computed`` and ``skipped`` (image
        ids), ``height``, ``images`` (per image: focus planes and extractions),
        ``report`` (the result of :func:`~holo2d.study.report.write_report`).

    Raises
    ------
    InputError
        Bad dataset (empty folder, raw without camera file, unknown scene),
        bad option, or an image the methods cannot process.
    """
    from holo2d.methods import names as method_names
    from holo2d.progress import progress
    from holo2d.study.report import write_report

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"report folder '{out}' is a file; give a folder path")
    methods = _check_methods(methods, method_names())
    planes = int(planes)
    if not 1 <= planes <= 5:
        raise InputError(f"planes must be 1-5 (thesis Table 5.7), got {planes}")
    if fit not in ("crop", "pad"):
        raise InputError(f"fit must be crop or pad (SPEC §6), got {fit!r}")
    cpu = os.cpu_count() or 1
    workers = min(2, cpu) if workers is None else int(workers)
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")

    items = discover(dataset, out, scene_seed=scene_seed, synth_options=synth_options)
    if height is None:
        lowest = math.inf
        for it in items:
            with _naming(it):
                lowest = min(lowest, _x_height(it))
        height = int(min(MAX_HEIGHT, max(MIN_HEIGHT, math.floor(lowest))))
    else:
        height = int(height)
        if height < 96:
            raise InputError(f"height {height} is too small: NIQE needs 96 rows; give >= 96")
    settings = {"methods": list(methods), "planes": planes, "height": height, "fit": fit,
                "vsbe_views": int(vsbe_views), "tolerance": float(tolerance),
                "coverage": float(coverage), "min_share": float(min_share)}

    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "cache").mkdir(parents=True, exist_ok=True)
    keys = {it.id: _fingerprint(it, settings) for it in items}
    results, todo = {}, []
    for it in items:
        done = _cached(out, it, keys[it.id])
        if done is None:
            todo.append(it)
        else:
            results[it.id] = done
    if results:
        log.info("study: %d of %d images already done (cache), %d to do",
                 len(results), len(items), len(todo))

    bar = progress(total=len(todo), desc="study", unit="image")
    try:
        # the first image runs here: numba compiles (and caches) its kernels once, not
        # once per worker, and a bad input stops the study before any process starts
        for it in todo[:1] if workers > 1 else todo:
            with _naming(it):
                results[it.id] = _study_image(it, settings, str(out), keys[it.id])
            bar.update(1)
        if workers > 1 and len(todo) > 1:
            ctx = multiprocessing.get_context("spawn")
            threads = max(1, cpu // workers)
            with concurrent.futures.ProcessPoolExecutor(
                    max_workers=min(workers, len(todo) - 1), mp_context=ctx,
                    initializer=_worker_init,
                    initargs=(threads, logging.getLogger("holo2d").getEffectiveLevel())) as pool:
                futures = {pool.submit(_study_image, it, settings, str(out), keys[it.id]): it
                           for it in todo[1:]}
                try:
                    for fut in concurrent.futures.as_completed(futures):
                        with _naming(futures[fut]):
                            results[futures[fut].id] = fut.result()
                        bar.update(1)
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    finally:
        bar.close()

    ordered = [results[it.id] for it in items]
    records = [dict(r) for res in ordered for r in res["records"]]
    summary = None
    if votes is not None:
        records, summary = _join_votes(records, votes, vote_scale, screening)
    extractions = _extractions_table(ordered, methods)
    written = write_report(records, out, n_boot=n_boot, seed=seed, votes_summary=summary,
                           plots=plots, title=title, extractions=extractions)
    return {"records": written["study"]["records"], "computed": [it.id for it in todo],
            "skipped": [it.id for it in items if it not in todo], "height": height,
            "images": extractions, "settings": settings, "report": written}


@contextlib.contextmanager
def _naming(item):
    """Prefix an InputError of one image with the image's name (still one line)."""
    try:
        yield
    except InputError as exc:
        where = item.source if item.kind == "file" else f"synthetic scene {item.source}"
        raise InputError(f"image '{item.id}' ({where}): {exc}") from None


def _check_methods(methods, registered):
    methods = [str(m) for m in (methods.split(",") if isinstance(methods, str) else methods)]
    if not methods:
        raise InputError("no method to run; give at least one of "
                         + ", ".join(registered))
    for m in methods:
        if m not in registered and m != "dapbe":
            raise InputError(f"unknown method '{m}'; choose from {', '.join(registered)}")
    if "dapbe" in methods and "dapbe" not in registered:
        log.warning("DAPBe is not available in this installation; the study runs without it")
        methods = [m for m in methods if m != "dapbe"]
        if not methods:
            raise InputError("DAPBe is not available in this installation; give other methods")
    return list(dict.fromkeys(methods))


def _extractions_table(results, methods):
    """Tables 5.7/5.8 form: per image, the focus planes and the extractions per method."""
    rows = []
    for res in results:
        count = {m: 0 for m in methods}
        for r in res["records"]:
            count[r["method"]] = count.get(r["method"], 0) + 1
        planes = res["focus"]["planes"]
        rows.append({"image": res["image"], "focus_source": res["focus"]["source"],
                     "planes": " ".join(f"{p['m']:g} ({100 * p['share']:.0f}%)" for p in planes),
                     "n_planes": len(planes), **{f"n_{m}": count[m] for m in methods},
                     "total": len(res["records"]), "seconds": res.get("seconds")})
    return rows


def _join_votes(records, path, scale, screening):
    """Records with the MOS of their image, and the votes' summary."""
    from holo2d.study.votes import read_votes, summarise_votes

    votes = read_votes(path, scale=scale)
    names = set(votes.images)

    def vote_id(rec):
        file = Path(rec["file"])
        for cand in (rec["image"], file.name, file.stem):
            if cand in names:
                return cand
        return None

    ids = [vote_id(r) for r in records]
    if not any(ids):
        raise InputError(f"no output of the study appears in the votes file {path}; its image "
                         "column must name the outputs (file name or stem in images/)")
    methods = {i: r["method"] for i, r in zip(ids, records) if i}
    summary = summarise_votes(votes, methods=methods, screen=screening)
    mos = {row["image"]: row["mos"] for row in summary["images"]}
    out = [{**r, "mos": mos.get(i) if i else None} for r, i in zip(records, ids)]
    return out, summary
