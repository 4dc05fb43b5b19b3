"""The test images of the metrics' reference table (scikit-image 0.26 sample images)."""
import functools

import numpy as np
from scipy.ndimage import gaussian_filter
from skimage import color, data

#: image -> (NIQE, BRISQUE, AQI), computed with established implementations (docs/metrics.md)
REFERENCE = {
    "camera": (3.0964, -7.3090, 0.003531),
    "camera blur": (8.0371, 60.0529, 0.000975),
    "camera noise": (10.6940, 59.9341, 0.002165),
    "astronaut": (3.0808, 2.7203, 0.005807),
    "astronaut blur": (7.2374, 60.8836, 0.002755),
    "astronaut noise": (10.2091, 55.8648, 0.002796),
    "coffee": (4.0760, 29.2743, 0.002606),
    "coffee blur": (8.0825, 68.4362, 0.000750),
    "coffee noise": (12.9960, 59.8250, 0.001650),
    "chelsea": (2.6060, 1.5138, 0.001010),
    "chelsea blur": (8.4147, 64.1413, 0.000374),
    "chelsea noise": (11.7653, 56.0420, 0.000667),
    "rocket": (6.8923, 8.5942, 0.004171),
    "rocket blur": (9.8228, 73.5941, 0.000332),
    "rocket noise": (13.1301, 64.7227, 0.002062),
}


@functools.lru_cache(maxsize=None)
def reference_image(name: str) -> np.ndarray:
    """Gray uint8 test image as the reference table defines it (read-only)."""
    base, _, kind = name.partition(" ")
    x = getattr(data, base)()
    g = x if x.ndim == 2 else np.round(color.rgb2gray(x) * 255).astype(np.uint8)
    if kind == "blur":
        b = gaussian_filter(g.astype(np.float64), 2.0, mode="reflect", truncate=4.0)
        g = np.clip(np.round(b), 0, 255).astype(np.uint8)
    elif kind == "noise":
        n = g + np.random.default_rng(0).normal(0, 20, g.shape)
        g = np.clip(np.round(n), 0, 255).astype(np.uint8)
    g.setflags(write=False)
    return g
