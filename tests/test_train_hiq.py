"""tools/train_hiq.py: the held-out protocol, the scikit-learn fit and its NumPy export."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sklearn")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("train_hiq", ROOT / "tools" / "train_hiq.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_scene_list_covers_every_source_and_family_and_holds_the_final_set_out(tool):
    specs = tool.scene_list()
    assert specs == tool.scene_list()                       # derived from the master seed alone
    assert {s["source"] for s in specs} == set(tool.SOURCES)
    assert {s["family"] for s in specs} == set(tool.CAMERA_FAMILIES)
    assert all(14 <= s["pitch"] <= 80 for s in specs)
    assert {s["grid"] for s in specs} == {"square", "hex"} and len({s["aperture"] for s in specs}) == 3
    d = {"source": np.array([s["source"] for s in specs]),
         "family": np.array([s["family"] for s in specs])}
    dev = tool.development_mask(d)
    assert not np.any(d["source"][dev] == tool.FINAL_SOURCE)
    assert not np.any(d["family"][dev] == tool.FINAL_CAMERA)
    assert 0.2 < 1 - dev.mean() < 0.5                      # a final set of a useful size


def test_scene_target_is_ssim_standardised_within_scenes(tool):
    rng = np.random.default_rng(3)
    y = rng.uniform(0.2, 0.9, 30)
    scenes = np.repeat(["a", "b"], [10, 20])
    t = tool.scene_target(y, scenes)
    for sc in ("a", "b"):
        q = scenes == sc
        assert t[q] == pytest.approx((y[q] - y[q].mean()) / (y[q].std() + 1e-3))


def test_exported_trees_predict_as_scikit_learn_does(tool):
    from holo2d.metrics.hiq import predict, predict_trees
    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 5))
    scenes = np.repeat(np.arange(60), 10)
    y = np.where(x[:, 0] > 0.3, 0.2, 0.0) - 0.1 * (x[:, 2] < -0.5) + 0.3 * rng.random(60)[scenes]
    est = tool.fit_hgb(x, y, scenes, max_iter=40)
    trees = tool.export_trees(est)
    got = predict_trees(x, trees) + trees["baseline"]
    assert got == pytest.approx(est.predict(x), abs=1e-9)
    # a point exactly on a threshold goes where scikit-learn sends it
    f, t = int(trees["feature"][0, 0]), est._predictors[0][0].nodes["num_threshold"][0]
    edge = x[:3].copy()
    edge[:, f] = t
    assert predict_trees(edge, trees) + trees["baseline"] == pytest.approx(est.predict(edge), abs=1e-9)
    # the shipped form: the chosen columns, scaled to SSIM, learns the within-scene order
    model = tool.fit_model(np.hstack([rng.normal(size=(600, 2)), x]), y, scenes, [2, 3, 4, 5, 6],
                           max_iter=40)
    p = predict(np.hstack([rng.normal(size=(600, 2)), x]), model)
    within = [np.corrcoef(p[scenes == s], y[scenes == s])[0, 1] for s in range(60)]
    assert np.nanmean(within) > 0.8


@pytest.fixture(scope="module")
def fresh(tool):
    """The first two scenes of another master seed (never rendered for training), kept small."""
    from holo2d import api
    from holo2d.metrics import ssim
    out = []
    for spec in tool.scene_list(2, seed=2027):
        spec = {**spec, "micro_images": [min(8, spec["micro_images"][0]), min(6, spec["micro_images"][1])],
                "height_factor": 1.0}
        d = tool.render_scene(spec)
        gt = d["gt"] / 65535.0
        lf = api.prepare(d["raw"].astype(np.float32) / 255.0, tool._camera(spec))
        out.append((spec, d, lf, [ssim(i, gt) for i in d["images"]]))
    return out


def test_shipped_model_and_reprojection_rank_fresh_scenes(fresh):
    """Per-scene Spearman against SSIM on scenes of sources and cameras drawn anew."""
    from scipy.stats import spearmanr
    from holo2d.metrics import hiq
    from holo2d.metrics.reprojection import reprojection_score
    for spec, d, lf, truth in fresh:
        assert len(d["tags"]) >= 10
        h = [hiq(i) for i in d["images"]]
        r = [reprojection_score(i, lf) for i in d["images"]]
        assert spearmanr(h, truth).statistic >= 0.7, (spec["id"], h, truth)
        assert spearmanr(r, truth).statistic >= 0.7, (spec["id"], r, truth)
