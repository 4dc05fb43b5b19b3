"""RayCalibData XML -> Camera (holo2d.raycalib, SPEC §2): the mapping, bad and hostile files,
and the sign conventions checked on the real Raytrix R42 crop."""
import json
import math
import time
import tracemalloc

import numpy as np
import pytest

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.raycalib import MAX_BYTES, focus_patches, parse_raycalib, read_raycalib

from conftest import REAL_DATA

R42 = REAL_DATA / "raytrix_r42_sc2_klein"


def _xml(offset=(17.76, 14.905), diameter=34.8647, rotation=0.0, base_y=(0.5, -0.866025388),
         types=(((0, 0), (1, 3)), ((1, 0), (2.8, 4)), ((-1, 0), (3.8, 100))), drop=None, root="RayCalibData"):
    parts = {
        "offset": f"<offset units='pix'><x>{offset[0]}</x><y>{offset[1]}</y></offset>",
        "diameter": f"<diameter units='pix'>{diameter}</diameter>",
        "rotation": f"<rotation units='rad'>{rotation}</rotation>",
        "lens_base_x": "<lens_base_x><x>1</x><y>0</y></lens_base_x>",
        "lens_base_y": f"<lens_base_y><x>{base_y[0]}</x><y>{base_y[1]}</y></lens_base_y>",
    }
    body = "".join(v for k, v in parts.items() if k != drop)
    for i, ((x, y), (lo, hi)) in enumerate(types):
        body += (f"<lens_type id='{i}'><offset><x>{x}</x><y>{y}</y></offset>"
                 f"<depth_range><min>{lo}</min><max>{hi}</max></depth_range></lens_type>")
    return f"<{root} version='1.0'>{body}</{root}>"


def test_mapping_of_a_hex_file():
    cam = parse_raycalib(_xml(), (670, 964))
    assert cam.grid == "hex" and cam.pitch_x == pytest.approx(34.8647)
    assert cam.pitch_y == pytest.approx(34.8647 * math.sqrt(3) / 2)
    assert cam.rotation == pytest.approx(0.0, abs=1e-9)
    # the central lens: from the image centre, x right and y up
    assert cam.centre(0, 0) == pytest.approx((964 / 2 + 17.76, 670 / 2 - 14.905))
    # three types, one per sub-lattice; the central lens's type is the near one
    assert len(cam.lens_types) == 3
    assert int(cam.lens_type(0, 0)) == 0
    assert {int(cam.lens_type(k, l)) for k, l in ((0, 0), (1, 0), (-1, 0))} == {0, 1, 2}
    # offsets point from a member to the central lens (measured on the R42 crop)
    assert int(cam.lens_type(-1, 0)) == 1 and int(cam.lens_type(1, 0)) == 2
    # no two neighbours alike
    t = cam.lens_type(np.arange(-4, 5)[None, :], np.arange(-4, 5)[:, None])
    assert (t[:, 1:] != t[:, :-1]).all()
    assert (t[1:, :] != t[:-1, :]).all()
    # the focus order follows the depth ranges: near type (small v) largest M
    f = [lt.focus_patch for lt in cam.lens_types]
    assert f[0] > f[1] > f[2] > 0
    assert cam.lens_types[2].depth_range == (3.8, 100.0)


def test_focus_patches_put_the_type_boundaries_at_the_range_overlaps():
    pitch = 30.0
    ranges = [(1.0, 3.0), (2.8, 4.0), (3.8, 100.0)]
    f = focus_patches(ranges, pitch)
    # where two types are equally blurred (|M - f_a| = |M - f_b|): the middle of the overlap
    for (a, b), (lo, hi) in zip([(0, 1), (1, 2)], [(2.8, 3.0), (3.8, 4.0)]):
        m_equal = 0.5 * (f[a] + f[b])
        assert m_equal == pytest.approx(0.5 * (pitch / hi + pitch / lo))
    # each type is the sharpest inside its own range, well away from the overlaps
    for i, (lo, hi) in enumerate(ranges):
        for v in (lo * 1.05, min(hi, 8.0) * 0.95):
            m = pitch / v
            assert int(np.argmin([abs(m - x) for x in f])) == i, (i, v, f)
    # the types given in any order get the same focus
    assert focus_patches(ranges[::-1], pitch) == pytest.approx(f[::-1])


def test_turned_and_mirrored_bases():
    # lens_base_y pointing up (y up): the same lattice
    a = parse_raycalib(_xml(base_y=(0.5, 0.866025388)), (600, 800))
    b = parse_raycalib(_xml(), (600, 800))
    assert (a.grid, a.rotation, a.centre(0, 0)) == (b.grid, pytest.approx(b.rotation), b.centre(0, 0))
    # a grid turned by 0.1 rad counter-clockwise on screen = -5.73 degrees in holo2d (clockwise)
    c = parse_raycalib(_xml(rotation=0.1), (600, 800))
    assert c.rotation == pytest.approx(-math.degrees(0.1))
    # a square grid
    s = parse_raycalib(_xml(base_y=(0, 1), types=()), (600, 800))
    assert s.grid == "square" and s.pitch_y == pytest.approx(s.pitch_x) and s.lens_types == ()


@pytest.mark.parametrize("drop", ["offset", "diameter", "lens_base_x", "lens_base_y"])
def test_missing_element_is_named(drop):
    with pytest.raises(InputError, match=f"<{drop}>") as e:
        parse_raycalib(_xml(drop=drop), (600, 800))
    assert "\n" not in str(e.value)


def test_missing_lens_type_part_is_named():
    xml = _xml().replace("<depth_range><min>2.8</min><max>4</max></depth_range>", "")
    with pytest.raises(InputError, match=r"<lens_type\[1\]/depth_range>"):
        parse_raycalib(xml, (600, 800))
    xml = _xml().replace("<min>2.8</min>", "<min>two</min>")
    with pytest.raises(InputError, match="finite number"):
        parse_raycalib(xml, (600, 800))


def test_foreign_and_malformed_xml():
    with pytest.raises(InputError, match="root is <svg>, not <RayCalibData>"):
        parse_raycalib("<svg xmlns='http://www.w3.org/2000/svg'><rect/></svg>", (600, 800))
    with pytest.raises(InputError, match="not well-formed"):
        parse_raycalib(_xml()[:-20], (600, 800))
    with pytest.raises(InputError, match="60 or 120"):
        parse_raycalib(_xml(base_y=(0.7071, 0.7071)), (600, 800))


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<RayCalibData><diameter>&lol9;</diameter></RayCalibData>"""

EXTERNAL = """<?xml version="1.0"?>
<!DOCTYPE r [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<RayCalibData><diameter>&xxe;</diameter></RayCalibData>"""


@pytest.mark.parametrize("text", [BILLION_LAUGHS, EXTERNAL], ids=["billion-laughs", "external-entity"])
def test_hostile_xml_fails_in_one_line_without_expanding(tmp_path, text):
    path = tmp_path / "evil.xml"
    path.write_text(text)
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="refused XML") as e:
        read_raycalib(path, (600, 800))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "\n" not in str(e.value)
    assert peak < 5e6 and time.perf_counter() - t0 < 2.0


def test_oversized_and_absent_files(tmp_path):
    big = tmp_path / "big.xml"
    big.write_bytes(b"<RayCalibData>" + b" " * (MAX_BYTES + 10) + b"</RayCalibData>")
    with pytest.raises(InputError, match="larger than"):
        read_raycalib(big, (600, 800))
    with pytest.raises(InputError, match="not found"):
        read_raycalib(tmp_path / "none.xml", (600, 800))


def test_camera_round_trips_through_toml(tmp_path):
    cam = parse_raycalib(_xml(), (670, 964))
    cam.save(tmp_path / "c.toml")
    back = Camera.load(tmp_path / "c.toml")
    assert back == cam


# ----------------------------------------------------------------------- the real crop
real = pytest.mark.skipif(not R42.is_dir(), reason=f"real test data not found at {R42} (set HOLO2D_REAL_DATA)")


def _lattice_distance(cam_a: Camera, point) -> float:
    """Distance of ``point`` (x, y) to the nearest micro-image centre of ``cam_a``."""
    k = np.arange(-40, 41)[None, :]
    l = np.arange(-40, 41)[:, None]
    cx, cy = cam_a.centre(k, l)
    return float(np.min(np.hypot(cx - point[0], cy - point[1])))


@pytest.mark.real
@real
def test_real_xml_gives_the_source_json_geometry():
    from holo2d.io import read_image
    src = json.loads((R42 / "source.json").read_text())
    img = read_image(R42 / src["file"])
    cam = read_raycalib(R42 / src["calibration_file"], img.shape)
    assert cam.grid == src["grid"] == "hex"
    assert cam.pitch_x == pytest.approx(34.865, abs=1e-3)
    assert cam.pitch_y == pytest.approx(src["pitch_y"], abs=1e-3)
    assert len(cam.lens_types) == 3
    cam.validate(img.shape)


@pytest.mark.real
@real
def test_real_xml_offset_is_y_up_on_the_image():
    """The XML's lattice against the micro-image centres found from the image alone.

    The calibration (from the lens boundaries) puts a centre within 4 px of
    the XML's central lens read with y up; read with y down the central
    lens would fall half a pitch off the found lattice (every other row
    shifted).  The offset's x to the left would move it by one lens (and
    0.7 px): that reading is refused by the lens types
    (tests/test_lens_types.py), which sit on the sub-lattices as read here.
    """
    from holo2d.calibrate import calibrate
    from holo2d.io import read_image
    img = read_image(R42 / "sc2_klein.png")
    found = calibrate(img).camera
    found = found.replace(offset_x=found.offset_x + found.crop[2], offset_y=found.offset_y + found.crop[0],
                          crop=(0, 0, 0, 0))
    h, w = img.shape[:2]
    ox, oy = 17.759811322506, 14.905208990217
    assert _lattice_distance(found, (w / 2 + ox, h / 2 - oy)) < 4.0
    assert _lattice_distance(found, (w / 2 + ox, h / 2 + oy)) > 10.0
    assert _lattice_distance(found, (w / 2 - ox, h / 2 + oy)) > 10.0


def _cli(args):
    from holo2d.cli import main
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code
    return 0


def test_extract_reads_the_xml_given_or_beside_the_raw(tmp_path, caplog, capsys):
    import logging

    from holo2d.io import read_image, write_image
    from holo2d.synth import synthesize
    syn = synthesize("three_planes", camera=Camera(pitch_x=30.0, grid="hex"), micro_images=(10, 8))
    h, w = syn.raw.shape[:2]
    cam = syn.camera
    write_image(tmp_path / "shot.png", syn.raw)
    (tmp_path / "cam.toml").write_text("")
    cam.save(tmp_path / "cam.toml")
    xml = _xml(offset=(cam.offset_x - w / 2, h / 2 - cam.offset_y), diameter=cam.pitch_x, types=())
    (tmp_path / "given.xml").write_text(xml)
    assert parse_raycalib(xml, (h, w)).centre(0, 0) == pytest.approx(cam.centre(0, 0))
    assert _cli(["extract", tmp_path / "shot.png", "-o", tmp_path / "a.png", "--method", "ave",
                 "--camera", tmp_path / "cam.toml"]) == 0
    assert _cli(["extract", tmp_path / "shot.png", "-o", tmp_path / "b.png", "--method", "ave",
                 "--camera", tmp_path / "given.xml"]) == 0
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), read_image(tmp_path / "b.png"))
    # beside the raw, with the raw's stem: used when no geometry is given, and -v says so
    (tmp_path / "shot.xml").write_text(xml)
    with caplog.at_level(logging.INFO, logger="holo2d"):
        assert _cli(["extract", tmp_path / "shot.png", "-o", tmp_path / "c.png", "--method", "ave", "-v"]) == 0
    assert "RayCalibData file beside the raw" in caplog.text
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), read_image(tmp_path / "c.png"))
    # a broken one beside the raw: one line naming the element, exit 2, no output
    (tmp_path / "shot.xml").write_text(_xml(drop="diameter"))
    capsys.readouterr()
    assert _cli(["extract", tmp_path / "shot.png", "-o", tmp_path / "d.png", "--method", "ave"]) == 2
    err = capsys.readouterr().err.strip()
    assert "<diameter>" in err and "\n" not in err
    assert not (tmp_path / "d.png").exists()


@pytest.mark.real
@real
def test_real_calibrate_json_with_the_xml_lists_three_lens_types(capsys):
    """`calibrate --camera sc2_klein.xml --json`: hex, pitch 34.865, three lens types, their
    focus from the XML's depth ranges (near type 0 the largest patch size), on the raw's
    numbering after the crop of complete micro-images."""
    assert _cli(["calibrate", R42 / "sc2_klein.png", "--camera", R42 / "sc2_klein.xml", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["grid"] == "hex" and d["pitch_x"] == pytest.approx(34.865, abs=1e-3)
    assert len(d["lens_types"]) == 3 and d["lens_types_confidence"] == 1.0
    focus = [t["focus_patch"] for t in d["lens_types"]]
    assert focus == sorted(focus, reverse=True)
    cam = Camera.from_dict({k: v for k, v in d.items() if k != "lens_types_confidence"})
    assert sorted(int(cam.lens_type(*t["offset"])) for t in d["lens_types"]) == [0, 1, 2]
