"""``holo2d synth``: files, metadata, refusals (exit code 2, one line)."""
import json

import numpy as np
import pytest

from holo2d.camera import Camera
from holo2d.cli import main
from holo2d.io import read_image
from holo2d.synth import synthesize

FILES = ("raw.png", "gt.png", "patch_map.npy", "patch_map.png", "camera.toml", "scene.json")


def run(args):
    with pytest.raises(SystemExit) as exc:
        main(["synth", *args])
    return exc.value.code


def test_writes_all_files(tmp_path):
    out = tmp_path / "scene"
    args = ["three_planes", "-o", str(out), "--pitch", "36", "--inverted", "--noise", "0.01",
            "--seed", "3", "--border", "4", "--pov", "2,-1", "--gt-height", "64"]
    assert run(args) == 0
    for name in FILES:
        assert (out / name).is_file(), name
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left
    cam = Camera.load(out / "camera.toml")
    ref = synthesize("three_planes", camera=Camera(pitch_x=36, inverted=True), noise=0.01, seed=3, border=4)
    assert cam == ref.camera and cam.crop == (4, 4, 4, 4)
    raw = read_image(out / "raw.png")
    np.testing.assert_allclose(raw, ref.raw, atol=1 / 65535)
    gt = read_image(out / "gt.png")
    np.testing.assert_allclose(gt, ref.gt(pov=(2, -1), out_height=64), atol=1 / 65535)
    pm = np.load(out / "patch_map.npy")
    np.testing.assert_array_equal(pm, ref.patch_map(pov=(2, -1)))
    assert read_image(out / "patch_map.png").shape == ref.gt().shape
    meta = json.loads((out / "scene.json").read_text())
    assert meta["scene"] == "three_planes" and meta["seed"] == 3 and meta["pov"] == [2.0, -1.0]
    assert meta["render"]["noise"] == 0.01 and meta["camera"]["inverted"] is True
    assert set(meta["files"]) >= set(FILES) - {"scene.json"}
    # same seed, same bytes
    out2 = tmp_path / "again"
    assert run(args[:2] + [str(out2)] + args[3:]) == 0
    for name in FILES:
        if name != "scene.json":
            assert (out / name).read_bytes() == (out2 / name).read_bytes(), name


def test_options_reach_the_renderer(tmp_path):
    out = tmp_path / "o"
    assert run(["random", "-o", str(out), "--grid", "hex", "--rotation", "2", "--bayer",
                "--vignetting", "0.3", "--shape", "300x240", "--supersample", "2", "--seed", "5",
                "--set", "n_layers=3", "--pitch", "35.5"]) == 0
    raw = read_image(out / "raw.png")
    assert raw.shape == (240, 300)
    meta = json.loads((out / "scene.json").read_text())
    assert meta["bayer_pattern"] == "RGGB" and meta["camera"]["grid"] == "hex"
    assert meta["scene_options"] == {"n_layers": 3} and len(meta["layers"]) == 3


def test_lens_types_reach_the_renderer_and_the_camera(tmp_path):
    out = tmp_path / "mf"
    assert run(["plane", "-o", str(out), "--grid", "hex", "--micro-images", "5x4", "--supersample", "2",
                "--lens-types", "6,9,12"]) == 0
    cam = Camera.load(out / "camera.toml")
    assert [t.focus_patch for t in cam.lens_types] == [6.0, 9.0, 12.0]
    assert [t.offset for t in cam.lens_types] == [(0, 0), (1, 0), (2, 0)]
    ref = synthesize("plane", camera=cam, micro_images=(5, 4), supersample=2)
    np.testing.assert_allclose(read_image(out / "raw.png"), ref.raw, atol=1 / 65535)
    plain = synthesize("plane", camera=cam.replace(lens_types=()), micro_images=(5, 4), supersample=2)
    assert np.abs(ref.raw - plain.raw).mean() > 0.005


def test_list_and_help(capsys):
    assert run(["--list"]) == 0
    text = capsys.readouterr().out
    for name in ("plane", "three_planes", "slanted", "smooth", "periodic", "random"):
        assert name in text
    assert run(["--help"]) == 0
    assert "holo2d synth three_planes -o" in capsys.readouterr().out


@pytest.mark.parametrize("args", [
    ["nope", "-o", "{d}"],
    ["plane"],
    [],
    ["plane", "-o", "{d}", "--pitch", "abc"],
    ["plane", "-o", "{d}", "--pitch", "0"],
    ["plane", "-o", "{d}", "--grid", "tri"],
    ["plane", "-o", "{d}", "--shape", "12"],
    ["plane", "-o", "{d}", "--shape", "40x40"],
    ["plane", "-o", "{d}", "--noise", "-1"],
    ["plane", "-o", "{d}", "--supersample", "1.5"],
    ["plane", "-o", "{d}", "--rotation", "60"],
    ["plane", "-o", "{d}", "--pov", "40,0"],
    ["plane", "-o", "{d}", "--set", "colour=1"],
    ["plane", "-o", "{d}", "--gray", "--bayer"],
    ["plane", "-o", "{d}", "--grid", "hex", "--lens-types", "6,9"],
    ["plane", "-o", "{d}", "--grid", "hex", "--lens-types", "6,-9,12"],
    ["plane", "-o", "{f}"],
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args):
    f = tmp_path / "file"
    f.write_text("x")
    d = tmp_path / "out"
    args = [a.format(d=d, f=f) for a in args]
    assert run(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("holo2d: error:") and "\n" not in err, err
    assert "Traceback" not in err
    assert not d.exists()


def test_existing_files_are_replaced_only_with_overwrite(tmp_path, capsys):
    out = tmp_path / "scene"
    out.mkdir()
    (out / "raw.png").write_bytes(b"old")
    assert run(["plane", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"holo2d: error: '{out / 'raw.png'}' already exists; holo2d does not overwrite "
                   "it unless told: give --overwrite (-y) to replace it, or choose another output name"]
    assert (out / "raw.png").read_bytes() == b"old"
    assert run(["plane", "-o", str(out), "-y"]) == 0
    assert read_image(out / "raw.png").ndim == 3
