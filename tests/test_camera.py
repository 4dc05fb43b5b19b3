import math

import numpy as np
import pytest

from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from holo2d.preprocess import complete_window, crop, preprocess, rotate180


def test_centres_integer_pitch():
    cam = Camera(pitch_x=10)
    c = cam.centres((30, 40))
    assert c.shape == (3, 4, 2)
    assert c[0, 0].tolist() == [5.0, 5.0]
    assert c[2, 3].tolist() == [35.0, 25.0]


def test_centres_fractional_and_anisotropic():
    cam = Camera(pitch_x=10.5, pitch_y=9.25, offset_x=6.0, offset_y=5.0)
    assert cam.centre(3, 2) == (6.0 + 31.5, 5.0 + 18.5)


def test_hex_rows_shift_by_half_pitch():
    cam = Camera(pitch_x=10, grid="hex")
    assert math.isclose(cam.pitch_y, 10 * math.sqrt(3) / 2)
    x0, y0 = cam.centre(0, 0)
    x1, y1 = cam.centre(0, 1)
    assert (x1 - x0, round(y1 - y0, 9)) == (5.0, round(10 * math.sqrt(3) / 2, 9))
    assert cam.centre(0, 2)[0] == x0


def test_rotated_grid_centres():
    cam = Camera(pitch_x=20, rotation=30, offset_x=100, offset_y=100)
    x, y = cam.centre(1, 0)
    assert math.isclose(x, 100 + 20 * math.cos(math.radians(30)))
    assert math.isclose(y, 100 + 20 * math.sin(math.radians(30)))  # positive angle: toward +y
    x, y = cam.centre(0, 1)
    assert math.isclose(x, 100 - 20 * math.sin(math.radians(30)))
    assert math.isclose(y, 100 + 20 * math.cos(math.radians(30)))


def test_light_field_is_zero_copy_when_aligned():
    img = np.arange(6 * 9, dtype=np.float32).reshape(6, 9)
    lf = light_field(img, Camera(pitch_x=3))
    assert lf.data.shape == (2, 3, 3, 3)
    assert np.shares_memory(lf.data, img)
    # lf[l, k, v, u] = I(k*3 + u, l*3 + v)
    assert lf.data[1, 2, 0, 1] == img[3, 7]
    assert lf.data[0, 1, 2, 0] == img[2, 3]


def test_light_field_interpolates_fractional_pitch():
    # a linear ramp is reproduced exactly by bilinear resampling
    yy, xx = np.mgrid[0:40, 0:50].astype(np.float32)
    img = (xx + 0.5) * 1.0 + (yy + 0.5) * 100.0  # value = x + 100 y at pixel centres
    cam = Camera(pitch_x=7.5, pitch_y=7.25, offset_x=4.0, offset_y=4.1)
    lf = light_field(img, cam)
    ny, nx = cam.samples
    assert (ny, nx) == (7, 7)
    du, dv = lf.sample_offsets()
    c = lf.centres[1, 2]
    expect = (c[0] + du[None, :]) + 100 * (c[1] + dv[:, None])
    # interior samples are exact; the outermost ring is extrapolated from inside the cell
    np.testing.assert_allclose(lf.data[1, 2, 1:-1, 1:-1], expect[1:-1, 1:-1], rtol=1e-5)
    x_lo, x_hi, y_lo, y_hi = lf.bounds[:, 1, 2]
    assert lf.data[1, 2].min() >= img[y_lo, x_lo] - 1e-3 and lf.data[1, 2].max() <= img[y_hi, x_hi] + 1e-3


def test_only_complete_micro_images():
    cam = Camera(pitch_x=10, offset_x=3, offset_y=3)  # first column/row incomplete
    k0, l0, K, L = cam.complete_range((35, 47))
    assert (k0, l0) == (1, 1)
    c = cam.centres((35, 47))
    assert (c[..., 0] - 5 >= 0).all() and (c[..., 0] + 5 <= 47).all()
    lf = light_field(np.zeros((35, 47), np.float32), cam)
    assert len(list(lf.micro_images())) == K * L


@pytest.mark.parametrize("kwargs, msg", [
    (dict(pitch_x=-3), "positive finite"),
    (dict(pitch_x=float("nan")), "positive finite"),
    (dict(pitch_x=10, grid="tri"), "grid must be"),
    (dict(pitch_x=10, crop=(1, 2, 3)), "4 non-negative"),
    (dict(pitch_x=10, rotation=90), "within ±45"),
])
def test_validation(kwargs, msg):
    with pytest.raises(InputError, match=msg):
        Camera(**kwargs)


def test_pitch_larger_than_half_the_image():
    with pytest.raises(InputError, match="larger than half"):
        Camera(pitch_x=30).validate((50, 80))


def test_toml_round_trip(tmp_path):
    cam = Camera(pitch_x=74.7, pitch_y=74.6, offset_x=37.4, offset_y=33.9, rotation=0.03,
                 grid="square", inverted=True, crop=(1, 2, 3, 4), rotate180=True)
    cam.save(tmp_path / "c.toml")
    assert Camera.load(tmp_path / "c.toml") == cam
    (tmp_path / "bad.toml").write_text("pitch_x = 10\ncolour = 3\n")
    with pytest.raises(InputError, match="unknown camera keys"):
        Camera.load(tmp_path / "bad.toml")


def test_crop_eq7_and_rotation_eq8():
    img = np.arange(5 * 7).reshape(5, 7)
    c = crop(img, (1, 2, 2, 1))  # up, down, left, right
    # x in [d_L, M'-1-d_R] = [2, 5], y in [d_U, N'-1-d_D] = [1, 2]
    np.testing.assert_array_equal(c, img[1:3, 2:6])
    r = rotate180(c)
    N, M = c.shape
    for y in range(N):
        for x in range(M):
            assert r[y, x] == c[N - 1 - y, M - 1 - x]
    with pytest.raises(InputError, match="larger than"):
        crop(img, (3, 2, 0, 0))


def test_preprocess_order_crop_then_rotate():
    img = np.arange(4 * 6).reshape(4, 6)
    cam = Camera(pitch_x=1, crop=(0, 1, 1, 0), rotate180=True)
    np.testing.assert_array_equal(preprocess(img, cam), img[0:3, 1:6][::-1, ::-1])


def test_complete_window_crops_to_whole_micro_images():
    cam = Camera(pitch_x=10, offset_x=8, offset_y=6)
    auto = complete_window(cam, (47, 55))
    img = np.zeros((47, 55))
    pre = preprocess(img, auto)
    # 5 columns (centres 8..48) and 4 rows (centres 6..36) are complete; cells 3..53 x 1..41
    assert auto.crop == (1, 47 - 41, 3, 55 - 53)
    assert pre.shape == (40, 50)
    assert auto.offset_x == 5 and auto.offset_y == 5
    assert auto.is_aligned()


def test_aperture_model_round_trips_and_gains(tmp_path):
    from holo2d.camera import Camera
    cam = Camera(pitch_x=32, grid="hex", aperture_radius=14.5, vignetting=(1.0, 0.9, 0.6))
    path = tmp_path / "cam.toml"
    cam.save(path)
    back = Camera.load(path)
    assert back == cam
    g = back.aperture_gain(np.array([0.0, 7.25, 14.5, 14.6]), 0.0)
    np.testing.assert_allclose(g, [1.0, 0.9, 0.6, 0.0])
    # no model: every sample counts, and the TOML carries no aperture keys
    plain = Camera(pitch_x=32)
    assert "aperture_radius" not in plain.to_dict()
    assert plain.aperture_gain(40.0, 40.0) == 1.0


@pytest.mark.parametrize("bad", [dict(aperture_radius=0), dict(aperture_radius=float("nan")),
                                 dict(aperture_radius=5, vignetting=(1.0,)),
                                 dict(aperture_radius=5, vignetting=(1.0, -0.2))])
def test_aperture_model_refuses_impossible_values(bad):
    from holo2d.camera import Camera
    from holo2d.errors import InputError
    with pytest.raises(InputError):
        Camera(pitch_x=20, **bad)


@pytest.mark.parametrize("cam, shape", [(Camera(pitch_x=17.0, grid="hex"), (160, 220, 3)),
                                        (Camera(pitch_x=13.3, rotation=1.2), (150, 170)),
                                        (Camera(pitch_x=20.5, pitch_y=19.7, offset_x=9.1),
                                         (120, 160, 3))])
def test_compiled_resampling_is_bilinear_gather_to_the_bit(cam, shape):
    from holo2d.camera import bilinear_gather
    img = np.random.default_rng(5).random(shape, dtype=np.float32)
    lf = light_field(img, cam)
    du, dv = lf.sample_offsets()
    xs, ys = np.broadcast_arrays(lf.centres[:, :, 0, None, None] + du[None, None, None, :],
                                 lf.centres[:, :, 1, None, None] + dv[None, None, :, None])
    b = lf.bounds[:, :, :, None, None]
    np.testing.assert_array_equal(lf.data, bilinear_gather(img, xs, ys, (b[0], b[2]), (b[1], b[3])))


# ---------------------------------------------------------------- lens types (SPEC §2)
import itertools

from holo2d.camera import LensType, lens_colour

THREE_TYPES = [{"offset": (0, 0), "focus_patch": 6.0, "depth_range": (4.0, 8.0)},
               {"offset": (1, 0), "focus_patch": 9.0},
               {"offset": (-1, 0), "focus_patch": 12.0}]


@pytest.mark.parametrize("grid, n", [("hex", 3), ("square", 2), ("square", 3)])
def test_lens_types_no_two_neighbours_alike(grid, n):
    """Micro-images one pitch apart (the nearest neighbours) never share a type,
    and a type's nearest members are sqrt(3) pitch apart on hex (Raytrix's sub-grid)."""
    cam = Camera(pitch_x=20.0, grid=grid, rotation=3.0,
                 lens_types=[{"offset": (i, 0), "focus_patch": 5.0 + i} for i in range(n)])
    k, l = np.meshgrid(np.arange(-4, 9), np.arange(-5, 8))
    x, y = cam.centre(k, l)
    t = cam.lens_type(k, l)
    pts = np.stack([x.ravel(), y.ravel()], 1)
    d = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
    same = t.ravel()[:, None] == t.ravel()[None]
    near = (d > 1e-6) & (d < cam.pitch_x * 1.01)
    assert near.sum() > 100 and not (same & near).any()
    if grid == "hex":
        own = np.where(same & (d > 1e-6), d, np.inf).min(axis=1)
        np.testing.assert_allclose(own, np.sqrt(3) * cam.pitch_x, rtol=1e-9)
    assert sorted(np.unique(t)) == list(range(n))


def test_lens_types_offset_names_the_type():
    cam = Camera(pitch_x=30, grid="hex", lens_types=THREE_TYPES)
    for i, spec in enumerate(THREE_TYPES):
        assert int(cam.lens_type(*spec["offset"])) == i
    # every micro-image of a type is three columns apart along a row
    assert cam.lens_type(np.arange(0, 12, 3), 4).tolist() == [int(cam.lens_type(0, 4))] * 4


def test_lens_types_toml_round_trip(tmp_path):
    cam = Camera(pitch_x=34.865, grid="hex", lens_types=THREE_TYPES)
    cam.save(tmp_path / "c.toml")
    back = Camera.load(tmp_path / "c.toml")
    assert back == cam
    assert back.lens_types[0] == LensType((0, 0), 6.0, (4.0, 8.0))
    assert back.lens_types[1].depth_range is None
    # a one-type camera writes no key, and old files keep loading
    assert "lens_types" not in Camera(pitch_x=30).to_dict()


@pytest.mark.parametrize("types, match", [
    ([{"offset": (0, 0), "focus_patch": 6}, {"offset": (3, 0), "focus_patch": 9},
      {"offset": (1, 0), "focus_patch": 12}], "sub-lattices"),
    ([{"offset": (0, 0), "focus_patch": 6}, {"offset": (1, 0), "focus_patch": 9}], "3 lens types"),
    ([{"offset": (0, 0), "focus_patch": -1}], "focus_patch"),
    ([{"offset": (0, 0), "focus_patch": 5, "depth_range": (3, 2)}], "depth_range"),
    ([{"offset": (0,), "focus_patch": 5}], "offset"),
    ([{"offset": (0, 0), "focus": 5}], "lens_types"),
])
def test_lens_types_refused(types, match):
    with pytest.raises(InputError, match=match):
        Camera(pitch_x=30, grid="hex", lens_types=types)


def test_light_field_lens_types_follow_absolute_index():
    """The 4D view's type map is the camera's at the complete micro-images' own (k, l)."""
    cam = Camera(pitch_x=20, grid="hex", offset_x=-5.0, offset_y=10, lens_types=THREE_TYPES)
    lf = light_field(np.zeros((120, 200), np.float32), cam)
    k0, l0, K, L = cam.complete_range(lf.shape)
    assert k0 == 1  # the first column's micro-image is incomplete
    assert lf.lens_types.shape == lf.grid_shape
    for l, k in itertools.product(range(L), range(K)):
        assert lf.lens_types[l, k] == cam.lens_type(k0 + k, l0 + l)
