"""Loading the published model data shipped in ``holo2d/metrics/data``."""
from __future__ import annotations

import functools
from importlib import resources

import numpy as np

from holo2d.errors import InputError

PACKAGE = "holo2d.metrics"


def _path(name: str):
    return resources.files(PACKAGE).joinpath("data").joinpath(name)


#: the models fitted on holo2d's synthetic scenes (tools/train_retrained_iqa.py), by name
SYNTHETIC = {"niqe": "niqe_synthetic.npz", "brisque": "brisque_synthetic.model"}


def _open(model, kind: str, default: str):
    """A binary file handle of a shipped model (None / 'synthetic') or a user's file."""
    if model is None:
        return _path(default).open("rb")
    if str(model) == "synthetic":
        return _path(SYNTHETIC[kind]).open("rb")
    try:
        return open(model, "rb")
    except OSError as exc:
        raise InputError(f"cannot read the {kind.upper()} model '{model}': "
                         f"{exc.strerror or exc}; give a model file or 'synthetic'") from None


def niqe_pristine(model=None):
    """``(mu (36,), cov (36, 36))``: the LIVE NIQE release's, or ``model``'s (npz)."""
    return _niqe_pristine(None if model is None else str(model))


@functools.lru_cache(maxsize=8)
def _niqe_pristine(model):
    try:
        with _open(model, "niqe", "niqe_pris_params.npz") as fh:
            with np.load(fh, allow_pickle=False) as d:
                mu = np.array(d["mu_pris_param"], dtype=np.float64).reshape(-1)
                cov = np.array(d["cov_pris_param"], dtype=np.float64)
    except (ValueError, KeyError, OSError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"'{model}' is not a NIQE model (an .npz with mu_pris_param and "
                         "cov_pris_param, as holo2d metrics --train-niqe writes)") from None
    if mu.shape != (36,) or cov.shape != (36, 36) or not (np.isfinite(mu).all()
                                                          and np.isfinite(cov).all()):
        raise InputError(f"NIQE model '{model}' has the wrong shape or non-finite values; "
                         "it needs 36 means and a 36x36 covariance")
    mu.setflags(write=False)
    cov.setflags(write=False)
    return mu, cov


def brisque_svr(model=None):
    """The LIVE BRISQUE epsilon-SVR (``allmodel``, libsvm text format), or ``model``'s.

    Returns
    -------
    dict
        ``gamma`` (RBF), ``rho``, ``coef`` (n_sv,), ``sv`` (n_sv, 36).
    """
    return _brisque_svr(None if model is None else str(model))


def _read_text(model, kind, default):
    with _open(model, kind, default) as fh:
        try:
            return fh.read().decode("ascii")
        except UnicodeDecodeError:
            raise InputError(f"'{model}' is not a libsvm model file (text)") from None


@functools.lru_cache(maxsize=8)
def _brisque_svr(model):
    text = _read_text(model, "brisque", "brisque_allmodel")
    try:
        return _parse_svr(text)
    except (ValueError, KeyError, IndexError, RuntimeError):
        if model is None:
            raise RuntimeError("holo2d/metrics/data/brisque_allmodel is damaged; "
                               "reinstall holo2d or run tools/fetch_iqa_models.py") from None
        raise InputError(f"'{model}' is not a libsvm epsilon-SVR model with an RBF kernel "
                         "and 36 features") from None


def _parse_svr(text):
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
        raise RuntimeError("not an epsilon-SVR model with an RBF kernel")
    for a in (coef, sv):
        a.setflags(write=False)
    return {"gamma": float(info["gamma"]), "rho": float(info["rho"]), "coef": coef, "sv": sv}


def brisque_range(model=None):
    """The ``allrange`` scaling of the LIVE BRISQUE release (libsvm ``svm-scale``).

    With ``model``, the scaling written beside it (``<model>.range``).

    Returns
    -------
    lower, upper : float
        Target range of the scaled features ([-1, 1]).
    fmin, fmax : (36,) float64 arrays
        Feature minima and maxima of the training set.
    """
    return _brisque_range(None if model is None else str(model))


@functools.lru_cache(maxsize=8)
def _brisque_range(model):
    if model is None:
        text = _path("brisque_allrange").read_text(encoding="ascii")
    elif model == "synthetic":
        text = _path(SYNTHETIC["brisque"] + ".range").read_text(encoding="ascii")
    else:
        text = _read_text(model + ".range", "brisque", "brisque_allrange")
    lines = [ln.split() for ln in text.splitlines() if ln.strip()]
    if not lines or lines[0] != ["x"]:
        if model is None:
            raise RuntimeError("holo2d/metrics/data/brisque_allrange is damaged; "
                               "reinstall holo2d or run tools/fetch_iqa_models.py")
        raise InputError(f"'{model}.range' is not an svm-scale range file (first line 'x')")
    try:
        lower, upper = float(lines[1][0]), float(lines[1][1])
        fmin = np.zeros(36)
        fmax = np.zeros(36)
        seen = set()
        for row in lines[2:]:
            i = int(row[0]) - 1
            fmin[i], fmax[i] = float(row[1]), float(row[2])
            seen.add(i)
        if seen != set(range(36)):
            raise ValueError
    except (ValueError, IndexError):
        if model is None:
            raise RuntimeError("holo2d/metrics/data/brisque_allrange is damaged; "
                               "reinstall holo2d or run tools/fetch_iqa_models.py") from None
        raise InputError(f"'{model}.range' does not give the range of all 36 BRISQUE "
                         "features (svm-scale format: x, lower upper, index min max)") from None
    return lower, upper, fmin, fmax
