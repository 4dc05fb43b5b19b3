"""Loading the published model data shipped in ``holo2d/metrics/data``."""
from __future__ import annotations

import functools
from importlib import resources

import numpy as np

PACKAGE = "holo2d.metrics"


def _path(name: str):
    return resources.files(PACKAGE).joinpath("data").joinpath(name)


@functools.lru_cache(maxsize=1)
def niqe_pristine():
    """``(mu_prisparam (36,), cov_prisparam (36, 36))`` of the LIVE NIQE release."""
    with _path("niqe_pris_params.npz").open("rb") as fh:
        with np.load(fh) as d:
            mu = np.array(d["mu_pris_param"], dtype=np.float64).reshape(-1)
            cov = np.array(d["cov_pris_param"], dtype=np.float64)
    mu.setflags(write=False)
    cov.setflags(write=False)
    return mu, cov


@functools.lru_cache(maxsize=1)
def brisque_svr():
    """The LIVE BRISQUE epsilon-SVR (``allmodel``, libsvm text format).

    Returns
    -------
    dict
        ``gamma`` (RBF), ``rho``, ``coef`` (n_sv,), ``sv`` (n_sv, 36).
    """
    text = _path("brisque_allmodel").read_text(encoding="ascii")
    header, _, body = text.partition("\nSV\n")
    info = {}
    for line in header.splitlines():
        key, _, value = line.partition(" ")
        info[key] = value.strip()
    rows = [line.split() for line in body.splitlines() if line.strip()]
    n_features = 36
    coef = np.empty(len(rows))
    sv = np.zeros((len(rows), n_features))
    for i, row in enumerate(rows):
        coef[i] = float(row[0])
        for item in row[1:]:
            idx, _, val = item.partition(":")
            sv[i, int(idx) - 1] = float(val)
    if info.get("svm_type") != "epsilon_svr" or info.get("kernel_type") != "rbf" \
            or int(info["total_sv"]) != len(rows):
        raise RuntimeError("holo2d/metrics/data/brisque_allmodel is damaged; "
                           "reinstall holo2d or run tools/fetch_iqa_models.py")
    for a in (coef, sv):
        a.setflags(write=False)
    return {"gamma": float(info["gamma"]), "rho": float(info["rho"]), "coef": coef, "sv": sv}


@functools.lru_cache(maxsize=1)
def brisque_range():
    """The ``allrange`` scaling of the LIVE BRISQUE release (libsvm ``svm-scale``).

    Returns
    -------
    lower, upper : float
        Target range of the scaled features ([-1, 1]).
    fmin, fmax : (36,) float64 arrays
        Feature minima and maxima of the training set.
    """
    lines = [ln.split() for ln in _path("brisque_allrange").read_text(encoding="ascii").splitlines()
             if ln.strip()]
    if lines[0] != ["x"]:
        raise RuntimeError("holo2d/metrics/data/brisque_allrange is damaged; "
                           "reinstall holo2d or run tools/fetch_iqa_models.py")
    lower, upper = float(lines[1][0]), float(lines[1][1])
    fmin = np.zeros(36)
    fmax = np.zeros(36)
    for row in lines[2:]:
        i = int(row[0]) - 1
        fmin[i], fmax[i] = float(row[1]), float(row[2])
    return lower, upper, fmin, fmax
