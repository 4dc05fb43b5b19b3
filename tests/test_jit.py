"""The first-run notice of the compiled kernels."""
import logging

import numba

from holo2d import jit


def test_notice_only_when_a_kernel_is_not_cached(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(jit, "_done", {"said": False})

    @numba.njit(cache=True)
    def double(x):  # pragma: no cover - compiled
        return 2 * x

    # a fresh cache folder: nothing compiled yet
    double._cache._cache_file._index_path = str(tmp_path / "missing.nbi")
    assert not jit.is_compiled(double)
    with caplog.at_level(logging.WARNING, logger="holo2d"):
        with jit.first_run([double], "a test kernel"):
            assert double(3) == 6
        with jit.first_run([double], "a test kernel"):   # said once per process
            pass
    notes = [r.getMessage() for r in caplog.records if "first run" in r.getMessage()]
    assert notes == ["first run: compiling a test kernel once (about a minute; later runs "
                     "start at once)"]


def test_no_notice_for_cached_kernels_or_plain_functions(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(jit, "_done", {"said": False})
    present = tmp_path / "present.nbi"
    present.write_text("")

    @numba.njit(cache=True)
    def triple(x):  # pragma: no cover - compiled
        return 3 * x

    triple._cache._cache_file._index_path = str(present)
    with caplog.at_level(logging.WARNING, logger="holo2d"):
        with jit.first_run([triple, len]):
            pass
    assert jit.is_compiled(triple) and jit.is_compiled(len)
    assert not [r for r in caplog.records if "first run" in r.getMessage()]
