"""The method registry: name -> a short composition of the shared stages.

A method is called as ``func(lf, pov=(x, y), out_height=h, **params)`` and
returns the 2D image; a method registered with ``has_patch_map=True`` also
accepts ``return_intermediates=True`` and then returns an object with
``.image`` and ``.patch_map`` (its depth output).  Each later method module
adds itself with :func:`register`; the command line and :func:`holo2d.extract`
find it here without being touched.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

from holo2d.errors import InputError

__all__ = ["Method", "register", "get", "names", "REGISTRY", "DEFAULT"]

#: the method `holo2d extract`, :func:`holo2d.extract`, video and the study use when none
#: is named (SPEC §5: the all-in-focus method that improves on the thesis's DAPBe)
DEFAULT = "rpbe"


@dataclass(frozen=True)
class Method:
    """A registered extraction method (SPEC §5)."""

    name: str
    func: Callable
    takes_patch: bool = False
    has_patch_map: bool = False
    description: str = ""
    #: two images may render at once in one process (threads): its kernels are the compiled
    #: core's, or numba kernels without ``parallel=True`` (numba's fallback threading layer,
    #: where neither OpenMP nor TBB is there, aborts on two parallel launches at once)
    concurrent: bool = True


REGISTRY: dict[str, Method] = {}

#: modules that register methods when imported (in SPEC §5 order)
_METHOD_MODULES = ("holo2d.render.texture", "holo2d.render.dapbe", "holo2d.render.depth",
                   "holo2d.render.rpbe", "holo2d.render.superres", "holo2d.render.plenoptic1")
_loaded = False
#: the module that registers each method, so that :func:`get` imports only that one
#: (tests/test_rpbe.py checks this table against the registry)
MODULE_OF = {"ave": "holo2d.render.texture", "vsbe": "holo2d.render.texture",
             "sspe": "holo2d.render.texture", "sspbe": "holo2d.render.texture",
             "dapbe": "holo2d.render.dapbe", "dme": "holo2d.render.depth",
             "dbe": "holo2d.render.depth", "rpbe": "holo2d.render.rpbe",
             "superres": "holo2d.render.superres",
             "refocus": "holo2d.render.plenoptic1"}


def register(name: str, *, takes_patch: bool = False, has_patch_map: bool = False,
             description: str = "", concurrent: bool = True):
    """Decorator: register ``func`` as extraction method ``name``."""
    def deco(func):
        REGISTRY[name] = Method(name, func, takes_patch, has_patch_map,
                                description or (func.__doc__ or "").strip().splitlines()[0],
                                concurrent)
        return func
    return deco


def _load():
    global _loaded
    if _loaded:
        return
    for mod in _METHOD_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
    _loaded = True


def names() -> list[str]:
    """Names of the registered methods."""
    _load()
    return list(REGISTRY)


def get(name: str) -> Method:
    """The method registered as ``name``; InputError if there is none.

    Imports only the module of ``name`` (:data:`MODULE_OF`), not every method's.
    """
    if name not in REGISTRY and name in MODULE_OF:
        importlib.import_module(MODULE_OF[name])
    if name not in REGISTRY:
        _load()
    try:
        return REGISTRY[name]
    except KeyError:
        raise InputError(f"unknown method '{name}'; choose one of {', '.join(REGISTRY)}") from None
