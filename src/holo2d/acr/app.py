"""The ACR web app (FastAPI): operator pages behind a password, subject pages.

``create_app(db_url, password=..., data_dir=...)`` returns the ASGI app that
``holo2d acr serve`` runs with uvicorn.  The routes are in
:mod:`holo2d.acr.routers` (operator pages, exports, subject pages), what they
share in :mod:`holo2d.acr.deps`.

Operator pages live under ``/op/`` and ask for HTTP Basic authentication (any
user name, the password given at start-up), throttled per client after 30
wrong passwords; their forms carry a per-process random token, so another web
site cannot post to them through the operator's browser.  Subject pages live
under ``/s/TOKEN`` where ``TOKEN`` is a per-subject
:func:`secrets.token_urlsafe` value (256 bits): a subject's link reads and
writes that subject's session only, and shows nothing of any score.  The
subjects' JSON API is described in :mod:`holo2d.acr.routers.subject`.
"""
from __future__ import annotations

import contextlib
import threading
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from holo2d.acr import core
from holo2d.acr.db import (WalFlusher, default_db_url, init_db, make_engine,
                           session_factory, start_checkpointer)
from holo2d.acr.deps import AcrContext, check_operator_password, page
from holo2d.acr.routers import exports, operator, subject
from holo2d.errors import InputError

__all__ = ["create_app"]

_HERE = Path(__file__).resolve().parent
_SECURITY_HEADERS = [
    (b"content-security-policy",
     b"default-src 'self'; img-src 'self' blob:; style-src 'self'; script-src 'self'; "
     b"frame-ancestors 'none'; base-uri 'none'; form-action 'self'"),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
]
_MAX_SUBJECT_BODY = 1024


class _SecurityHeaders:
    """Pure ASGI middleware: security headers everywhere, no caching but for /static;
    a subject's request body (a vote) must be small and say its length."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        static = scope["path"].startswith("/static/")

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers.extend(_SECURITY_HEADERS)
                if not static:
                    headers.append((b"cache-control", b"no-store"))
                message["headers"] = headers
            await send(message)

        if scope["path"].startswith("/s/") and scope["method"] not in ("GET", "HEAD"):
            length = dict(scope["headers"]).get(b"content-length", b"")
            if not length.isdigit() or int(length) > _MAX_SUBJECT_BODY:
                response = JSONResponse({"detail": "a vote is a small JSON object with a "
                                                   "Content-Length"}, status_code=413)
                return await response(scope, receive, send_with_headers)
        await self.app(scope, receive, send_with_headers)


def _back_link(path: str) -> str:
    """The page to go back to from an error on ``path``: its study, or the studies."""
    parts = path.strip("/").split("/")
    if len(parts) >= 3 and parts[:2] == ["op", "studies"] and parts[2].isdigit():
        return f"/op/studies/{parts[2]}"
    return "/op/"


async def _error(request: Request, status: int, message: str, reason: str | None = None):
    """One clear line: JSON for the subjects' API and CSV/JSON paths; for an operator's
    form, its page again with the message and what was typed; an error page otherwise."""
    path = request.url.path
    if path.startswith("/s/") or path.endswith((".json", ".csv")):
        body = {"detail": message} if reason is None else {"detail": message, "reason": reason}
        return JSONResponse(body, status_code=status)

    def form_page():
        with request.app.state.acr.Session() as session:
            return operator.form_page(request, session, status, message)

    response = await run_in_threadpool(form_page)
    if response is not None:
        return response
    return page(request, "error.html", status_code=status, message=message,
                back=_back_link(path))


def _validation_message(exc: RequestValidationError) -> str:
    errors = exc.errors()
    first = errors[0] if errors else {}
    where = " ".join(str(x) for x in first.get("loc", ())[1:]) or "request"
    text = f"{where}: {first.get('msg', 'invalid')}"
    if "input" in first and not isinstance(first["input"], (dict, list)):
        text = f"{where} = {str(first['input'])[:40]}: {first.get('msg', 'invalid')}"
    if len(errors) > 1:
        text += f" (and {len(errors) - 1} more)"
    return text


def create_app(db_url: str | None = None, *, password: str, data_dir,
               max_upload_bytes: int = 2 * 1024**3) -> FastAPI:
    """The ACR app over the database ``db_url`` (default: SQLite in ``data_dir``).

    ``data_dir`` keeps the studies' image files; ``password`` (8 characters or
    more, not blank) guards ``/op/``; an upload of more than
    ``max_upload_bytes`` is refused before it is read.
    """
    check_operator_password(password)
    data_dir = Path(data_dir).expanduser().resolve()
    if db_url:
        engine = make_engine(db_url)  # a bad URL is refused before anything is created
        data_dir.mkdir(parents=True, exist_ok=True)
    else:
        data_dir.mkdir(parents=True, exist_ok=True)
        db_url = default_db_url(data_dir)
        engine = make_engine(db_url)
    init_db(engine)
    sqlite = engine.dialect.name == "sqlite"
    # the subjects' requests: on SQLite a second engine that commits without flushing
    # (votes are flushed by the flusher, outside the writer lock), else the same engine
    fast = make_engine(db_url, synchronous="NORMAL") if sqlite else engine
    ctx = AcrContext(
        engine=engine, fast=fast, Session=session_factory(engine), data_dir=data_dir,
        templates=Jinja2Templates(directory=str(_HERE / "templates")),
        password=password.encode("utf-8"), flusher=WalFlusher(fast),
        # SQLite has one writer at a time: queue the writes here rather than in SQLite's
        # busy handler (which sleeps and retries, and makes latency jump); held only for
        # short transactions (not while a new study's images are copied)
        write_lock=threading.Lock() if sqlite else contextlib.nullcontext(),
        inline=sqlite, max_upload_bytes=max_upload_bytes)
    ctx.load_flagged()

    @contextlib.asynccontextmanager
    async def lifespan(app):
        stop_checkpointer = start_checkpointer(engine)
        try:
            yield
        finally:
            stop_checkpointer()
            ctx.flusher.stop()
            fast.dispose()
            engine.dispose()

    app = FastAPI(title="holo2d ACR", docs_url=None, redoc_url=None, openapi_url=None,
                  lifespan=lifespan)
    app.state.acr = ctx
    app.state.engine = engine
    app.state.fast_engine = fast
    app.state.sessionmaker = ctx.Session
    app.state.data_dir = data_dir
    app.add_middleware(_SecurityHeaders)
    app.mount("/static", StaticFiles(directory=str(_HERE / "static")), name="static")

    @app.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError):
        return await _error(request, 400, str(exc))

    @app.exception_handler(core.Refused)
    async def refused(request: Request, exc: core.Refused):
        return await _error(request, exc.status, exc.message, exc.reason)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError):
        return await _error(request, 422, _validation_message(exc))

    @app.get("/", include_in_schema=False)
    def root():
        return RedirectResponse("/op/", status_code=303)

    @app.get("/healthz", include_in_schema=False)
    def healthz():
        with ctx.Session() as session:
            session.execute(select(1))
        return PlainTextResponse("ok")

    # the subjects' requests are the load: their router is matched first
    app.include_router(subject.router)
    app.include_router(operator.router)
    app.include_router(exports.router)
    return app
