"""``holo2d metrics`` (SPEC §8): output formats, options, exit codes."""
import csv
import io
import json

import numpy as np
import pytest
from skimage import data

from holo2d.io import write_image
from holo2d.metrics import aqi, brisque, niqe

from _metrics_images import reference_image


@pytest.fixture
def images(tmp_path):
    paths = {}
    for name in ("camera", "camera blur"):
        p = tmp_path / (name.replace(" ", "_") + ".png")
        write_image(p, reference_image(name))
        paths[name] = p
    return paths


def _stdout(capsys):
    return capsys.readouterr().out


def test_json_keys_and_values(cli, capsys, images):
    assert cli(["metrics", images["camera"], images["camera blur"], "--json"]) == 0
    rows = json.loads(_stdout(capsys))
    assert [set(r) for r in rows] == [{"file", "niqe", "brisque", "aqi"}] * 2
    assert rows[0]["file"] == str(images["camera"])
    g = reference_image("camera")
    # an 8-bit PNG read as float gives exactly the numbers of the uint8 array
    assert rows[0]["niqe"] == niqe(g)
    assert rows[0]["brisque"] == brisque(g)
    assert rows[0]["aqi"] == aqi(g)


def test_rgb_file_gives_the_library_numbers(cli, capsys, tmp_path):
    from holo2d.io import read_image
    p = tmp_path / "rgb.png"
    write_image(p, data.chelsea())
    assert cli(["metrics", p, "--json"]) == 0
    (row,) = json.loads(_stdout(capsys))
    img = read_image(p)
    assert (row["niqe"], row["brisque"], row["aqi"]) == (niqe(img), brisque(img), aqi(img))


def test_reference_adds_psnr_ssim(cli, capsys, images):
    assert cli(["metrics", images["camera blur"], images["camera"],
                "--reference", images["camera"], "--json", "-q"]) == 0
    blur, same = json.loads(_stdout(capsys))
    assert {"psnr", "ssim"} <= set(blur)
    assert 20 < blur["psnr"] < 40 and 0 < blur["ssim"] < 1
    assert same["psnr"] is None  # infinite: JSON null
    assert same["ssim"] == pytest.approx(1.0)


def test_camera_adds_seam(cli, capsys, tmp_path):
    img = data.gravel()
    p = tmp_path / "x.png"
    write_image(p, img)
    toml = tmp_path / "camera.toml"
    toml.write_text('pitch_x = 16.0\npitch_y = 16.0\noffset_x = 8.0\noffset_y = 8.0\n'
                    'rotation = 0.0\ngrid = "square"\n')
    assert cli(["metrics", p, "--camera", toml, "--source-shape", "512x512", "--json",
                "-m", "seam"]) == 0
    (row,) = json.loads(_stdout(capsys))
    assert set(row) == {"file", "seam"}
    assert row["seam"] == pytest.approx(1.0, abs=0.05)


def test_csv_and_normalise(cli, capsys, images):
    assert cli(["metrics", images["camera"], images["camera blur"], "--csv", "--normalise"]) == 0
    rows = list(csv.DictReader(io.StringIO(_stdout(capsys))))
    assert list(rows[0]) == ["file", "niqe", "brisque", "aqi"]
    assert [float(r["niqe"]) for r in rows] == [0.0, 1.0]
    assert [float(r["aqi"]) for r in rows] == [1.0, 0.0]


def test_jobs_give_the_same_rows(cli, capsys, images):
    paths = [images["camera"], images["camera blur"]]
    assert cli(["metrics", *paths, "--json"]) == 0
    serial = json.loads(_stdout(capsys))
    assert cli(["metrics", *paths, "--json", "-j", "2"]) == 0
    assert json.loads(_stdout(capsys)) == serial


def test_text_table(cli, capsys, images):
    assert cli(["metrics", images["camera"]]) == 0
    out = _stdout(capsys).splitlines()
    assert out[0].split() == ["file", "niqe", "brisque", "aqi"]
    assert out[1].split()[1] == f"{niqe(reference_image('camera')):.4f}"


def _bad(cli, capsys, args):
    code = cli(args)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("holo2d: error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_exit_code_2_on_bad_images(cli, capsys, tmp_path):
    small = tmp_path / "small.png"
    write_image(small, np.random.default_rng(0).uniform(size=(50, 200)))
    assert "too small for NIQE" in _bad(cli, capsys, ["metrics", small])
    flat = tmp_path / "flat.png"
    write_image(flat, np.full((128, 128), 0.3))
    err = _bad(cli, capsys, ["metrics", flat])
    assert "flat.png" in err and "constant" in err
    assert "file not found" in _bad(cli, capsys, ["metrics", tmp_path / "missing.png"])


@pytest.mark.parametrize("extra, message", [
    (["--json", "--csv"], "not both"),
    (["--camera", "c.toml"], "--source-shape"),
    (["--source-shape", "10x10"], "--camera"),
    (["-m", "psnr"], "--reference"),
    (["-m", "seam"], "--camera"),
])
def test_exit_code_2_on_bad_options(cli, capsys, images, extra, message):
    assert message in _bad(cli, capsys, ["metrics", images["camera"], *extra])


def test_bad_source_shape(cli, capsys, images, tmp_path):
    toml = tmp_path / "camera.toml"
    toml.write_text("pitch_x = 16.0\n")
    assert "HxW" in _bad(cli, capsys, ["metrics", images["camera"], "--camera", toml,
                                       "--source-shape", "512"])


def test_mismatched_reference(cli, capsys, images, tmp_path):
    other = tmp_path / "other.png"
    write_image(other, np.random.default_rng(0).uniform(size=(100, 100)))
    assert "reference" in _bad(cli, capsys, ["metrics", images["camera"], "--reference", other])
