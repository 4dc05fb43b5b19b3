"""The viewer's web app (FastAPI): the page, its rendered views and the command line.

``GET /`` the page; ``GET /api/info`` the raw's state (``ready`` once analysed);
``GET /api/view`` a view at ``height`` rows (JPEG for the screen, ``format=png``
for the download, the pixels ``holo2d extract`` writes; the header
``X-Render-Ms`` says how long the server took); ``GET /api/command`` that
command line; ``GET /api/depth`` the patch size under a point; ``GET /healthz``.
"""
from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import numpy as np

from holo2d.errors import InputError

__all__ = ["create_app", "Loader"]

STATIC = Path(__file__).parent / "static"


def _encode(image: np.ndarray, fmt: str) -> bytes:
    from PIL import Image

    from holo2d.io import quantise

    q = quantise(image, 8).astype(np.uint8)
    buf = io.BytesIO()
    if fmt == "png":
        Image.fromarray(q).save(buf, format="PNG", compress_level=1)
    else:
        Image.fromarray(q).save(buf, format="JPEG", quality=92)
    return buf.getvalue()


class Loader:
    """Builds the :class:`~holo2d.view.state.Viewer` in a thread; the page polls it.

    :meth:`start` it early (the command line does, before the web framework
    loads): the raw is read and analysed meanwhile.
    """

    def __init__(self, make):
        self.viewer = None
        self.error = None
        self.done = threading.Event()

        def run():
            try:
                self.viewer = make()
            except InputError as exc:
                self.error = str(exc)
            except Exception as exc:  # noqa: BLE001 - shown on the page and the terminal
                self.error = f"{type(exc).__name__}: {exc}"
            finally:
                self.done.set()

        self.thread = threading.Thread(target=run, name="holo2d-view-load", daemon=True)

    def start(self) -> "Loader":
        if not self.thread.is_alive() and not self.done.is_set():
            self.thread.start()
        return self


def create_app(make_viewer, start: bool = True):
    """The app for the viewer that ``make_viewer()`` builds (in a background thread).

    ``make_viewer`` may also be a :class:`Loader`, started or not.
    """
    from fastapi import FastAPI, HTTPException, Query
    from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response

    from holo2d.view.state import ViewParams

    app = FastAPI(docs_url=None, redoc_url=None, openapi_url=None)
    loader = make_viewer if isinstance(make_viewer, Loader) else Loader(make_viewer)
    app.state.loader = loader
    if start:
        loader.start()

    def viewer():
        if loader.error:
            raise HTTPException(500, loader.error)
        if loader.viewer is None:
            raise HTTPException(503, "still analysing the raw")
        return loader.viewer

    def params(method, focus, pov_x, pov_y, aperture, stereo, baseline, height=None):
        return ViewParams(method, focus, pov_x, pov_y, aperture, stereo, baseline, height)

    common = dict(method=Query("default"), focus=Query(None), pov_x=Query(0.0),
                  pov_y=Query(0.0), aperture=Query(0.0), stereo=Query("none"),
                  baseline=Query(4.0), height=Query(None))

    @app.get("/")
    def page():
        return FileResponse(STATIC / "index.html", media_type="text/html")

    @app.get("/static/{name}")
    def static(name: str):
        path = STATIC / name
        if name not in {p.name for p in STATIC.iterdir()}:
            raise HTTPException(404)
        return FileResponse(path)

    @app.get("/healthz")
    def healthz():
        return {"ok": True}

    @app.get("/api/info")
    def info():
        if loader.error:
            return JSONResponse({"ready": False, "error": loader.error}, status_code=500)
        if loader.viewer is None:
            return {"ready": False}
        return {"ready": True, **loader.viewer.info()}

    def _guard(fn):
        try:
            return fn()
        except InputError as exc:
            raise HTTPException(400, str(exc)) from None

    @app.get("/api/view")
    def view(method: str = common["method"], focus: float | None = common["focus"],
             pov_x: float = common["pov_x"], pov_y: float = common["pov_y"],
             aperture: float = common["aperture"], stereo: str = common["stereo"],
             baseline: float = common["baseline"], height: int | None = common["height"],
             overlay: str = Query("none"), format: str = Query("jpeg")):
        t0 = time.perf_counter()
        v = viewer()
        p = params(method, focus, pov_x, pov_y, aperture, stereo, baseline, height)
        if overlay == "patch-map":
            image = _guard(lambda: v.patch_map_view(p))
        elif overlay == "grid":
            image = v.raw_preview
        elif overlay == "none":
            image = _guard(lambda: v.render(p))
        else:
            raise HTTPException(400, f"overlay must be none, patch-map or grid, got '{overlay}'")
        fmt = "png" if format == "png" else "jpeg"
        body = _encode(image, fmt)
        headers = {"Cache-Control": "no-store",
                   "X-Render-Ms": f"{1e3 * (time.perf_counter() - t0):.1f}"}
        if fmt == "png":
            headers["Content-Disposition"] = 'attachment; filename="view.png"'
        return Response(body, media_type=f"image/{fmt}", headers=headers)

    @app.get("/api/command", response_class=PlainTextResponse)
    def command(method: str = common["method"], focus: float | None = common["focus"],
                pov_x: float = common["pov_x"], pov_y: float = common["pov_y"],
                aperture: float = common["aperture"], stereo: str = common["stereo"],
                baseline: float = common["baseline"], height: int | None = common["height"]):
        v = viewer()
        p = params(method, focus, pov_x, pov_y, aperture, stereo, baseline, height)
        return _guard(lambda: v.command(p)) + "\n"

    @app.get("/api/depth")
    def depth(x: float, y: float, pov_x: float = 0.0, pov_y: float = 0.0,
              method: str = "default", height: int | None = None):
        v = viewer()
        p = ViewParams(method=method, pov_x=pov_x, pov_y=pov_y, height=height)
        return {"focus": _guard(lambda: v.depth_at(p, x, y))}

    return app
