"""DAPBe's old import path, kept: the method lives in :mod:`holo2d.render.dapbe`.

``import holo2d.dapbe as m`` gives this module (not the function), and
``from holo2d.dapbe import dapbe`` keeps working.
"""
from holo2d.render.dapbe import DapbeResult, dapbe

__all__ = ["dapbe", "DapbeResult"]
