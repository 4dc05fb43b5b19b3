"""What the ACR app's routes share: the app context and the FastAPI dependencies.

:class:`AcrContext` holds the engines, the writer lock, the templates, the form
token and the caches of one app (``app.state.acr``).  The dependencies:

* :func:`require_operator` - HTTP Basic with the operator password, throttled
  per client (:mod:`holo2d.acr.throttle`), and the logout marker;
* :func:`operator_form` - a small urlencoded/multipart form with its token,
  its size checked from ``Content-Length`` before the body is read;
* :func:`operator_upload` - the image upload: token (in the query string) and
  size checked before a byte of the body is read or stored;
* :func:`db_session` - an ORM session for the request.
"""
from __future__ import annotations

import contextlib
import secrets
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.security import HTTPBasic
from fastapi.templating import Jinja2Templates
from sqlalchemy import select
from sqlalchemy.orm import Session

from holo2d.acr import core
from holo2d.acr.db import Image, ImageProblem, Study
from holo2d.acr.images import StoredFileCache
from holo2d.acr.throttle import LoginThrottle
from holo2d.errors import InputError

__all__ = ["AcrContext", "get_ctx", "Ctx", "db_session", "DbSession", "require_operator",
           "operator_form", "operator_upload", "OperatorForm", "UploadForm", "DbId",
           "MAX_DB_ID", "FORM_LIMIT", "LOGOUT_COOKIE", "page", "get_study", "field",
           "settings_from", "check_operator_password"]

#: the largest id a database integer column holds (SQLite, PostgreSQL BIGINT)
MAX_DB_ID = 2**63 - 1
#: a path parameter that is a database id (larger ones are refused with 422, not 500)
DbId = Annotated[int, PathParam(ge=1, le=MAX_DB_ID)]
#: the operator's forms other than the upload are small
FORM_LIMIT = 64 * 1024
#: set by the logout button: the next operator request asks for the password again
LOGOUT_COOKIE = "holo2d_acr_logout"
_REALM = 'Basic realm="holo2d acr operator"'
_basic = HTTPBasic(auto_error=False, realm="holo2d acr operator")


def check_operator_password(password: str | None) -> None:
    """Refuse (InputError) a missing, short or blank operator password."""
    if not password:
        raise InputError("no operator password: set HOLO2D_ACR_PASSWORD or pass --password")
    if len(password) < 8 or len(password.strip()) < 8:
        raise InputError("the operator password needs at least 8 characters besides "
                         "leading and trailing spaces")


@dataclass
class AcrContext:
    """One ACR app's state: databases, lock, templates, secrets, caches."""

    engine: Any
    fast: Any                   # the subjects' engine (SQLite: synchronous=NORMAL)
    Session: Any                # sessionmaker over ``engine``
    data_dir: Path
    templates: Jinja2Templates
    password: bytes
    flusher: Any
    write_lock: Any = field(default_factory=contextlib.nullcontext)
    inline: bool = False        # run the subjects' SQLite calls on the event loop
    max_upload_bytes: int = 2 * 1024**3
    #: per-process random: not derived from the password, new at every start
    csrf: str = field(default_factory=lambda: secrets.token_urlsafe(32))
    throttle: LoginThrottle = field(default_factory=LoginThrottle)
    files: StoredFileCache = field(default_factory=StoredFileCache)
    #: token -> SessionRef; subject id -> {phase: (first position, count)};
    #: image id -> (path, sha256, media type): fixed once created
    refs: dict = field(default_factory=dict)
    phase_sizes: dict = field(default_factory=dict)
    image_meta: dict = field(default_factory=dict)
    #: ids of images with a stored problem (cleared when a check finds them intact)
    flagged: set = field(default_factory=set)
    flagged_lock: Any = field(default_factory=threading.Lock)

    def load_flagged(self) -> None:
        with self.Session() as session:
            self.flagged = set(session.scalars(select(ImageProblem.image_id)))


async def get_ctx(request: Request) -> AcrContext:
    """The app's :class:`AcrContext` (async: FastAPI runs a plain function in a thread)."""
    return request.app.state.acr


Ctx = Annotated[AcrContext, Depends(get_ctx)]


def db_session(ctx: Ctx):
    """An ORM session for one request, closed after it."""
    with ctx.Session() as session:
        yield session


DbSession = Annotated[Session, Depends(db_session)]


def _client(request: Request) -> str:
    return request.client.host if request.client else "unknown"


async def require_operator(request: Request, ctx: Ctx) -> None:
    """HTTP Basic with the operator password (any user name); 401, or 429 when throttled."""
    if LOGOUT_COOKIE in request.cookies:
        raise HTTPException(401, "logged out: log in again with the operator password",
                            headers={"WWW-Authenticate": _REALM, "Set-Cookie":
                                     f"{LOGOUT_COOKIE}=; Max-Age=0; Path=/op/; HttpOnly; "
                                     "SameSite=Strict"})
    client = _client(request)
    wait = ctx.throttle.retry_after(client)
    if wait:
        raise HTTPException(429, f"too many wrong passwords from {client}; try again in "
                                 f"{wait} s", headers={"Retry-After": str(wait)})
    credentials = await _basic(request)
    if credentials is None:
        raise HTTPException(401, "operator password required",
                            headers={"WWW-Authenticate": _REALM})
    if not secrets.compare_digest(credentials.password.encode("utf-8"), ctx.password):
        ctx.throttle.failed(client)
        raise HTTPException(401, "operator password required",
                            headers={"WWW-Authenticate": _REALM})
    ctx.throttle.succeeded(client)


def _check_before_body(request: Request, limit: int) -> None:
    """Refuse a cross-site post, or a body without or over ``limit`` bytes, unread."""
    if request.headers.get("sec-fetch-site") == "cross-site":
        raise HTTPException(403, "a form from another web site is refused")
    length = request.headers.get("content-length", "")
    if not length.isdigit():
        raise HTTPException(411, "a form must say its length (Content-Length)")
    if int(length) > limit:
        raise HTTPException(413, f"the form is {int(length) / 2**20:.1f} MiB, more than the "
                                 f"{limit / 2**20:.1f} MiB allowed here; send fewer or "
                                 "smaller files")


def _check_token(ctx: AcrContext, token) -> None:
    if not secrets.compare_digest(str(token or "").encode("utf-8"), ctx.csrf.encode("ascii")):
        raise HTTPException(403, "form token missing or wrong; reload the page")


async def operator_form(request: Request, ctx: Ctx,
                        _: Annotated[None, Depends(require_operator)]):
    """The posted form of an operator page, once its size and token are checked."""
    _check_before_body(request, FORM_LIMIT)
    form = await request.form()
    _check_token(ctx, form.get("csrf"))
    request.state.form = form
    return form


async def operator_upload(request: Request, ctx: Ctx,
                          _: Annotated[None, Depends(require_operator)]):
    """The upload form: token (query ``csrf``) and size checked before the body is read."""
    _check_token(ctx, request.query_params.get("csrf"))
    _check_before_body(request, ctx.max_upload_bytes)
    form = await request.form(max_files=5000, max_fields=100)
    request.state.form = form
    return form


OperatorForm = Annotated[Any, Depends(operator_form)]
UploadForm = Annotated[Any, Depends(operator_upload)]


def page(request: Request, name: str, status_code: int = 200, **context):
    """Render template ``name`` with the form token."""
    ctx = request.app.state.acr
    context.setdefault("csrf", ctx.csrf)
    return ctx.templates.TemplateResponse(request, name, context, status_code=status_code)


def get_study(session: Session, study_id: int) -> Study:
    study = session.get(Study, study_id)
    if study is None:
        raise HTTPException(404, "no such study")
    return study


def get_image(session: Session, study_id: int, image_id: int) -> Image:
    image = session.get(Image, image_id)
    if image is None or image.study_id != study_id:
        raise HTTPException(404, "no such image")
    return image


def field(form, key, default=""):
    """A text field of ``form`` (a file there is refused)."""
    value = form.get(key, default)
    if value is not None and not isinstance(value, (str, int, float)):
        raise InputError(f"form field {key!r} must be text, not a file")
    return value


def settings_from(form) -> core.StudySettings:
    return core.StudySettings(
        name=field(form, "name"), view_s=field(form, "view_s", 10),
        vote_s=field(form, "vote_s", 10),
        labels=[field(form, f"label{v}") for v in (5, 4, 3, 2, 1)],
        n_subjects=field(form, "n_subjects", 32),
        snellen_lines=field(form, "snellen_lines", 11),
        snellen_pass=field(form, "snellen_pass", 8),
        ishihara_plates=field(form, "ishihara_plates", 17),
        ishihara_pass=field(form, "ishihara_pass", 17))
