"""holo2d.extraction.extract_file: the work of ``holo2d extract``, called from Python (and batch)."""
import inspect

import numpy as np
import pytest

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.extraction import extract_file
from holo2d.io import write_image


@pytest.fixture
def raw(tmp_path):
    rng = np.random.default_rng(3)
    p = tmp_path / "raw.png"
    write_image(p, rng.random((60, 90, 3)).astype(np.float32), bits=16)
    return p


def test_keywords_and_defaults_are_the_commands():
    """Every option of ``extract`` is a keyword of extract_file, with the value click defaults it to.

    Batch reads its defaults from the signature and the command line from click: the two
    must not drift apart (a default of 8 for "8" would change every batch's settings key).
    """
    from holo2d.cli import extract

    given = extract.make_context("extract", ["RAW", "-o", "OUT"]).params
    params = inspect.signature(extract_file).parameters
    options = set(given) - {"verbose", "quiet"}
    assert options == set(params) - {"read_ahead", "on_output"}
    for name in options - {"raw", "out"}:
        assert params[name].kind is params[name].KEYWORD_ONLY, name
        assert params[name].default == given[name], name
        assert type(params[name].default) is type(given[name]), name


def test_writes_what_the_command_writes(cli, raw, tmp_path, capsys):
    """The same files, bytes and order as ``holo2d extract``, and the camera it used."""
    Camera(pitch_x=15, inverted=True).save(tmp_path / "c.toml")
    (tmp_path / "cli").mkdir()
    (tmp_path / "lib").mkdir()
    assert cli(["extract", raw, "-o", tmp_path / "cli" / "s.png", "--camera", tmp_path / "c.toml",
                "--method", "sspbe", "--patch", 4, "--height", 20, "--stereo", 4, "--anaglyph",
                "--side-by-side", "--bits", 16, "-q"]) == 0
    echoed = capsys.readouterr().out.splitlines()
    seen = []
    res = extract_file(raw, tmp_path / "lib" / "s.png", camera=str(tmp_path / "c.toml"),
                       method="sspbe", patch="4", height=20, stereo=4.0, anaglyph=True,
                       side_by_side=True, bits="16", on_output=seen.append)
    assert capsys.readouterr().out == ""                   # the library prints nothing
    assert [p.name for p in res.outputs] == [p.name for p in seen] == \
        ["s_left.png", "s_right.png", "s_sbs.png", "s_anaglyph.png"]
    assert [str(p).replace("/lib/", "/cli/") for p in res.outputs] == echoed
    for p in res.outputs:
        assert p.read_bytes() == (tmp_path / "cli" / p.name).read_bytes(), p.name
    assert res.camera == Camera(pitch_x=15, inverted=True)


def test_bad_option_is_refused_before_any_output(raw, tmp_path):
    with pytest.raises(InputError, match="--views must be RxC"):
        extract_file(raw, tmp_path / "o.png", pitch=15.0, views="3")
    with pytest.raises(InputError, match="need --stereo BASELINE"):
        extract_file(raw, tmp_path / "o.png", pitch=15.0, anaglyph=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw.png"]
