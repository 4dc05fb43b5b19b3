"""Thesis §4.2.2.2: the estimator theta (Eq. 16) and the disparity Disp (Eq. 17)."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from holo2d.patches import disparity, estimator, inconsistent_series

nan = np.nan


def test_inconsistent_cases():
    series = np.array([
        [0.1, 0.4, 0.8, 0.3, 0.2],      # a peak inside: consistent
        [0.9, 0.4, 0.8, 0.3, 0.2],      # maximum at the start: "starts decreasing"
        [0.1, 0.4, 0.5, 0.6, 0.7],      # maximum at the end: "ends increasing"
        [0.1, 0.4, 0.5, 0.9, nan],      # ... its last *valid* q
        [nan, 0.9, 0.4, 0.6, 0.2],      # ... its first valid q
        [0.2, 0.1, 0.5, 0.1, 0.3],      # starts and ends the wrong way, but peaks inside
        [0.5, 0.9, nan, nan, nan],      # fewer than 3 valid values
        [nan, nan, nan, nan, nan],
    ])
    assert inconsistent_series(series).tolist() == [False, True, True, True, True, False, True, True]


def test_estimator_is_the_mean_over_lookups_eq16():
    sim = np.array([[0.1, 0.6, 0.2, 0.0],
                    [0.3, 0.8, 0.1, 0.2],
                    [0.2, 0.4, 0.6, 0.1]])[None, None]
    np.testing.assert_allclose(estimator(sim)[0, 0], sim[0, 0].mean(axis=0))
    np.testing.assert_allclose(estimator(sim, drop_inconsistent=False)[0, 0], sim[0, 0].mean(axis=0))


def test_estimator_drops_inconsistent_series():
    good = [0.1, 0.6, 0.2, 0.0]
    sim = np.array([good, [0.1, 0.5, 0.3, 0.1], [0.9, 0.1, 0.0, 0.0]])[None, None]
    np.testing.assert_allclose(estimator(sim)[0, 0], [0.1, 0.55, 0.25, 0.05])
    np.testing.assert_allclose(estimator(sim, drop_inconsistent=False)[0, 0],
                               sim[0, 0].mean(axis=0))


def test_estimator_mean_over_valid_lookups_only():
    sim = np.array([[0.1, 0.6, 0.2, nan],
                    [0.3, 0.8, 0.1, 0.2],
                    [nan] * 4])[None, None]                 # a missing border neighbour
    np.testing.assert_allclose(estimator(sim)[0, 0], [0.2, 0.7, 0.15, 0.2])


def test_estimator_fallback_and_nan():
    only_bad = np.array([[0.9, 0.5, 0.1], [0.1, 0.5, 0.9]])[None, None]
    np.testing.assert_allclose(estimator(only_bad)[0, 0], [0.5, 0.5, 0.5])
    none = np.full((1, 1, 2, 3), nan)
    assert np.isnan(estimator(none)).all()
    assert np.isnan(disparity(estimator(none))).all()


def test_disparity_is_the_argmax_eq17():
    theta = np.array([[[0.1, 0.3, 0.9, 0.2], [0.5, 0.1, 0.0, 0.7]],
                      [[nan, 0.2, 0.4, nan], [0.3, 0.3, 0.1, 0.0]]])
    np.testing.assert_array_equal(disparity(theta), [[2, 3], [2, 0]])   # ties: first q


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, (2, 3, 5, 9), elements=st.floats(-1, 1)))
def test_estimator_and_disparity_properties(sim):
    theta = estimator(sim, drop_inconsistent=False)
    np.testing.assert_allclose(theta, sim.mean(axis=2), atol=1e-12)
    d = disparity(theta)
    np.testing.assert_array_equal(d, theta.argmax(axis=-1))
    kept = estimator(sim)
    assert np.all(kept <= sim.max(axis=2) + 1e-12) and np.all(kept >= sim.min(axis=2) - 1e-12)
