"""``holo2d view``: explore a holoscopic image in the browser.

The raw is calibrated and analysed once (:class:`Viewer`), kept in memory,
and every control of the page (method, focus, point of view, depth of field,
overlays, stereo) re-renders from there; each view comes with the
``holo2d extract`` command line that writes the same pixels.  The web app
(:func:`create_app`, FastAPI + uvicorn like :mod:`holo2d.acr`) listens on
127.0.0.1 only.
"""
from holo2d.view.state import METHODS, ViewParams, Viewer

__all__ = ["Viewer", "ViewParams", "METHODS", "create_app"]


def __getattr__(name):  # the web framework, loaded on use
    if name == "create_app":
        from holo2d.view.app import create_app
        return create_app
    raise AttributeError(f"module 'holo2d.view' has no attribute {name!r}")
