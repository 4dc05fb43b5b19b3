import numpy as np
import pytest

from holo2d.errors import InputError
from holo2d.io import read_image, read_sequence, to_float, write_image


@pytest.mark.parametrize("suffix", [".png", ".tif", ".bmp"])
@pytest.mark.parametrize("channels", [1, 3])
def test_round_trip_8bit(tmp_path, suffix, channels):
    rng = np.random.default_rng(1)
    shape = (7, 9) if channels == 1 else (7, 9, 3)
    a = rng.integers(0, 256, shape).astype(np.uint8)
    p = tmp_path / f"a{suffix}"
    write_image(p, a, bits=8)
    b = read_image(p)
    assert b.dtype == np.float32 and b.shape == shape
    np.testing.assert_array_equal(np.round(b * 255).astype(np.uint8), a)


@pytest.mark.parametrize("suffix", [".png", ".tif"])
@pytest.mark.parametrize("channels", [1, 3])
def test_round_trip_16bit_bit_exact(tmp_path, suffix, channels):
    rng = np.random.default_rng(2)
    shape = (5, 11) if channels == 1 else (5, 11, 3)
    a = rng.integers(0, 65536, shape).astype(np.uint16)
    p = tmp_path / f"a{suffix}"
    write_image(p, a, bits=16)
    b = read_image(p)
    np.testing.assert_array_equal(np.round(b.astype(np.float64) * 65535).astype(np.uint16), a)
    # float input written in 16 bits keeps 1/65535 precision
    f = rng.random(shape).astype(np.float32)
    write_image(p, f, bits=16)
    assert np.abs(read_image(p) - f).max() <= 0.5 / 65535 + 1e-7


def test_jpeg_and_rgba_read(tmp_path):
    from PIL import Image
    rgba = np.zeros((6, 8, 4), np.uint8)
    rgba[..., 0] = 200
    rgba[..., 3] = 10
    Image.fromarray(rgba).save(tmp_path / "a.png")
    img = read_image(tmp_path / "a.png")
    assert img.shape == (6, 8, 3)  # alpha dropped
    assert np.allclose(img[..., 0], 200 / 255)
    Image.fromarray(rgba[..., :3]).save(tmp_path / "a.jpg", quality=95)
    j = read_image(tmp_path / "a.jpg")
    assert j.shape == (6, 8, 3) and abs(float(j[..., 0].mean()) - 200 / 255) < 0.02


def test_write_is_atomic_and_refuses_input(tmp_path):
    a = np.full((4, 4), 0.5, np.float32)
    p = tmp_path / "a.png"
    write_image(p, a)
    with pytest.raises(InputError, match="it is the input file"):
        write_image(p, a, inputs=[p])
    assert [f.name for f in tmp_path.iterdir()] == ["a.png"]  # no temporary left behind


def test_write_nan_leaves_nothing(tmp_path):
    a = np.full((4, 4), np.nan, np.float32)
    with pytest.raises(InputError, match="NaN"):
        write_image(tmp_path / "n.png", a)
    assert list(tmp_path.iterdir()) == []


def test_nan_tiff_refused(tmp_path):
    import tifffile
    a = np.zeros((4, 4), np.float32)
    a[1, 1] = np.nan
    tifffile.imwrite(tmp_path / "n.tif", a)
    with pytest.raises(InputError, match="NaN"):
        read_image(tmp_path / "n.tif")


def test_sequence_is_lazy(tmp_path):
    for i in range(3):
        write_image(tmp_path / f"f{i:03d}.png", np.full((3, 3), i / 4, np.float32))
    it = read_sequence(tmp_path)
    assert not isinstance(it, list)
    frames = list(it)
    assert [round(float(f.mean()), 3) for f in frames] == [0.0, 0.251, 0.502]
    assert len(list(read_sequence(str(tmp_path / "f00[12].png")))) == 2
    with pytest.raises(InputError, match="no image frames"):
        list(read_sequence(str(tmp_path / "*.tif")))


def test_to_float_ranges():
    assert to_float(np.array([[0, 255]], np.uint8)).tolist() == [[0.0, 1.0]]
    assert to_float(np.array([[0, 65535]], np.uint16)).tolist() == [[0.0, 1.0]]
