"""Bad input to the metrics: one clear InputError, never a traceback or a NaN."""
import hashlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from holo2d.errors import InputError
from holo2d.metrics import aqi, brisque, niqe, normalise_minmax

NR = [niqe, brisque, aqi]
ROOT = Path(__file__).resolve().parents[1]


def _texture(shape, seed=0):
    return np.random.default_rng(seed).integers(0, 256, shape).astype(np.uint8)


def test_image_smaller_than_one_niqe_block():
    with pytest.raises(InputError, match=r"95x200 px, too small for NIQE.*96x96"):
        niqe(_texture((200, 95)))


def test_one_niqe_block_is_enough():
    assert np.isfinite(niqe(_texture((96, 96))))


def test_niqe_skips_flat_blocks_like_nanmean():
    img = _texture((192, 288))
    img[:, :96] = 0  # black padding, as an extraction with --fit pad has
    assert np.isfinite(niqe(img))


@pytest.mark.parametrize("metric", NR, ids=lambda f: f.__name__)
def test_constant_image(metric):
    with pytest.raises(InputError, match="constant"):
        metric(np.full((128, 128), 0.5, np.float32))


@pytest.mark.parametrize("metric", NR, ids=lambda f: f.__name__)
def test_nan(metric):
    img = np.random.default_rng(0).uniform(size=(128, 128))
    img[5, 7] = np.nan
    with pytest.raises(InputError, match="NaN"):
        metric(img)


@pytest.mark.parametrize("metric", NR, ids=lambda f: f.__name__)
@pytest.mark.parametrize("bad, message", [
    (np.zeros((4, 128, 128)), "neither gray"),
    (np.full((128, 128), 200.0), r"outside \[0, 1\]"),
    (np.zeros((0, 5)), "empty"),
    (np.array([["a"]]), "not a numeric"),
])
def test_wrong_arrays(metric, bad, message):
    with pytest.raises(InputError, match=message):
        metric(bad)


def test_too_small_for_brisque_and_aqi():
    with pytest.raises(InputError, match="BRISQUE"):
        brisque(_texture((15, 40)))
    with pytest.raises(InputError, match="AQI"):
        aqi(_texture((7, 40)))


def test_messages_are_one_line():
    for metric in NR:
        with pytest.raises(InputError) as info:
            metric(np.zeros((3, 3)))
        assert "\n" not in str(info.value)


def test_normalise_minmax():
    np.testing.assert_allclose(normalise_minmax([3.0, 5.0, 4.0]), [0.0, 1.0, 0.5])
    np.testing.assert_array_equal(normalise_minmax([2.0, 2.0]), [0.0, 0.0])
    with pytest.raises(InputError, match="infinite"):
        normalise_minmax([1.0, float("inf")])


def test_shipped_model_data_are_the_audited_files():
    spec = importlib.util.spec_from_file_location("fetch_iqa_models",
                                                  ROOT / "tools" / "fetch_iqa_models.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    for name, digest in tool.EXPECTED.items():
        data = (ROOT / "src" / "holo2d" / "metrics" / "data" / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == digest, name
    notice = (ROOT / "src" / "holo2d" / "metrics" / "data" / "NOTICE").read_text()
    assert notice.count("Copyright (c) 2011 The University of Texas at Austin") == 2


def test_models_load_as_published():
    from holo2d.metrics._model import brisque_range, brisque_svr, niqe_pristine
    mu, cov = niqe_pristine()
    assert mu.shape == (36,) and cov.shape == (36, 36)
    svr = brisque_svr()
    assert svr["sv"].shape == (774, 36) and svr["gamma"] == 0.05 and svr["rho"] == -153.591
    lower, upper, fmin, fmax = brisque_range()
    assert (lower, upper, fmin[0], fmax[0]) == (-1.0, 1.0, 0.338, 10.0)
