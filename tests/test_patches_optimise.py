"""Thesis §4.2.2.3: Gm, LGm and the three branches of Eq. 18 on hand-made matrices."""
import numpy as np
import pytest

from holo2d.patches import optimise_patch_sizes
from holo2d.patches.optimise import global_model, local_maxima, local_statistics

Q = 16


def _theta_peaked(disp):
    """An estimator whose only peak is at each micro-image's disparity."""
    q = np.arange(Q)
    return np.exp(-0.5 * (q[None, None, :] - np.asarray(disp)[..., None]) ** 2)


def _plain_field():
    # 5 x 5 micro-images on two planes, all disparities in a narrow band
    d = np.full((5, 5), 8.0)
    d[:, 3:] = 9.0
    return d


def test_global_model_is_mean_pm_sigma():
    d = np.array([[6.0, 9.0, 13.0], [6.0, 9.0, np.nan]])
    lo, hi = global_model(d)
    f = np.array([6.0, 9.0, 13.0, 6.0, 9.0])
    assert (lo, hi) == pytest.approx((f.mean() - f.std(ddof=1), f.mean() + f.std(ddof=1)))


def test_local_statistics_of_the_8_neighbours():
    rng = np.random.default_rng(0)
    d = rng.integers(4, 14, (4, 5)).astype(float)
    d[2, 1] = np.nan
    mean, sigma = local_statistics(d)
    for l in range(4):
        for k in range(5):
            nb = [d[l + a, k + b] for a in (-1, 0, 1) for b in (-1, 0, 1)
                  if (a, b) != (0, 0) and 0 <= l + a < 4 and 0 <= k + b < 5]
            nb = np.array([v for v in nb if np.isfinite(v)])
            assert mean[l, k] == pytest.approx(nb.mean())
            assert sigma[l, k] == pytest.approx(nb.std(ddof=1) if nb.size > 1 else 0.0)


def test_local_maxima_are_interior():
    t = np.array([0.9, 0.2, 0.5, 0.1, 0.3, 0.3, 0.2, 0.8])
    assert np.flatnonzero(local_maxima(t)).tolist() == [2, 4]


def test_branch1_inside_gm_is_kept():
    d = _plain_field()
    ps, branch = optimise_patch_sizes(_theta_peaked(d), d, return_branch=True)
    lo, hi = global_model(d)
    assert np.all(branch[(d >= lo) & (d <= hi)] == 1)
    np.testing.assert_array_equal(ps, d)


def test_branch2_prefers_a_local_maximum_inside_lgm():
    d = np.where(np.add.outer(np.arange(5), np.arange(5)) % 2 == 0, 6.0, 10.0)
    d[2, 2] = 15.0                                   # an outlier far outside Gm
    theta = _theta_peaked(d)
    theta[2, 2] = 0.0
    theta[2, 2, 15] = 1.0                            # its maximum (not in LGm)
    theta[2, 2, 6:9] = [0.2, 0.6, 0.4]               # a local maximum inside LGm, q = 7
    theta[2, 2, 9:12] = [0.7, 0.8, 0.9]              # higher, on a rising shoulder
    lo, hi = global_model(d)
    lm, ls = local_statistics(d)
    lgm = lambda q: lo <= q <= hi or lm[2, 2] - ls[2, 2] <= q <= lm[2, 2] + ls[2, 2]
    assert lgm(7) and lgm(10) and not lgm(11) and not lgm(15)
    ps, branch = optimise_patch_sizes(theta, d, return_branch=True)
    assert branch[2, 2] == 2
    assert ps[2, 2] == 7.0                           # local maxima first, even if lower
    # without that local maximum the highest q inside LGm wins (the shoulder)
    theta[2, 2, 6:9] = [0.1, 0.2, 0.3]               # rising from 0 to the shoulder
    assert optimise_patch_sizes(theta, d)[2, 2] == 10.0


def test_branch2_then_the_highest_remaining_q():
    d = _plain_field()
    d[2, 1] = 14.0
    theta = np.zeros((5, 5, Q))
    theta[...] = _theta_peaked(d)
    theta[2, 1] = np.linspace(0.0, 1.0, Q)           # no local maximum at all
    ps, branch = optimise_patch_sizes(theta, d, return_branch=True)
    lo, hi = global_model(d)
    lm, ls = local_statistics(d)
    top = np.floor(max(hi, lm[2, 1] + ls[2, 1]))     # highest q inside LGm
    assert branch[2, 1] == 2 and ps[2, 1] == top


def test_branch2_keeps_d_when_the_neighbours_agree():
    """D outside Gm but inside the local interval: Eq. 18's max over LGm is D itself."""
    d = np.full((7, 7), 6.0)
    d[2:5, 2:5] = 13.0                               # a small near object
    theta = _theta_peaked(d)
    lo, hi = global_model(d)
    assert not lo <= 13 <= hi
    ps, branch = optimise_patch_sizes(theta, d, return_branch=True)
    assert np.all(branch[3, 3] == 2) and ps[3, 3] == 13.0


def test_branch3_local_mean_when_no_q_in_lgm():
    d = _plain_field()
    d[2, 1] = 14.0
    theta = _theta_peaked(d)
    theta[2, 1, :] = np.nan
    theta[2, 1, 13:] = [0.2, 0.9, 0.3]               # only q outside LGm are finite
    ps, branch = optimise_patch_sizes(theta, d, return_branch=True)
    lm, _ = local_statistics(d)
    assert branch[2, 1] == 3 and ps[2, 1] == pytest.approx(lm[2, 1])


def test_nan_disparity_takes_the_local_mean():
    d = _plain_field()
    d[0, 0] = np.nan
    theta = _theta_peaked(np.nan_to_num(d))
    theta[0, 0] = np.nan
    ps, branch = optimise_patch_sizes(theta, d, return_branch=True)
    assert branch[0, 0] == 3 and ps[0, 0] == pytest.approx(8.0)


def test_patch_size_at_least_one():
    d = np.zeros((3, 3))
    ps = optimise_patch_sizes(_theta_peaked(d), d)
    assert np.all(ps == 1.0)
