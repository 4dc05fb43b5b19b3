import numpy as np

from holo2d.output import condition, scale_to_height


def test_wider_is_cut_equally():
    img = np.zeros((10, 30), np.float32)
    img[:, :5] = 1  # to be cut away on the left
    img[:, -5:] = 1
    out = condition(img, 10, 2.0)
    assert out.shape == (10, 20)
    assert out.max() == 0


def test_narrower_gets_equal_black_bars():
    img = np.ones((10, 10, 3), np.float32)
    out = condition(img, 20, 1.5)  # 20 x 20 scaled, then padded to 30
    assert out.shape == (20, 30, 3)
    assert out[:, :5].max() == 0 and out[:, -5:].max() == 0
    assert out[:, 5:25].min() == 1


def test_scale_keeps_aspect_bilinear():
    img = np.tile(np.linspace(0, 1, 40, dtype=np.float32), (20, 1))
    out = scale_to_height(img, 10)
    assert out.shape == (10, 20)
    assert np.all(np.diff(out[0]) > 0)


def test_pad_mode_never_cuts():
    img = np.ones((10, 40), np.float32)
    out = condition(img, 10, 2.0, fit="pad")
    assert out.shape == (20, 40)
    assert out[:5].max() == 0 and out[5:15].min() == 1
    assert condition(img, 10, 2.0, fit="none").shape == (10, 40)
