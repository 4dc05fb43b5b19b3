"""The viewer's web app (Starlette, served by uvicorn): the page, its rendered views and the command line.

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
                warm = getattr(self.viewer, "warm", None)
                if warm is not None:
                    threading.Thread(target=warm, name="holo2d-view-warm", daemon=True).start()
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


class _BadQuery(Exception):
    pass


def _query(request, name: str, kind, default):
    """Query parameter ``name`` as ``kind`` (``default`` when absent); one clear line if not."""
    raw = request.query_params.get(name)
    if raw is None or raw == "":
        return default
    if kind is str:
        return raw
    try:
        if kind is bool:
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError(raw)
            return raw.lower() in ("true", "1")
        return kind(raw)
    except ValueError:
        what = {float: "a number", int: "a whole number", bool: "true or false"}[kind]
        raise _BadQuery(f"{name} must be {what}, got '{raw}'") from None


def create_app(make_viewer, start: bool = True):
    """The app for the viewer that ``make_viewer()`` builds (in a background thread).

    ``make_viewer`` may also be a :class:`Loader`, started or not.  The app is
    Starlette's (FastAPI's own core, served by uvicorn as the ACR app is): a
    few GET routes need no more, and it loads in a fifth of FastAPI's time,
    which the first view waits for.
    """
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
    from starlette.routing import Route

    from holo2d.view.state import ViewParams

    loader = make_viewer if isinstance(make_viewer, Loader) else Loader(make_viewer)
    if start:
        loader.start()

    class _Fail(Exception):
        def __init__(self, status, detail):
            self.status, self.detail = status, detail

    def viewer():
        if loader.error:
            raise _Fail(500, loader.error)
        if loader.viewer is None:
            raise _Fail(503, "still analysing the raw")
        return loader.viewer

    def params(request, with_height=True):
        q = lambda name, kind, default: _query(request, name, kind, default)  # noqa: E731
        return ViewParams(q("method", str, "default"), q("focus", float, None),
                          q("pov_x", float, 0.0), q("pov_y", float, 0.0),
                          q("aperture", float, 0.0), q("stereo", str, "none"),
                          q("baseline", float, 4.0),
                          q("height", int, None) if with_height else None)

    def endpoint(fn):
        """A route: InputError and bad queries are 400, the analysis' state 500/503."""
        def run(request):
            try:
                return fn(request)
            except (InputError, _BadQuery) as exc:
                return JSONResponse({"detail": str(exc)}, status_code=400)
            except _Fail as exc:
                return JSONResponse({"detail": exc.detail}, status_code=exc.status)
        return run

    def page(request):
        return FileResponse(STATIC / "index.html", media_type="text/html")

    def static(request):
        name = request.path_params["name"]
        if name not in {p.name for p in STATIC.iterdir()}:
            return PlainTextResponse("not found", status_code=404)
        return FileResponse(STATIC / name)

    def healthz(request):
        return JSONResponse({"ok": True})

    def info(request):
        if loader.error:
            return JSONResponse({"ready": False, "error": loader.error}, status_code=500)
        if loader.viewer is None:
            return JSONResponse({"ready": False})
        return JSONResponse({"ready": True, **loader.viewer.info()})

    def view(request):
        t0 = time.perf_counter()
        v = viewer()
        p = params(request)
        overlay = _query(request, "overlay", str, "none")
        fmt = "png" if _query(request, "format", str, "jpeg") == "png" else "jpeg"
        if overlay == "patch-map":
            image = v.patch_map_view(p)
        elif overlay == "grid":
            image = v.raw_preview
        elif overlay == "none":
            image = v.render(p)
        else:
            raise InputError(f"overlay must be none, patch-map or grid, got '{overlay}'")
        body = _encode(image, fmt)
        headers = {"Cache-Control": "no-store",
                   "X-Render-Ms": f"{1e3 * (time.perf_counter() - t0):.1f}"}
        if fmt == "png":
            headers["Content-Disposition"] = 'attachment; filename="view.png"'
        return Response(body, media_type=f"image/{fmt}", headers=headers)

    def command(request):
        v = viewer()
        return PlainTextResponse(v.command(params(request)) + "\n")

    def depth(request):
        v = viewer()
        x, y = _query(request, "x", float, None), _query(request, "y", float, None)
        if x is None or y is None:
            raise InputError("depth needs x and y, the point's fractions of the width and height")
        p = ViewParams(method=_query(request, "method", str, "default"),
                       pov_x=_query(request, "pov_x", float, 0.0),
                       pov_y=_query(request, "pov_y", float, 0.0),
                       height=_query(request, "height", int, None))
        return JSONResponse({"focus": v.depth_at(p, x, y)})

    routes = [Route("/", page), Route("/static/{name}", static), Route("/healthz", healthz),
              Route("/api/info", info), Route("/api/view", endpoint(view)),
              Route("/api/command", endpoint(command)), Route("/api/depth", endpoint(depth))]
    app = Starlette(routes=routes)
    app.state.loader = loader
    return app
