"""Bad input through the command line: one line, exit code 2, no output left."""
import numpy as np
import pytest

from holo2d.camera import Camera
from holo2d.io import read_image, write_image


@pytest.fixture
def raw(tmp_path):
    rng = np.random.default_rng(0)
    p = tmp_path / "raw.png"
    write_image(p, rng.random((60, 90, 3)).astype(np.float32), bits=16)
    return p


def _one_line_error(capsys, expected):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0] == f"holo2d: error: {expected}"


def test_extract_writes_output(cli, raw, tmp_path):
    out = tmp_path / "o.png"
    assert cli(["extract", raw, "-o", out, "--pitch", 15, "--method", "sspbe",
                "--patch", 4, "--height", 40, "-q"]) == 0
    assert read_image(out).shape == (40, 60, 3)


def test_focal_stack_one_file_per_patch(cli, raw, tmp_path):
    out = tmp_path / "f.png"
    assert cli(["extract", raw, "-o", out, "--pitch", 15, "--method", "sspbe",
                "--patch", "3:4:0.5", "--height", 20, "-q"]) == 0
    assert sorted(p.name for p in tmp_path.glob("f_*.png")) == ["f_M3.5.png", "f_M3.png", "f_M4.png"]


def test_stereo_and_anaglyph(cli, raw, tmp_path):
    out = tmp_path / "s.png"
    assert cli(["extract", raw, "-o", out, "--pitch", 15, "--method", "sspbe", "--patch", 4,
                "--height", 20, "--stereo", 4, "--anaglyph", "--no-zero-parallax", "--side-by-side",
                "-q"]) == 0
    names = sorted(p.name for p in tmp_path.glob("s_*.png"))
    assert names == ["s_anaglyph.png", "s_left.png", "s_right.png", "s_sbs.png"]
    left, right = read_image(tmp_path / "s_left.png"), read_image(tmp_path / "s_right.png")
    ana = read_image(tmp_path / "s_anaglyph.png")
    np.testing.assert_array_equal(ana[..., 0], left[..., 0])
    np.testing.assert_array_equal(ana[..., 1:], right[..., 1:])
    assert read_image(tmp_path / "s_sbs.png").shape[1] == 2 * left.shape[1]


def test_camera_file_and_save_camera(cli, raw, tmp_path):
    Camera(pitch_x=15, inverted=True).save(tmp_path / "c.toml")
    assert cli(["extract", raw, "-o", tmp_path / "o.png", "--camera", tmp_path / "c.toml",
                "--method", "ave", "--save-camera", tmp_path / "used.toml", "-q"]) == 0
    assert Camera.load(tmp_path / "used.toml") == Camera(pitch_x=15, inverted=True)


def _png_0x0(path):
    import struct
    import zlib

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 0, 0, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b""))


@pytest.mark.parametrize("case", ["missing", "truncated", "text", "zero", "big_pitch",
                                  "neg_pitch", "nan_pitch", "zero_pitch", "inf_pitch", "big_crop",
                                  "no_folder", "same", "folder", "exists"])
def test_bad_input(cli, raw, tmp_path, capsys, case):
    out = tmp_path / "out.png"
    args = ["extract", raw, "-o", out, "--pitch", 15, "--method", "sspbe", "--patch", 4]
    if case == "missing":
        args[1] = tmp_path / "nope.png"
        expected = f"cannot read '{tmp_path / 'nope.png'}': file not found; check the path"
    elif case == "truncated":
        bad = tmp_path / "trunc.png"
        bad.write_bytes(raw.read_bytes()[:500])
        args[1] = bad
        expected = (f"cannot read '{bad}': not a valid or complete PNG image; "
                    "re-export or re-download the file")
    elif case == "text":
        bad = tmp_path / "notes.png"
        bad.write_text("this is not an image\n")
        args[1] = bad
        expected = (f"cannot read '{bad}': not a valid or complete PNG image; "
                    "re-export or re-download the file")
    elif case == "zero":
        bad = tmp_path / "zero.png"
        _png_0x0(bad)
        args[1] = bad
        expected = f"cannot use '{bad}': image is empty (0x0 px)"
    elif case == "big_pitch":
        args[5] = 31
        expected = ("pitch 31 x 31 px is larger than half the 90x60 image; "
                    "check --pitch (it is the micro-image size in pixels)")
    elif case == "neg_pitch":
        args[5] = -3
        expected = "pitch_x must be a positive finite number of pixels, got -3.0; give the micro-image pitch, e.g. --pitch 75"
    elif case == "nan_pitch":
        args[5] = "nan"
        expected = "pitch_x must be a positive finite number of pixels, got nan; give the micro-image pitch, e.g. --pitch 75"
    elif case in ("zero_pitch", "inf_pitch"):
        args[5] = 0 if case == "zero_pitch" else "inf"
        expected = (f"pitch_x must be a positive finite number of pixels, got "
                    f"{'0.0' if case == 'zero_pitch' else 'inf'}; give the micro-image pitch, e.g. --pitch 75")
    elif case == "folder":
        args[3] = f"{tmp_path}/"
        expected = f"cannot write '{tmp_path}/': it is a folder; give an image file name such as '{tmp_path / 'out.png'}'"
    elif case == "exists":
        out.write_bytes(b"old")
        expected = (f"'{out}' already exists; holo2d does not overwrite it unless told: "
                    "give --overwrite (-y) to replace it, or choose another output name")
    elif case == "big_crop":
        args += ["--crop", "30,30,0,0"]
        expected = "crop window (up 30, down 30, left 0, right 0) is larger than the 90x60 image; reduce --crop"
    elif case == "no_folder":
        out = tmp_path / "nofolder" / "o.png"
        args[3] = out
        expected = f"cannot write '{out}': folder '{out.parent}' does not exist; create it first"
    elif case == "same":
        args[3] = raw
        out = raw
        expected = f"cannot write '{raw}': it is the input file; choose another output path"
    before = raw.read_bytes()
    assert cli(args) == 2
    _one_line_error(capsys, expected)
    if case == "exists":
        assert out.read_bytes() == b"old"
    elif case not in ("same", "folder"):
        assert not out.exists()
    assert raw.read_bytes() == before
    leftovers = [p.name for p in tmp_path.rglob("*") if p.name.startswith(".")]
    assert leftovers == []


def test_help_shows_examples(cli, capsys):
    assert cli(["extract", "--help"]) == 0
    assert "holo2d extract raw.png -o out.png" in capsys.readouterr().out


def test_python_dash_m(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "holo2d", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "extract" in r.stdout


def test_option_a_method_does_not_take_is_refused(cli, raw, tmp_path, capsys):
    out = tmp_path / "o.png"
    assert cli(["extract", raw, "-o", out, "--pitch", 15, "--method", "sspbe", "--patch", 4,
                "--bayer", "RGGB"]) == 2
    _one_line_error(capsys, "method 'sspbe' does not take the option 'bayer'; "
                            "drop it or choose a method that does")
    assert not out.exists()


def test_command_list_is_each_commands_own_help():
    from holo2d.cli import SUBCOMMANDS, _LazyGroup
    for name, (_, listed) in SUBCOMMANDS.items():
        cmd = _LazyGroup._load(name)
        assert cmd is not None, name
        assert cmd.get_short_help_str(limit=1000) == listed, name


def test_import_and_top_level_help_load_no_numerical_stack():
    """``import holo2d`` and ``holo2d --help`` stay free of numba / scipy / scikit-image."""
    import subprocess
    import sys
    code = ("import sys, contextlib, io\n"
            "import holo2d\n"
            "from holo2d.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n"
            "        main(['--help'])\n"
            "    except SystemExit:\n"
            "        pass\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'numba', 'scipy', 'skimage'}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout
