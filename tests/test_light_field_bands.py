"""The 4D samples of a resampled grid, made a band of micro-image rows at a time.

On a hexagonal (or fractional, rotated) grid the default method never holds
the whole 4D view: the similarity map and the mean micro-image read it band
by band (:meth:`holo2d.camera.LightField.data_bands`).  The numbers must be
those of the whole view, to the bit, for any band height.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from holo2d import aperture, api
from holo2d.camera import Camera, light_field
from holo2d.patches import similarity
from holo2d.synth import synthesize


@pytest.fixture(scope="module")
def hex_scene():
    # seed 5: not a seed the methods were set on
    return synthesize("three_planes", camera=Camera(pitch_x=24.0, grid="hex"), micro_images=(16, 12),
                      seed=5, aperture=0.9)


def _whole(lf):
    """The same light field with its whole 4D view made (the reference numbers)."""
    return dataclasses.replace(lf, data=lf.data)


@pytest.mark.parametrize("band_bytes", [1, 200_000, 32 << 20])
def test_banded_similarity_and_mean_micro_image_are_those_of_the_whole_view(hex_scene, band_bytes,
                                                                           monkeypatch):
    lf = api.prepare(hex_scene.raw.copy(), hex_scene.camera)
    assert lf.__dict__["_data"] is None                     # nothing resampled yet
    ref = _whole(light_field(hex_scene.raw, hex_scene.camera))
    monkeypatch.setattr(similarity, "_BAND_BYTES", band_bytes)
    got = similarity.similarity_map(lf)
    want = similarity.similarity_map(ref)
    assert np.isfinite(want).any()
    np.testing.assert_array_equal(got, want)
    assert lf.__dict__["_data"] is None                     # ... and none kept
    # the mean micro-image from the similarity map's pass: not resampled again
    from holo2d import resample
    calls = []
    real = resample.micro_image_samples
    monkeypatch.setattr(resample, "micro_image_samples", lambda *a: calls.append(1) or real(*a))
    np.testing.assert_array_equal(aperture.mean_micro_image(lf), aperture.mean_micro_image(ref))
    assert lf.__dict__["_data"] is None and not calls
    fresh = api.prepare(hex_scene.raw.copy(), hex_scene.camera)   # no pass yet: one of its own
    np.testing.assert_array_equal(aperture.mean_micro_image(fresh), aperture.mean_micro_image(ref))
    assert calls and fresh.__dict__["_data"] is None


def test_bands_cover_the_grid_once_with_their_halo_and_the_data_of_the_whole_view(hex_scene):
    lf = light_field(hex_scene.raw, hex_scene.camera)
    whole = lf.data                                         # read: made and kept from now on
    L = lf.grid_shape[0]
    fresh = light_field(hex_scene.raw, hex_scene.camera)
    bands = list(fresh.data_bands(max_bytes=1, halo=1))
    assert [b[0] for b in bands] == list(range(L)) and [b[1] for b in bands] == list(range(1, L + 1))
    for l0, l1, h0, data in bands:
        assert h0 == max(0, l0 - 1) and h0 + len(data) == min(L, l1 + 1)
        np.testing.assert_array_equal(data, whole[h0:h0 + len(data)])
    assert [b[:3] for b in lf.data_bands()] == [(0, L, 0)]   # made already: one band


def test_the_default_method_leaves_no_4d_view_behind_and_keeps_its_image(hex_scene):
    lf = api.prepare(hex_scene.raw.copy(), hex_scene.camera)
    out = api.render(lf, height=150).image
    assert lf.__dict__["_data"] is None
    ref = api.render(_whole(light_field(hex_scene.raw, hex_scene.camera)), height=150).image
    np.testing.assert_array_equal(out, ref)


def test_an_aligned_grid_is_a_view_of_the_image_from_the_start():
    img = np.arange(36, dtype=np.float32).reshape(6, 6)
    lf = light_field(img, Camera(pitch_x=3))
    assert lf.__dict__["_data"] is not None and np.shares_memory(lf.data, img)
    assert lf.grid_shape == (2, 2) and lf.samples == (3, 3) and lf.channels == 1
