"""The compiled core of the patch-size stage (holo2d.patches._similarity, _disparity).

The Cython kernels against independent references: the plain-NumPy
similarity map (tests/_reference.py) on the grids and chunkings the OpenMP
loop meets, pure-Python loops for the inconsistent test (§4.2.2.1) and the
Eq. 16 mean, the same bytes for any thread count, and no numba on import.
"""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from _reference import similarity_map_reference
from holo2d.camera import Camera, light_field
from holo2d.patches import estimator, inconsistent_series, similarity_map


def _rng(seed=0):
    return np.random.default_rng(seed)


def _textured(shape, seed, flat_rows=0):
    img = _rng(seed).random(shape).astype(np.float32)
    img[:flat_rows] = 0.4                     # flat templates: all-NaN series
    return img


# ------------------------------------------------------------ Eq. 9-12, compiled
@pytest.mark.parametrize("cam, shape, sizes", [
    (Camera(pitch_x=12), (12 * 18, 12 * 17), (3, 5)),                # 306 > 256 chunks: uneven
    (Camera(pitch_x=12, grid="hex"), (200, 230), (3, 5)),             # hex, gray, many chunks
    (Camera(pitch_x=30.5, rotation=3.0, inverted=True), (160, 170, 3), None),
    (Camera(pitch_x=40), (80, 80), None),                             # 2 x 2: all border
], ids=["square-306", "hex-gray", "rotated-rgb", "border"])
def test_similarity_map_matches_reference(cam, shape, sizes):
    lf = light_field(_textured(shape, 3, flat_rows=shape[0] // 6), cam)
    a = similarity_map(lf, template_sizes=sizes)
    b = similarity_map_reference(lf, template_sizes=sizes)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a, b, atol=2e-5, equal_nan=True)
    if lf.grid_shape == (2, 2):                                      # up, left of (0, 0) missing
        n_s = a.shape[2] // 4
        assert np.isnan(a[0, 0, :n_s]).all() and np.isnan(a[0, 0, 2 * n_s:3 * n_s]).all()
        assert not np.isnan(a[0, 0, n_s:2 * n_s]).all()


_THREADS_SCRIPT = """
import hashlib, numpy as np
from holo2d.camera import Camera, light_field
from holo2d.patches import similarity_map
rng = np.random.default_rng(11)
for cam, shape in [(Camera(pitch_x=23.7, grid="hex", rotation=1.5), (300, 330, 3)),
                   (Camera(pitch_x=20), (260, 300))]:
    lf = light_field(rng.random(shape).astype(np.float32), cam)
    print(hashlib.sha256(similarity_map(lf, pov=(1.5, -2.0)).tobytes()).hexdigest())
    print(hashlib.sha256(np.ascontiguousarray(lf.data).tobytes()).hexdigest())  # the 4D view
    from holo2d.aperture import mean_micro_image
    print(hashlib.sha256(mean_micro_image(lf).tobytes()).hexdigest())  # its row sums
"""


def _hashes(threads):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    res = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], env=env, capture_output=True,
                         text=True, check=True)
    return res.stdout.split()


def test_similarity_map_same_bytes_for_any_thread_count():
    """Each micro-image writes only its own out[l, k] (and its own 4D-view samples): 1 and 3
    threads give the same bytes; so do the mean micro-image's row sums."""
    one, three = _hashes(1), _hashes(3)
    assert len(one) == 6 and one == three



_COUNT_SCRIPT = """
import os, numpy as np
from holo2d import threads
from holo2d.aperture import mean_micro_image
from holo2d.camera import Camera, light_field
from holo2d.patches import similarity_map
def count():
    return len(os.listdir("/proc/self/task"))
img = np.random.default_rng(2).random((200, 220, 3)).astype(np.float32)
before = count()
threads.set_num_threads(1)
lf = light_field(img, Camera(pitch_x=19.5, rotation=2.0))   # resampled 4D view
similarity_map(lf), mean_micro_image(lf)
one = count()
threads.set_num_threads(2)
similarity_map(lf)
print(before, one, count())
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads in /proc")
def test_kernels_take_the_thread_count_of_holo2d_threads():
    """The similarity, the resampled 4D view and the mean micro-image's row sums run on
    holo2d.threads' count (a batch worker's ``limited(1)``), not OpenMP's default: on one,
    no OpenMP worker thread is started; on two, one is."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "HOLO2D_NUM_THREADS")}
    env["OPENBLAS_NUM_THREADS"] = "1"
    res = subprocess.run([sys.executable, "-c", _COUNT_SCRIPT], env=env, capture_output=True,
                         text=True, check=True)
    before, one, two = (int(v) for v in res.stdout.split())
    assert one == before and two == before + 1


# ------------------------------------------------------- §4.2.2.1 / Eq. 16, compiled
def _inconsistent_loop(series):
    vals = [(q, float(v)) for q, v in enumerate(series) if not math.isnan(v)]
    if len(vals) < 3:
        return True
    peak = max(vals, key=lambda qv: (qv[1], -qv[0]))[0]       # first maximum
    return peak == vals[0][0] or peak == vals[-1][0]


def _mean_loop(series, keep):
    total, count = 0.0, 0
    for v, k in zip(series, keep):
        if k and not math.isnan(v):
            total += float(v)
            count += 1
    return total / count if count else math.nan


def _random_sim(dtype, seed=4, shape=(3, 5, 6, 9)):
    rng = _rng(seed)
    sim = rng.uniform(-1, 1, shape)
    sim[rng.random(sim.shape) < 0.3] = np.nan
    sim[0, 0] = np.nan                                          # no valid series at all
    sim[0, 1, :, 1] = 0.25                                      # ties
    return sim.astype(dtype)


@pytest.mark.parametrize("dtype, shape", [(np.float32, (3, 5, 6, 9)), (np.float64, (3, 5, 6, 9)),
                                          (np.float16, (3, 5, 6, 9)), (">f4", (3, 5, 6, 9)),
                                          (np.float32, (2, 2, 70, 90))])   # big micro-images
def test_disparity_kernels_against_loops(dtype, shape):
    sim = _random_sim(dtype, shape=shape)
    flat = sim.reshape(-1, sim.shape[-2], sim.shape[-1])
    bad = inconsistent_series(sim)
    assert bad.dtype == bool and bad.shape == sim.shape[:-1]
    want = [[_inconsistent_loop(s) for s in m] for m in flat]
    np.testing.assert_array_equal(bad.reshape(flat.shape[:2]), want)
    for drop in (True, False):
        theta = estimator(sim, drop_inconsistent=drop).reshape(flat.shape[0], -1)
        for n, m in enumerate(flat):
            keep = [True] * len(m)
            if drop:
                keep = [not b for b in want[n]]
                if not any(keep):                               # fall back to all valid series
                    keep = [True] * len(m)
            ref = [_mean_loop(m[:, q], keep) for q in range(m.shape[1])]
            np.testing.assert_array_equal(theta[n], ref)        # same sums, same order: exact


# ------------------------------------------------------------------ the default path's imports
def test_patch_stage_imports_no_numba():
    code = ("import sys, numpy as np, holo2d.patches.similarity, holo2d.patches.disparity\n"
            "from holo2d.camera import Camera, light_field\n"
            "from holo2d.patches import patch_sizes\n"
            "patch_sizes(light_field(np.random.default_rng(0).random((90, 90), np.float32),"
            " Camera(pitch_x=30)))\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite')))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"
