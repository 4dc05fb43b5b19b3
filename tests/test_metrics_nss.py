"""The NSS helpers shared by NIQE and BRISQUE against direct NumPy versions."""
import numpy as np
import pytest

from holo2d.metrics._nss import (_GAM, _nearest_on_grid, _ratio_tables, aggd_fit,
                                 block_moments, mscn)


def test_grid_lookup_is_matlab_min():
    ggd, aggd = _ratio_tables()
    assert np.all(np.diff(ggd) < 0) and np.all(np.diff(aggd) > 0)  # the lookup relies on it
    rng = np.random.default_rng(0)
    for table, inc in ((ggd, False), (aggd, True)):
        v = np.concatenate([rng.uniform(table.min() - 0.1, table.max() + 0.1, 500), table[:5]])
        want = np.array([np.argmin((table - x) ** 2) for x in v])
        np.testing.assert_array_equal(_nearest_on_grid(table, v, inc), want)
    assert _GAM[0] == 0.2 and _GAM[-1] == 10.0 and len(_GAM) == 9801


SHIFTS = [(0, 1), (1, 0), (1, 1), (1, -1), (-1, 1)]


def test_block_moments():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3 * 8, 2 * 8))
    a[:8, :8] = 0  # a flat block
    m = block_moments(a, (8, 8), SHIFTS)
    assert m.shape == (6, 6, 7)
    # blocks in MATLAB blkproc order: down the first block column first
    blocks = [a[r:r + 8, c:c + 8] for c in (0, 8) for r in (0, 8, 16)]
    for s, shift in enumerate([None] + SHIFTS):
        for b, row in zip(blocks, m[s]):
            v = b if shift is None else b * np.roll(b, shift, axis=(0, 1))
            want = [(v < 0).sum(), (v[v < 0] ** 2).sum(), (v > 0).sum(), (v[v > 0] ** 2).sum(),
                    np.abs(v).sum(), (v ** 2).sum(), v.size]
            np.testing.assert_allclose(row, want, rtol=1e-12, atol=1e-12)
        # a set computed alone gives the same bits
        alone = block_moments(a, (8, 8), [] if shift is None else [shift])[-1]
        np.testing.assert_array_equal(alone, m[s])
    alpha, lstd, rstd = aggd_fit(m[1])
    assert alpha[0] == 0.2 and np.isnan(lstd[0]) and np.isnan(rstd[0])  # as MATLAB
    assert np.isfinite(alpha[1:]).all() and np.isfinite(lstd[1:]).all()


@pytest.mark.parametrize("mode", ["nearest", "constant"])
@pytest.mark.parametrize("shape", [(40, 53), (2, 5), (1, 1)])
def test_mscn_is_scipy_correlate1d_to_the_bit(mode, shape):
    from scipy.ndimage import correlate1d

    from holo2d.metrics._matlab import gaussian_1d
    x = np.round(np.random.default_rng(2).uniform(0, 255, shape))
    x[: shape[0] // 2, : shape[1] // 2] = 117.0  # a flat area: rounding residues matter there
    g = gaussian_1d()

    def smooth(v):
        return correlate1d(correlate1d(v, g, axis=0, mode=mode), g, axis=1, mode=mode)

    mu = smooth(x)
    sigma = np.sqrt(np.abs(smooth(x * x) - mu * mu))
    got, got_sigma = mscn(x, mode)
    np.testing.assert_array_equal(got, (x - mu) / (sigma + 1.0))
    np.testing.assert_array_equal(got_sigma, sigma)
