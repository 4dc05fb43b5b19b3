"""Lens types detected from the raw alone (holo2d.calibrate.lens_types, SPEC §2).

Multi-focus raws come from holo2d.synth (a camera with ``lens_types``: per
type the thin-lens disc of |M - M_t| px); the truth is the camera they were
rendered with.  One-type raws of every catalogue scene must list none.
"""
import json
import math

import numpy as np
import pytest

from holo2d.calibrate import calibrate
from holo2d.calibrate.lens_types import F_MIN, band_loss, detect_lens_types, with_lens_types
from holo2d.camera import Camera, lens_colour
from holo2d.synth import synthesize

from conftest import REAL_DATA

R42 = REAL_DATA / "raytrix_r42_sc2_klein"
KW = dict(micro_images=(16, 14), supersample=2, noise=0.01)

# scene, pitch, focus per sub-lattice 0, 1, 2 (which sub-lattice gets which focus varies), seed
MULTI = [("random", 26.0, (5, 8, 11), 3),
         ("random", 30.0, (9, 12, 6), 4),
         ("random", 32.0, (12, 6, 9), 5),
         ("three_planes", 29.0, (9, 6, 12), 0)]


def _multi(scene, pitch, focus, seed):
    types = [{"offset": (c, 0), "focus_patch": f} for c, f in enumerate(focus)]
    cam = Camera(pitch_x=pitch, grid="hex", lens_types=types)
    return synthesize(scene, camera=cam, seed=seed, **KW)


@pytest.fixture(scope="module", params=MULTI, ids=[f"{s}-{p:g}-{f}" for s, p, f, _ in MULTI])
def multi(request):
    return request.param, _multi(*request.param)


def _by_sublattice(lens_types, grid="hex"):
    """{sub-lattice: focus_patch}."""
    return {int(lens_colour(*t.offset, grid, 3)): t.focus_patch for t in lens_types}


def test_band_loss_grows_with_the_blur():
    v = band_loss(np.array([0.0, 1.0, 2.0, 4.0, 8.0, 16.0]))
    assert v[0] == pytest.approx(0.0) and (np.diff(v) < 0).all()


def test_three_types_are_found_with_their_pattern_and_focus_order(multi):
    (scene, pitch, focus, seed), syn = multi
    found = detect_lens_types(syn.raw, syn.camera.replace(lens_types=()))
    assert len(found.lens_types) == 3, found.info
    assert found.confidence >= 1 - 1 / F_MIN
    got = _by_sublattice(found.lens_types)
    # the pattern: each sub-lattice's focus in the true order (nearest depth first)
    assert sorted(range(3), key=lambda c: got[c]) == sorted(range(3), key=lambda c: focus[c]), (got, focus)
    # and near the true focus (the scenes span 0.13-0.4 pitch; the far ends are extrapolated)
    err = [abs(got[c] - focus[c]) for c in range(3)]
    assert np.mean(err) <= 1.5 and max(err) <= 2.5, (got, focus)


def test_a_plane_at_one_depth_is_multi_focus_and_its_focused_type_the_sharpest():
    syn = _multi("plane", 27.0, (5, 8, 11), 0)           # the plane at M = 8
    found = detect_lens_types(syn.raw, syn.camera.replace(lens_types=()))
    assert len(found.lens_types) == 3, found.info
    sharp = found.info["sharpness_by_sublattice"]
    assert int(np.argmax(sharp)) == 1                    # the type focused at 8


ONE = [("random", 26.0, 3), ("random", 31.5, 8), ("random", 28.0, 11), ("three_planes", 30.0, 0),
       ("slanted", 27.0, 0), ("smooth", 32.0, 0), ("periodic", 29.0, 0), ("plane", 28.0, 0)]


@pytest.mark.parametrize("scene,pitch,seed", ONE, ids=[f"{s}-{p:g}-{d}" for s, p, d in ONE])
def test_one_type_raws_list_none(scene, pitch, seed):
    syn = synthesize(scene, camera=Camera(pitch_x=pitch, grid="hex"), seed=seed, **KW)
    found = detect_lens_types(syn.raw, syn.camera)
    assert found.lens_types == (), found.info
    assert found.confidence < 1 - 1 / F_MIN
    assert found.info["F"] < F_MIN


def test_square_grid_lists_none():
    syn = synthesize("three_planes", camera=Camera(pitch_x=30), **KW)
    found = detect_lens_types(syn.raw, syn.camera)
    assert found.lens_types == () and "square" in found.info["reason"]


def test_calibration_reports_the_detected_types():
    (scene, pitch, focus, seed) = MULTI[3]
    syn = _multi(scene, pitch, focus, seed)
    cal = calibrate(syn.raw)
    d = cal.to_dict()
    assert len(d["lens_types"]) == 3 and d["lens_types_confidence"] > 0.6
    json.dumps(d)
    json.dumps(cal.diagnostics, default=float)
    # the sub-lattices in the calibrated camera's numbering: the truth's, by position
    cam, truth = cal.camera, syn.camera
    for c in range(3):
        k, l = c, 0
        x, y = truth.centre(k, l)
        x, y = x - cam.crop[2] + truth.crop[2], y - cam.crop[0] + truth.crop[0]
        from holo2d.calibrate.lens_types import _index_of
        kk, ll = _index_of(cam, x, y)
        got = cam.lens_types[int(cam.lens_type(kk, ll))].focus_patch
        assert abs(got - focus[c]) <= 2.5
    # a one-type raw: none, and the keys load back as a camera
    one = calibrate(synthesize("three_planes", camera=Camera(pitch_x=pitch, grid="hex"), aperture=0.95,
                               **KW).raw)
    d1 = one.to_dict()
    assert d1["lens_types"] == [] and d1["lens_types_confidence"] < 0.6
    assert Camera.from_dict(d1).lens_types == ()


def test_given_types_follow_the_calibrated_numbering():
    (scene, pitch, focus, seed) = MULTI[0]
    syn = _multi(scene, pitch, focus, seed)
    true = syn.camera
    given = true.to_dict()
    cal = calibrate(syn.raw, given=given)
    cam = cal.camera
    assert cal.diagnostics["lens_types"]["from"] == "given"
    # the offset moved to the first complete micro-image; every micro-image keeps its type
    for k in range(3, 9):
        for l in range(3, 7):
            x, y = true.centre(k, l)
            from holo2d.calibrate.lens_types import _index_of
            kk, ll = _index_of(cam, x - cam.crop[2] + true.crop[2], y - cam.crop[0] + true.crop[0])
            assert cam.lens_types[int(cam.lens_type(kk, ll))].focus_patch == \
                true.lens_types[int(true.lens_type(k, l))].focus_patch


# ----------------------------------------------------------------------- the real crop
real = pytest.mark.skipif(not R42.is_dir(), reason=f"real test data not found at {R42} (set HOLO2D_REAL_DATA)")


@pytest.mark.real
@real
def test_real_crop_types_from_the_raw_match_the_xml():
    """From the raw alone, three types; their sub-lattices, ordered by focus, are the XML's.

    This fixes the sign of ``lens_type/offset``: read literally (type 1 at
    the central lens's right neighbour) the far type would sit on the
    sub-lattice that the raw shows as the middle one.
    """
    from holo2d.io import read_image
    from holo2d.raycalib import read_raycalib
    img = read_image(R42 / "sc2_klein.png")
    xml = read_raycalib(R42 / "sc2_klein.xml", img.shape)
    found = detect_lens_types(img, xml.replace(lens_types=()))
    assert len(found.lens_types) == 3 and found.confidence > 0.9, found.info
    got = _by_sublattice(found.lens_types)
    want = _by_sublattice(xml.lens_types)
    assert sorted(range(3), key=got.get) == sorted(range(3), key=want.get), (got, want)
    # the near type (the central lens's) is the least sharp on this far scene
    assert int(np.argmin(found.info["sharpness_by_sublattice"])) == int(lens_colour(0, 0, "hex", 3))


def _calibrate_json(capsys, *args):
    from holo2d.cli import main
    try:
        main(["calibrate", str(R42 / "sc2_klein.png"), "--json", *args])
    except SystemExit as exc:
        assert exc.code in (0, None)
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.real
@real
def test_real_crop_calibrate_command_with_the_xml(capsys):
    d = _calibrate_json(capsys, "--camera", str(R42 / "sc2_klein.xml"))
    assert d["grid"] == "hex" and round(d["pitch_x"], 3) == 34.865
    assert len(d["lens_types"]) == 3
    assert all(set(t) >= {"offset", "focus_patch", "depth_range"} for t in d["lens_types"])
    # from the raw alone: the same three sub-lattices in the same focus order
    alone = _calibrate_json(capsys)
    assert len(alone["lens_types"]) == 3 and alone["lens_types_confidence"] > 0.9
    xml, det = Camera.from_dict(d), Camera.from_dict(alone)
    from holo2d.calibrate.lens_types import _index_of

    def focus_at(cam, x, y):
        k, l = _index_of(cam, x - cam.crop[2], y - cam.crop[0])
        return cam.lens_types[int(cam.lens_type(k, l))].focus_patch
    pts = [xml.centre(k, 5) for k in (5, 6, 7)]
    pts = [(x + xml.crop[2], y + xml.crop[0]) for x, y in pts]
    a = [focus_at(xml, *p) for p in pts]
    b = [focus_at(det, *p) for p in pts]
    assert np.argsort(a).tolist() == np.argsort(b).tolist(), (a, b)
