"""Rebuild the retrained NIQE and BRISQUE models of holo2d.metrics from synthetic scenes.

Two models are fitted on one synthetic training set and shipped in
``src/holo2d/metrics/data/`` (thesis §7.2.2's other two remedies, with the
published feature pipelines unchanged):

* ``niqe_synthetic.npz``: NIQE's pristine multivariate Gaussian fitted on the
  ground-truth all-in-focus images (:func:`holo2d.metrics.train_niqe`);
* ``brisque_synthetic_model`` / ``brisque_synthetic_range``: BRISQUE's
  epsilon-SVR (libsvm text format) fitted to ``100 (1 - SSIM)`` of the
  extractions.

(``hiq`` has its own tool and training set: ``tools/train_hiq.py``.)

The training set is ``hiq_scenes.json`` (same folder): every scene, seed,
camera and rendering option, derived from one master seed by
:func:`scene_list`.  Every scene is rendered with
:func:`holo2d.synth.synthesize`, and every registered method
(:func:`holo2d.methods.names`) extracts it at several settings
(:func:`render_plan`), conditioned to one height with ``holo2d.api.render``
and quantised to 8 bits, as the study writes its outputs.

Stages (each caches its results under ``--cache``, default
``/tmp/holo2d-hiq``, so reruns only redo what is missing)::

    nice -n 10 python tools/train_retrained_iqa.py render     # scenes -> cache/renders/*.npz
    nice -n 10 python tools/train_retrained_iqa.py features   # -> cache/features/
    nice -n 10 python tools/train_retrained_iqa.py fit --write-retrained

``fit`` cross-validates by scene (``--folds`` groups of whole scenes) and
prints, per held-out scene, the Spearman correlation of every metric with
SSIM; ``--report FILE.json`` writes those numbers, ``--plot FILE.png`` the
metric-vs-SSIM figure.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "src" / "holo2d" / "metrics" / "data"
SCENES_FILE = DATA / "hiq_scenes.json"
MASTER_SEED = 19
N_SCENES = 80
SCENE_TYPES = ("random", "three_planes", "slanted", "smooth", "periodic", "plane")
PLANE_IMAGES = ("astronaut", "coffee", "chelsea", "rocket", "camera", "brick", "gravel")


# --------------------------------------------------------------------------- scene list

def scene_list(n=N_SCENES, seed=MASTER_SEED) -> list:
    """The training scenes: name, seed, camera and rendering options of each, from ``seed``.

    Half the scenes are ``random`` stacks (each seed another layout and set of
    textures), the rest cycle through the other named scenes.  Cameras: pitch
    20-36 px, square or hex grid, 10 x 8 to 20 x 15 micro-images (at most
    about 480 x 400 px of X plane); sensor noise 0-0.02, micro-lens
    vignetting, circular apertures, defocus.  The output height is the X
    plane's, or 0.6 of it (extractions shown below the X resolution, as a
    1080-line study output of a large raw is).
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        name = "random" if i % 2 == 0 else SCENE_TYPES[1 + (i // 2) % (len(SCENE_TYPES) - 1)]
        pitch = float(rng.choice([20, 24, 28, 32, 36]))
        kmax = max(10, min(20, int(480 // pitch)))
        k = int(rng.integers(10, kmax + 1))
        l_ = int(rng.integers(8, min(15, max(8, int(400 // pitch))) + 1))
        opts = {"noise": float(rng.choice([0.0, 0.0, 0.005, 0.01, 0.02]))}
        if rng.random() < 0.35:
            opts["vignetting"] = float(rng.choice([0.3, 0.6]))
        if rng.random() < 0.25:
            opts["aperture"] = 0.95
        if rng.random() < 0.2:
            opts["defocus"] = 0.1
        scene_opts = {}
        if name == "plane":
            scene_opts["image"] = str(PLANE_IMAGES[int(rng.integers(len(PLANE_IMAGES)))])
        if rng.random() < 0.15:
            scene_opts["gray"] = True
        out.append({
            "id": f"s{i:03d}-{name}", "scene": name, "seed": int(rng.integers(1, 10 ** 6)),
            "pitch": pitch, "grid": "hex" if rng.random() < 0.3 else "square",
            "micro_images": [k, l_], "render": opts, "scene_options": scene_opts,
            "height_factor": 0.6 if rng.random() < 0.3 else 1.0,
        })
    return out


def load_scenes(path=SCENES_FILE) -> list:
    """The scene list shipped beside the models (written by ``render --write-scenes``)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))["scenes"]


# --------------------------------------------------------------------------- rendering

def render_plan(m_lo, m_hi, methods) -> list:
    """``(method, patch, options, tag)`` of every extraction of one scene.

    Methods that choose their own patch sizes (DAPBe, DMe, DBe, the default
    method) run once; AVe once; SSPBe (and any other method taking a patch)
    at six patch sizes from ``0.75 m_lo`` to ``1.15 m_hi``; SSPe at four
    whole-sample sizes across ``[m_lo, m_hi]``; VSBe with 5 views at the
    drifts that focus the two ends of the range and one too far.
    """
    from holo2d.methods import get
    from holo2d.study.pipeline import vsbe_drift

    plan = []
    for name in methods:
        meta = get(name)
        if name == "vsbe":
            drifts = sorted({vsbe_drift(m, 5) for m in (m_lo, m_hi)} | {0})
            for d in drifts:
                plan.append((name, None, {"views": 5, "drift": int(d)}, f"vsbe-d{d}"))
        elif name == "sspe":
            for m in sorted({int(round(v)) for v in np.linspace(m_lo, m_hi, 4)}):
                plan.append((name, float(max(m, 2)), {}, f"sspe-M{max(m, 2)}"))
        elif meta.takes_patch:
            for m in np.linspace(0.75 * m_lo, 1.15 * m_hi, 6):
                plan.append((name, round(float(m), 2), {}, f"{name}-M{m:.2f}"))
        else:
            plan.append((name, None, {}, name))
    return plan


def render_scene(spec, skip=()) -> dict:
    """Render one scene and all its extractions: 8-bit images, ground truth, plan.

    Extractions whose tag is in ``skip`` (already rendered) are left out.
    """
    from holo2d import api
    from holo2d.camera import Camera
    from holo2d.methods import names
    from holo2d.synth import synthesize

    cam = Camera(pitch_x=spec["pitch"], grid=spec["grid"])
    syn = synthesize(spec["scene"], camera=cam, seed=spec["seed"],
                     micro_images=tuple(spec["micro_images"]), supersample=3,
                     **spec["render"], **spec["scene_options"])
    lf = api.prepare(syn.raw, syn.camera)
    x0, y0, x1, y1 = lf.extent
    height = max(192, int(round(spec["height_factor"] * (y1 - y0))))
    lo, hi = syn.scene.m_range
    from holo2d.output import condition
    gt = condition(syn.gt(out_height=height), height, (x1 - x0) / (y1 - y0), "crop")
    images, tags = [], []
    for method, patch, options, tag in render_plan(lo, hi, names()):
        if tag in skip:
            continue
        try:
            img = api.render(lf, method, patch=patch, height=height, **options).image
        except Exception as exc:  # noqa: BLE001 - a method that cannot run here is left out
            print(f"  {spec['id']} {tag}: {exc}", file=sys.stderr)
            continue
        images.append(to_u8(img))
        tags.append(tag)
    return {"gt": to_u8(gt, 16), "images": np.stack(images) if images else
            np.zeros((0, *gt.shape), np.uint8), "tags": np.array(tags, dtype=str),
            "m_range": np.array([lo, hi])}


def to_u8(img, bits=8):
    """Quantise as ``holo2d.io.write_image`` does (round half up, clipped)."""
    top = 255 if bits == 8 else 65535
    a = np.clip(np.asarray(img, np.float64), 0, 1) * top + 0.5
    return np.floor(a).astype(np.uint8 if bits == 8 else np.uint16)


def stage_render(args) -> None:
    scenes = scene_list() if args.write_scenes or not SCENES_FILE.exists() else load_scenes()
    if args.write_scenes:
        SCENES_FILE.write_text(json.dumps({"master_seed": MASTER_SEED, "scenes": scenes},
                                          indent=1) + "\n", encoding="utf-8")
    out = Path(args.cache) / "renders"
    out.mkdir(parents=True, exist_ok=True)
    for spec in scenes[: args.limit or None]:
        path = out / f"{spec['id']}.npz"
        t0 = time.perf_counter()
        if path.exists():
            # methods registered since: render only those, keep the rest
            old = dict(np.load(path))
            lo, hi = old["m_range"]
            from holo2d.methods import names
            want = [t for *_, t in render_plan(lo, hi, names())]
            failed = set(old.get("failed", np.array([], str)).tolist())
            if not set(want) - set(old["tags"].tolist()) - failed:
                continue
            new = render_scene(spec, skip=set(old["tags"].tolist()) | failed)
            missing = set(want) - set(old["tags"].tolist()) - set(new["tags"].tolist())
            data = {**old, "images": np.concatenate([old["images"], new["images"]]),
                    "tags": np.concatenate([old["tags"], new["tags"]]),
                    "failed": np.array(sorted(failed | missing), dtype=str)}
        else:
            data = render_scene(spec)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **data)
        os.replace(tmp, path)
        print(f"{spec['id']}: {len(data['tags'])} renders {data['images'].shape[1:3]} "
              f"in {time.perf_counter() - t0:.1f} s", flush=True)


# --------------------------------------------------------------------------- features

def _scene_metrics(path, start=0) -> dict:
    """Published metrics, SSIM/PSNR and BRISQUE features of the renders of one scene.

    Renders from ``start`` on (earlier ones are cached).
    """
    from holo2d import metrics
    from holo2d.metrics._input import matlab_gray_uint8
    from holo2d.metrics.brisque import brisque_features
    from holo2d.metrics.niqe import niqe_features_sharpness
    from holo2d.metrics.seam import periodic_seam

    d = np.load(path)
    gt = d["gt"].astype(np.float64) / 65535.0
    rows = {k: [] for k in ("ssim", "psnr", "niqe", "brisque", "aqi", "seam", "bfeat", "nfeat")}
    for img in d["images"][start:]:
        rows["ssim"].append(metrics.ssim(img, gt))
        rows["psnr"].append(metrics.psnr(img, gt))
        for key in ("niqe", "brisque", "aqi"):
            try:
                rows[key].append(getattr(metrics, key)(img))
            except Exception:  # noqa: BLE001 - an image a metric cannot rate: NaN
                rows[key].append(np.nan)
        rows["seam"].append(periodic_seam(img)["index"])
        g8 = matlab_gray_uint8(img).astype(np.float64)
        rows["bfeat"].append(brisque_features(g8))
        rows["nfeat"].append(niqe_features_sharpness(g8)[0])
    gray = matlab_gray_uint8(d["gt"]).astype(np.float64)
    nf, sharp = niqe_features_sharpness(gray)
    rows["nfeat"] = rows["nfeat"] or np.zeros((0, 1, 36))
    return {**{k: np.asarray(v, np.float64) for k, v in rows.items()},
            "gt_niqe_feats": nf, "gt_niqe_sharpness": sharp,
            "gt_bfeat": brisque_features(gray)}


def stage_features(args) -> None:
    """Every render's metrics and NIQE/BRISQUE features (cached)."""
    out = Path(args.cache) / "features"
    out.mkdir(parents=True, exist_ok=True)
    paths = sorted((Path(args.cache) / "renders").glob("s*.npz"))
    for path in paths[::-1] if args.reverse else paths:
        if path.name.endswith(".tmp.npz"):
            continue
        mpath = out / f"{path.stem}.metrics.npz"
        t0 = time.perf_counter()
        n = len(np.load(path)["tags"])
        old = dict(np.load(mpath)) if mpath.exists() else None
        if old is None or len(old["ssim"]) < n:
            data = _scene_metrics(path, 0 if old is None else len(old["ssim"]))
            if old is not None:
                for k in ("ssim", "psnr", "niqe", "brisque", "aqi", "seam", "bfeat", "nfeat"):
                    data[k] = np.concatenate([old[k], data[k]]) if len(data[k]) else old[k]
            tmp = mpath.with_suffix(".tmp.npz")
            np.savez(tmp, **data)
            os.replace(tmp, mpath)
        print(f"{path.stem}: {time.perf_counter() - t0:.1f} s", flush=True)


def load_dataset(cache) -> dict:
    """All scenes' features, metrics and labels (the cached results of the first two stages)."""
    cols = {k: [] for k in ("scene", "tag", "method", "ssim", "psnr", "niqe",
                            "brisque", "aqi", "seam", "bfeat", "nfeat")}
    gts = []
    for path in sorted((Path(cache) / "renders").glob("s*.npz")):
        if path.name.endswith(".tmp.npz"):
            continue
        mpath = Path(cache) / "features" / f"{path.stem}.metrics.npz"
        if not mpath.exists():
            continue
        d, m = np.load(path), np.load(mpath)
        # renders added since the features were computed are left out until they are
        n = min(len(d["tags"]), len(m["ssim"]))
        cols["scene"] += [path.stem] * n
        cols["tag"] += [str(t) for t in d["tags"][:n]]
        cols["method"] += [str(t).split("-")[0] for t in d["tags"][:n]]
        for k in ("ssim", "psnr", "niqe", "brisque", "aqi", "seam", "bfeat"):
            cols[k].append(m[k][:n])
        cols["nfeat"] += list(m["nfeat"][:n])
        gts.append({"scene": path.stem, "niqe_feats": m["gt_niqe_feats"],
                    "sharpness": m["gt_niqe_sharpness"], "bfeat": m["gt_bfeat"]})
    out = {k: (np.concatenate(v) if k in ("ssim", "psnr", "niqe", "brisque", "aqi",
                                          "seam", "bfeat") else np.array(v))
           for k, v in cols.items() if k != "nfeat"}
    out["nfeat"] = cols["nfeat"]
    out["gt"] = gts
    return out


# --------------------------------------------------------------------------- models

def folds_of(scenes, k, seed=MASTER_SEED):
    """Scene ids split into ``k`` folds (whole scenes, shuffled by ``seed``)."""
    ids = sorted(set(scenes))
    order = np.random.default_rng(seed).permutation(len(ids))
    return [set(np.array(ids)[order[i::k]]) for i in range(k)]


def spearman(a, b) -> float:
    from scipy.stats import spearmanr
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    return float(spearmanr(a[ok], b[ok]).statistic)


def svr_fit(x, y, c=100.0, eps=2.0, gamma=0.05):
    """epsilon-SVR with RBF kernel, dual solved by L-BFGS-B (libsvm's problem).

    The bias is absorbed into the kernel (``K + 1``), so the dual has only box
    constraints ``0 <= alpha, alpha* <= C``; then ``rho = -sum(alpha - alpha*)``
    and the model is an ordinary libsvm RBF model.
    """
    from scipy.optimize import minimize

    n = x.shape[0]
    d2 = np.sum(x ** 2, 1)[:, None] + np.sum(x ** 2, 1)[None, :] - 2 * x @ x.T
    k = np.exp(-gamma * np.maximum(d2, 0)) + 1.0

    def fun(v):
        a, b = v[:n], v[n:]
        beta = a - b
        kb = k @ beta
        f = 0.5 * beta @ kb - y @ beta + eps * (a.sum() + b.sum())
        g = kb - y
        return f, np.concatenate([g + eps, -g + eps])

    res = minimize(fun, np.zeros(2 * n), jac=True, method="L-BFGS-B",
                   bounds=[(0, c)] * (2 * n), options={"maxiter": 3000})
    beta = res.x[:n] - res.x[n:]
    keep = np.abs(beta) > 1e-6 * c
    return {"coef": beta[keep], "sv": x[keep], "rho": float(-beta.sum()), "gamma": gamma}


def svm_range(x):
    """Feature minima and maxima for ``svm-scale -l -1 -u 1``."""
    return x.min(axis=0), x.max(axis=0)


def write_svr(path, model, fmin, fmax) -> None:
    """The SVR as a libsvm model file and its ``svm-scale`` range file (``.range``)."""
    lines = ["svm_type epsilon_svr", "kernel_type rbf", f"gamma {model['gamma']:g}",
             "nr_class 2", f"total_sv {len(model['coef'])}", f"rho {model['rho']:.10g}", "SV"]
    for c, sv in zip(model["coef"], model["sv"]):
        lines.append(f"{c:.10g} " + " ".join(f"{i + 1}:{v:.8g}" for i, v in enumerate(sv)
                                            if v != 0))
    Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")
    rng = ["x", "-1 1"] + [f"{i + 1} {lo:.6f} {hi:.6f}" for i, (lo, hi) in
                          enumerate(zip(fmin, fmax))]
    Path(str(path) + ".range").write_text("\n".join(rng) + "\n", encoding="ascii")


def brisque_scaled(bfeat, fmin, fmax):
    """Features scaled as ``_svm_scale`` does (with the same roundings)."""
    out = np.empty_like(bfeat)
    for j in range(bfeat.shape[0]):
        v = np.array([float(f"{t:f}") for t in bfeat[j]])
        s_ = -1 + 2 * (v - fmin) / np.where(fmax > fmin, fmax - fmin, 1)
        out[j] = [float(f"{t:g}") for t in s_]
    return out


def niqe_fit(gts):
    """NIQE's pristine MVG of the ground truths (sharpest blocks, as train_niqe)."""
    from holo2d.metrics.niqe import SHARPNESS, _nancov

    x = np.vstack([g["niqe_feats"][g["sharpness"] > SHARPNESS * g["sharpness"].max()]
                   for g in gts])
    x = x[~np.isnan(x).any(axis=1)]
    return x.mean(axis=0), _nancov(x)


def niqe_score(feats, mu, cov):
    """NIQE of one image from its block features (as holo2d.metrics.niqe)."""
    from holo2d.metrics.niqe import _nancov
    f = feats[~np.isnan(feats).any(axis=1)]
    m = (cov + _nancov(f)) / 2.0
    inv = np.linalg.pinv(m, rcond=max(m.shape) * np.finfo(np.float64).eps)
    d = mu - f.mean(axis=0)
    return float(np.sqrt(abs(d @ inv @ d)))


# --------------------------------------------------------------------------- fit stage

#: metric -> +1 where higher is better, -1 where lower is
DIRECTION = {"niqe": -1, "brisque": -1, "aqi": 1, "seam": -1,
             "niqe_synthetic": -1, "brisque_synthetic": -1}


def fit_brisque(bfeat, ssim):
    fmin, fmax = svm_range(bfeat)
    x = brisque_scaled(bfeat, fmin, fmax)
    return svr_fit(x, 100.0 * (1.0 - ssim)), fmin, fmax


def predict_brisque(model, fmin, fmax, bfeat):
    x = brisque_scaled(bfeat, fmin, fmax)
    d2 = np.sum((model["sv"][None, :, :] - x[:, None, :]) ** 2, axis=2)
    return np.exp(-model["gamma"] * d2) @ model["coef"] - model["rho"]


def cross_validate(d, k):
    """Held-out scores of the retrained models: every scene rated by models not trained on it."""
    n = len(d["ssim"])
    held = {key: np.full(n, np.nan) for key in ("niqe_synthetic", "brisque_synthetic")}
    fold_of = {}
    for i, test in enumerate(folds_of(d["scene"], k)):
        te = np.isin(d["scene"], list(test))
        tr = ~te
        for sc in test:
            fold_of[sc] = i
        mu, cov = niqe_fit([g for g in d["gt"] if g["scene"] not in test])
        held["niqe_synthetic"][te] = [niqe_score(d["nfeat"][j], mu, cov)
                                      for j in np.flatnonzero(te)]
        svr, fmin, fmax = fit_brisque(d["bfeat"][tr], d["ssim"][tr])
        held["brisque_synthetic"][te] = predict_brisque(svr, fmin, fmax, d["bfeat"][te])
        print(f"fold {i}: {len(test)} scenes, {len(svr['coef'])} SVs", flush=True)
    return held, fold_of


def per_scene(d, scores):
    """Spearman of each metric (signed: 1 = the ranking of SSIM) in every scene."""
    out = {}
    for key, v in scores.items():
        rs = {}
        for sc in sorted(set(d["scene"])):
            s_ = d["scene"] == sc
            rs[sc] = DIRECTION[key] * spearman(v[s_], d["ssim"][s_])
        out[key] = rs
    return out


def plot(d, scores, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(scores)
    fig, axes = plt.subplots(2, (len(keys) + 1) // 2, figsize=(4 * ((len(keys) + 1) // 2), 7.5),
                             constrained_layout=True)
    for ax, key in zip(axes.ravel(), keys):
        ax.scatter(d["ssim"], scores[key], s=4, alpha=0.5)
        ax.set_xlabel("SSIM against ground truth")
        ax.set_ylabel(key + (" (lower better)" if DIRECTION[key] < 0 else ""))
        ax.set_title(key + (" (held out)" if key in ("niqe_synthetic", "brisque_synthetic")
                            else ""))
        if key == "aqi":
            ax.set_yscale("log")
    for ax in axes.ravel()[len(keys):]:
        ax.set_visible(False)
    fig.savefig(path, dpi=110)


def stage_fit(args) -> None:
    d = load_dataset(args.cache)
    n_sc = len(set(d["scene"]))
    print(f"{len(d['ssim'])} renders of {n_sc} scenes")
    held, fold_of = cross_validate(d, args.folds)
    scores = {"niqe": d["niqe"], "brisque": d["brisque"], "aqi": d["aqi"],
              "seam": d["seam"], "niqe_synthetic": held["niqe_synthetic"],
              "brisque_synthetic": held["brisque_synthetic"]}
    rs = per_scene(d, scores)
    print(f"{'metric':18s} {'mean':>6s} {'median':>6s} {'min':>6s} {'<0.6':>5s}")
    summary = {}
    for key, r in rs.items():
        v = np.array(list(r.values()))
        summary[key] = {"mean": float(np.nanmean(v)), "median": float(np.nanmedian(v)),
                        "min": float(np.nanmin(v)), "below_0.6": int(np.sum(v < 0.6))}
        print(f"{key:18s} {summary[key]['mean']:6.3f} {summary[key]['median']:6.3f} "
              f"{summary[key]['min']:6.3f} {summary[key]['below_0.6']:5d}")
    if args.report:
        Path(args.report).write_text(json.dumps(
            {"renders": len(d["ssim"]), "scenes": n_sc, "folds": args.folds,
             "summary": summary, "per_scene": rs, "fold_of": fold_of}, indent=1) + "\n")
    if args.plot:
        plot(d, scores, args.plot)
    if args.write_retrained:
        mu, cov = niqe_fit(d["gt"])
        np.savez(DATA / "niqe_synthetic.npz", mu_pris_param=mu, cov_pris_param=cov)
        svr, fmin, fmax = fit_brisque(d["bfeat"], d["ssim"])
        write_svr(DATA / "brisque_synthetic.model", svr, fmin, fmax)
        print(f"wrote niqe_synthetic.npz, brisque_synthetic.model ({len(svr['coef'])} SVs)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("stage", choices=["render", "features", "fit", "all"])
    p.add_argument("--cache", default="/tmp/holo2d-hiq")
    p.add_argument("--limit", type=int, default=0, help="only the first N scenes")
    p.add_argument("--write-scenes", action="store_true",
                   help="regenerate hiq_scenes.json from the master seed")
    p.add_argument("--reverse", action="store_true",
                   help="features: take the scenes last first (a second process meets the first)")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--write-retrained", action="store_true",
                   help="write the shipped retrained NIQE and BRISQUE models")
    p.add_argument("--report", help="write the cross-validation figures as JSON")
    p.add_argument("--plot", help="write the metric-vs-SSIM plot (PNG)")
    args = p.parse_args(argv)
    if args.stage in ("render", "all"):
        stage_render(args)
    if args.stage in ("features", "all"):
        stage_features(args)
    if args.stage in ("fit", "all"):
        stage_fit(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
