"""holo2d.medians.nanmedian against np.nanmedian: the same values, bit for bit."""
import subprocess
import sys
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from holo2d.medians import nanmedian

arrays = hnp.arrays(st.sampled_from([np.float32, np.float64]),
                    hnp.array_shapes(min_dims=1, max_dims=3, max_side=6),
                    elements=st.one_of(st.floats(-10, 10, width=32), st.just(np.nan),
                                       st.sampled_from([0.5, 1.0, 2.5])))


@settings(max_examples=300, deadline=None)
@given(a=arrays, data=st.data())
def test_nanmedian_is_numpys_to_the_bit(a, data):
    axis = data.draw(st.sampled_from([None, *range(a.ndim), tuple(range(a.ndim))]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # numpy warns on all-NaN slices
        want = np.nanmedian(a, axis=axis)
    got = nanmedian(a, axis=axis)
    assert np.shape(got) == np.shape(want) and np.asarray(got).dtype == np.asarray(want).dtype
    np.testing.assert_array_equal(got, want)


def test_it_does_not_import_numpy_ma():
    code = ("import sys, numpy as np; from holo2d.medians import nanmedian; "
            "nanmedian(np.random.rand(4, 5, 3, 3), axis=(-2, -1)); print('numpy.ma' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True,
                          text=True).stdout.strip() == "False"
