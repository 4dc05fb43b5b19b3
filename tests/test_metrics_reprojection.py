"""The raw-referenced re-projection score against ground truth (SPEC §3's mapping)."""
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.stats import spearmanr

from holo2d import api
from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.metrics import ssim
from holo2d.metrics.reprojection import reprojection_score
from holo2d.output import condition
from holo2d.synth import synthesize


@pytest.fixture(scope="module", params=[False, True], ids=["upright", "inverted"])
def scene(request):
    cam = Camera(pitch_x=24, inverted=request.param)
    s = synthesize("three_planes", camera=cam, seed=5, micro_images=(10, 8), supersample=3)
    lf = api.prepare(s.raw, s.camera)
    x0, y0, x1, y1 = lf.extent
    height = int(round(y1 - y0))
    gt = condition(s.gt(out_height=height), height, (x1 - x0) / (y1 - y0), "crop")
    return s, lf, gt, height


def test_the_ground_truth_predicts_the_raw_and_damage_lowers_the_score(scene):
    """The truth predicts the micro-images; misplaced content or the wrong optics do not.

    A sensor sample integrates ``mu / M`` X pixels, so a blur within that
    footprint (about 1 px here) is invisible to the raw; beyond it the score
    falls with the blur.
    """
    s, lf, gt, _ = scene
    best = reprojection_score(gt, lf)
    assert best > 0.8
    blurred = [reprojection_score(gaussian_filter(gt, (b, b, 0)), lf) for b in (2, 3, 5, 8)]
    assert best > blurred[0] and np.all(np.diff(blurred) < 0), blurred
    assert blurred[2] < best - 0.05 and blurred[3] < best - 0.1
    mirrored = gt[:, ::-1]                          # the right content in the wrong place
    assert reprojection_score(mirrored, lf) < best - 0.5
    # the other orientation of the micro-images predicts them worse
    other = api.prepare(s.raw, s.camera.replace(inverted=not s.camera.inverted))
    assert reprojection_score(gt, other) < best - 0.5


def test_ranks_extractions_as_ssim_does(scene):
    s, lf, gt, height = scene
    lo, hi = s.scene.m_range
    imgs = [api.render(lf, m, height=height).image for m in ("rpbe", "dapbe", "ave")]
    imgs += [api.render(lf, "sspbe", patch=p, height=height).image for p in (0.75 * lo, lo, hi, 1.15 * hi)]
    imgs += [api.render(lf, "sspe", patch=float(round(p)), height=height).image for p in (lo, hi)]
    score = [reprojection_score(i, lf) for i in imgs]
    truth = [ssim(i, gt) for i in imgs]
    assert spearmanr(score, truth).statistic >= 0.75, list(zip(score, truth))
    assert score[0] > score[2] + 0.2                   # the default far above AVe


def test_bad_range_is_one_line(scene):
    _, lf, gt, _ = scene
    with pytest.raises(InputError, match="m_range"):
        reprojection_score(gt, lf, m_range=(5, 2))


def test_cli_rates_with_the_raw(cli, tmp_path, capsys, scene):
    import json
    from holo2d.io import read_image, write_image
    s, lf, gt, height = scene
    raw, cam = tmp_path / "raw.png", tmp_path / "camera.toml"
    write_image(raw, s.raw)
    s.camera.save(cam)
    paths = []
    for m in ("rpbe", "ave"):
        p = tmp_path / f"{m}.png"
        write_image(p, api.render(lf, m, height=height).image)
        paths.append(str(p))
    capsys.readouterr()
    assert cli(["metrics", *paths, "--raw", str(raw), "--camera", str(cam), "-m", "reprojection",
                "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    lf8 = api.prepare(read_image(raw), s.camera)
    assert rows[0]["reprojection"] == pytest.approx(reprojection_score(read_image(paths[0]), lf8))
    assert rows[0]["reprojection"] > rows[1]["reprojection"] + 0.2
    assert cli(["metrics", paths[0], "-m", "reprojection"]) == 2
    assert "--raw" in capsys.readouterr().err
