"""The ACR web app (FastAPI): operator pages behind a password, subject pages.

``create_app(db_url, password=..., data_dir=...)`` returns the ASGI app that
``holo2d acr serve`` runs with uvicorn.

Operator pages live under ``/op/`` and ask for HTTP Basic authentication (any
user name, the password given at start-up); their forms carry a token derived
from the password, so another web site cannot post to them through the
operator's browser.  Subject pages live under ``/s/TOKEN`` where ``TOKEN`` is a
per-subject :func:`secrets.token_urlsafe` value (256 bits): a subject's link
reads and writes that subject's session only, and shows nothing of any score.

Subject API (JSON), used by ``static/session.js``:

* ``GET /s/TOKEN/next`` serves the first unanswered trial and marks it shown:
  ``{"done": false, "trial": id, "image": id, "phase": "training"|"test",
  "index": i, "count": n, "image_url": ..., "view_s": ..., "vote_s": ...}``
  or ``{"done": true}``;
* ``GET /s/TOKEN/image/TRIAL`` the image of the trial on screen (only that one);
* ``POST /s/TOKEN/vote`` with ``{"trial": id, "image": id, "vote": 1..5 | null}``
  (null = the vote time ran out): 200 once committed; 404 for a trial of
  another session, 409 for a replayed, early, late or wrong-image vote,
  422 for a malformed one; a refused vote changes nothing.
"""
from __future__ import annotations

import contextlib
import hashlib
import hmac
import secrets
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Annotated, Optional

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import (FileResponse, HTMLResponse, JSONResponse, PlainTextResponse,
                               RedirectResponse, Response)
from fastapi.security import HTTPBasic
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select
from starlette.concurrency import run_in_threadpool

from holo2d.acr import core
from holo2d.acr.db import (SHOWN, TEST, TRAINING, Image, Study, Subject, Trial,
                           default_db_url, init_db, make_engine, session_factory,
                           WalFlusher, start_checkpointer)
from holo2d.acr.export import mos_csv, votes_csv
from holo2d.acr.images import MAX_IMAGE_BYTES, check_file
from holo2d.errors import InputError

__all__ = ["create_app"]

_HERE = Path(__file__).resolve().parent
_SECURITY_HEADERS = [
    (b"content-security-policy",
     b"default-src 'self'; img-src 'self'; style-src 'self'; script-src 'self'; "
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


class VoteIn(BaseModel):
    """A subject's answer for the trial on screen; ``vote`` null = missed."""

    model_config = ConfigDict(extra="forbid", strict=True)
    trial: Annotated[int, Field(ge=1)]
    image: Annotated[int, Field(ge=1)]
    vote: Optional[Annotated[int, Field(ge=1, le=5)]]


def create_app(db_url: str | None = None, *, password: str, data_dir) -> FastAPI:
    """The ACR app over the database ``db_url`` (default: SQLite in ``data_dir``).

    ``data_dir`` keeps the studies' image files; ``password`` guards ``/op/``.
    """
    if not password:
        raise InputError("no operator password: pass --password or set "
                         "HOLO2D_ACR_PASSWORD")
    data_dir = Path(data_dir).expanduser().resolve()
    if db_url:
        engine = make_engine(db_url)  # a bad URL is refused before anything is created
        data_dir.mkdir(parents=True, exist_ok=True)
    else:
        data_dir.mkdir(parents=True, exist_ok=True)
        db_url = default_db_url(data_dir)
        engine = make_engine(db_url)
    init_db(engine)
    Session = session_factory(engine)
    sqlite = engine.dialect.name == "sqlite"
    # the subjects' requests: on SQLite a second engine that commits without flushing
    # (votes are flushed by the flusher, outside the writer lock), else the same engine
    fast = make_engine(db_url, synchronous="NORMAL") if sqlite else engine
    flusher = WalFlusher(fast)
    # SQLite has one writer at a time: queue the writes here rather than in SQLite's
    # busy handler (which sleeps and retries, and makes latency jump); held only for
    # short transactions (not while a new study's images are copied)
    write_lock = threading.Lock() if sqlite else contextlib.nullcontext()
    templates = Jinja2Templates(directory=str(_HERE / "templates"))
    basic = HTTPBasic(auto_error=False, realm="holo2d acr operator")
    secret = password.encode("utf-8")
    csrf_token = hmac.new(secret, b"holo2d-acr-csrf", hashlib.sha256).hexdigest()

    @contextlib.asynccontextmanager
    async def lifespan(app):
        stop_checkpointer = start_checkpointer(engine)
        try:
            yield
        finally:
            stop_checkpointer()
            flusher.stop()
            fast.dispose()
            engine.dispose()

    app = FastAPI(title="holo2d ACR", docs_url=None, redoc_url=None, openapi_url=None,
                  lifespan=lifespan)
    app.state.engine = engine
    app.state.fast_engine = fast
    app.state.sessionmaker = Session
    app.state.data_dir = data_dir
    app.add_middleware(_SecurityHeaders)
    app.mount("/static", StaticFiles(directory=str(_HERE / "static")), name="static")

    # ---------------------------------------------------------------- helpers
    async def operator(request: Request) -> None:
        credentials = await basic(request)
        if credentials is None or not secrets.compare_digest(
                credentials.password.encode("utf-8"), secret):
            raise HTTPException(401, "operator password required",
                                headers={"WWW-Authenticate":
                                         'Basic realm="holo2d acr operator"'})

    async def operator_form(request: Request, **limits):
        await operator(request)
        form = await request.form(**limits)
        if not secrets.compare_digest(str(form.get("csrf", "")), csrf_token):
            raise HTTPException(403, "form token missing or wrong; reload the page")
        return form

    def page(request, name, status_code=200, **context):
        context.setdefault("csrf", csrf_token)
        return templates.TemplateResponse(request, name, context, status_code=status_code)

    def get_study(session, study_id: int) -> Study:
        study = session.get(Study, study_id)
        if study is None:
            raise HTTPException(404, "no such study")
        return study

    def get_subject(session, token: str) -> Subject:
        if not 20 <= len(token) <= 64:
            raise HTTPException(404, "unknown session link")
        subject = session.scalar(select(Subject).where(Subject.token == token))
        if subject is None:
            raise HTTPException(404, "unknown session link")
        return subject

    def field(form, key, default=""):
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

    @app.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError):
        if request.url.path.startswith("/s/"):
            return JSONResponse({"detail": str(exc)}, status_code=400)
        return page(request, "error.html", status_code=400, message=str(exc))

    @app.exception_handler(core.Refused)
    async def refused(request: Request, exc: core.Refused):
        return JSONResponse({"detail": exc.message}, status_code=exc.status)

    # ------------------------------------------------------------ public
    @app.get("/", include_in_schema=False)
    def root():
        return RedirectResponse("/op/", status_code=303)

    @app.get("/healthz", include_in_schema=False)
    def healthz():
        with Session() as session:
            session.execute(select(1))
        return PlainTextResponse("ok")

    # ---------------------------------------------------------- operator
    @app.get("/op/", response_class=HTMLResponse)
    async def op_index(request: Request):
        await operator(request)

        def load():
            with Session() as session:
                studies = session.scalars(select(Study).order_by(Study.id)).all()
                return [dict(study=s, n_training=sum(i.phase == TRAINING for i in s.images),
                             n_test=sum(i.phase == TEST for i in s.images),
                             n_registered=len(s.subjects)) for s in studies]

        return page(request, "op_index.html", studies=await run_in_threadpool(load),
                    defaults=core.StudySettings(name=""))

    @app.post("/op/studies")
    async def op_create_from_folder(request: Request):
        form = await operator_form(request)

        def create():
            training, test = core.images_from_folder(str(field(form, "folder")).strip())
            with Session() as session:
                return core.create_study(session, data_dir, settings_from(form),
                                         training, test).id

        study_id = await run_in_threadpool(create)
        return RedirectResponse(f"/op/studies/{study_id}", status_code=303)

    @app.post("/op/studies/upload")
    async def op_create_from_upload(request: Request):
        form = await operator_form(request, max_files=5000, max_fields=100)
        staging = Path(tempfile.mkdtemp(prefix="upload-", dir=data_dir))
        try:
            phases = {}
            for phase in (TRAINING, TEST):
                images = []
                for upload in form.getlist(phase):
                    if isinstance(upload, str):
                        raise InputError(f"field {phase!r} must hold image files")
                    if not upload.filename:  # an empty file input
                        continue
                    staged = staging / f"{len(list(staging.iterdir())):05d}"
                    size = 0
                    with open(staged, "wb") as fh:
                        while chunk := await upload.read(1 << 20):
                            size += len(chunk)
                            if size > MAX_IMAGE_BYTES:
                                raise InputError(f"{upload.filename}: more than "
                                                 f"{MAX_IMAGE_BYTES // 2**20} MiB; shrink it")
                            fh.write(chunk)
                    images.append(await run_in_threadpool(check_file, staged,
                                                          upload.filename))
                phases[phase] = images

            def create():
                with Session() as session:
                    return core.create_study(session, data_dir, settings_from(form),
                                             phases[TRAINING], phases[TEST]).id

            study_id = await run_in_threadpool(create)
        finally:
            await form.close()
            shutil.rmtree(staging, ignore_errors=True)
        return RedirectResponse(f"/op/studies/{study_id}", status_code=303)

    @app.get("/op/studies/{study_id}", response_class=HTMLResponse)
    async def op_study(request: Request, study_id: int):
        await operator(request)

        def load():
            with Session() as session:
                study = get_study(session, study_id)
                rows = core.progress(session, study)
                images = {p: [i for i in study.images if i.phase == p]
                          for p in (TRAINING, TEST)}
                return study, rows, images

        study, rows, images = await run_in_threadpool(load)
        new = request.query_params.get("new")
        return page(request, "op_study.html", study=study, rows=rows, images=images,
                    new=new, base=str(request.base_url).rstrip("/"))

    @app.post("/op/studies/{study_id}/settings")
    async def op_settings(request: Request, study_id: int):
        form = await operator_form(request)

        def save():
            with write_lock, Session() as session:
                core.update_settings(session, get_study(session, study_id),
                                     settings_from(form))

        await run_in_threadpool(save)
        return RedirectResponse(f"/op/studies/{study_id}", status_code=303)

    @app.post("/op/studies/{study_id}/subjects")
    async def op_register(request: Request, study_id: int):
        form = await operator_form(request)

        def register():
            with write_lock, Session() as session:
                subject = core.register_subject(
                    session, get_study(session, study_id), field(form, "code"),
                    snellen_left=field(form, "snellen_left", None),
                    snellen_right=field(form, "snellen_right", None),
                    snellen_both=field(form, "snellen_both", None),
                    ishihara_read=field(form, "ishihara_read", None))
                return subject.id

        subject_id = await run_in_threadpool(register)
        return RedirectResponse(f"/op/studies/{study_id}?new={subject_id}#subjects",
                                status_code=303)

    @app.post("/op/studies/{study_id}/subjects/{subject_id}/screening")
    async def op_screening(request: Request, study_id: int, subject_id: int):
        form = await operator_form(request)

        def save():
            with write_lock, Session() as session:
                subject = session.get(Subject, subject_id)
                if subject is None or subject.study_id != study_id:
                    raise HTTPException(404, "no such subject in this study")
                core.record_screening(session, subject,
                                      snellen_left=field(form, "snellen_left", None),
                                      snellen_right=field(form, "snellen_right", None),
                                      snellen_both=field(form, "snellen_both", None),
                                      ishihara_read=field(form, "ishihara_read", None))

        await run_in_threadpool(save)
        return RedirectResponse(f"/op/studies/{study_id}#subjects", status_code=303)

    def _progress_json(study_id):
        with Session() as session:
            study = get_study(session, study_id)
            rows = core.progress(session, study)
            return {"study": study.name, "planned": study.n_subjects, "subjects": [
                {"subject": r["subject"].code, "passed": r["passed"], "state": r["state"],
                 "training": r["training"], "test": r["test"], "missed": r["missed"],
                 "reshown": r["reshown"], "seen_at": r["seen_at"]}
                for r in rows]}

    @app.get("/op/studies/{study_id}/progress", response_class=HTMLResponse)
    async def op_progress(request: Request, study_id: int):
        await operator(request)
        data = await run_in_threadpool(_progress_json, study_id)
        return page(request, "op_progress.html", data=data, study_id=study_id,
                    now=time.time())

    @app.get("/op/studies/{study_id}/progress.json")
    async def op_progress_json(request: Request, study_id: int):
        await operator(request)
        return await run_in_threadpool(_progress_json, study_id)

    def _export(study_id, phase, fn, what):
        if phase not in (TRAINING, TEST):
            raise InputError(f"phase {phase!r} is neither 'test' nor 'training'")
        with Session() as session:
            study = get_study(session, study_id)
            text = fn(session, study, phase)
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in study.name)
        suffix = "" if phase == TEST else "-training"
        return Response(text, media_type="text/csv; charset=utf-8", headers={
            "content-disposition": f'attachment; filename="{safe}-{what}{suffix}.csv"'})

    @app.get("/op/studies/{study_id}/votes.csv")
    async def op_votes(request: Request, study_id: int, phase: str = TEST):
        await operator(request)
        return await run_in_threadpool(_export, study_id, phase, votes_csv, "votes")

    @app.get("/op/studies/{study_id}/mos.csv")
    async def op_mos(request: Request, study_id: int, phase: str = TEST):
        await operator(request)
        return await run_in_threadpool(_export, study_id, phase, mos_csv, "mos")

    @app.get("/op/studies/{study_id}/images/{image_id}")
    async def op_image(request: Request, study_id: int, image_id: int):
        await operator(request)

        def load():
            with Session() as session:
                image = session.get(Image, image_id)
                if image is None or image.study_id != study_id:
                    raise HTTPException(404, "no such image")
                return image.path, image.media_type

        path, media_type = await run_in_threadpool(load)
        return FileResponse(data_dir / path, media_type=media_type)

    # ----------------------------------------------------------- subject
    @app.get("/s/{token}", response_class=HTMLResponse)
    def subject_page(request: Request, token: str):
        with Session() as session:
            subject = get_subject(session, token)
            study = subject.study
            counts = {p: sum(t.phase == p for t in subject.trials) for p in (TRAINING, TEST)}
            return page(request, "subject.html", token=token, study=study, counts=counts)

    # token -> SessionRef of a known subject: subjects are never removed and what the
    # subjects' requests need of them (id, timings) is fixed at registration
    refs: dict[str, core.SessionRef] = {}

    def get_ref(conn, token: str) -> core.SessionRef:
        ref = refs.get(token)
        if ref is None:
            ref = core.session_ref(conn, token) if 20 <= len(token) <= 64 else None
            if ref is None:
                raise HTTPException(404, "unknown session link")
            refs[token] = ref
        return ref

    phase_sizes = {}  # subject id -> {phase: (first position, count)}; fixed at registration

    def sizes(conn, subject_id):
        if subject_id not in phase_sizes:
            phase_sizes[subject_id] = {
                phase: (first, count) for phase, first, count in conn.execute(
                    select(Trial.phase, func.min(Trial.position), func.count(Trial.id))
                    .where(Trial.subject_id == subject_id).group_by(Trial.phase))}
        return phase_sizes[subject_id]

    # SQLite calls take well under a millisecond: the subjects' requests run them on
    # the event loop (thread hops and GIL hand-offs cost more than the query), and
    # only the disk flush of a vote goes to a thread.  Other databases use threads.
    inline = sqlite

    async def db_call(fn, *args):
        return fn(*args) if inline else await run_in_threadpool(fn, *args)

    # the subjects' requests use Core connections (no ORM session: less work per request)
    def _next(token):
        with fast.connect() as conn:
            ref = get_ref(conn, token)
            trial = core.next_trial(conn, ref, lock=write_lock)
            if trial is None:
                refs[token] = ref._replace(finished_at=ref.finished_at or time.time())
                return {"done": True}
            if ref.started_at is None:
                refs[token] = ref._replace(started_at=trial.shown_at)
            first, count = sizes(conn, ref.subject_id)[trial.phase]
            return {"done": False, "trial": trial.id, "image": trial.image_id,
                    "phase": trial.phase, "index": trial.position - first + 1,
                    "count": count, "image_url": f"/s/{token}/image/{trial.id}",
                    "view_s": ref.view_s, "vote_s": ref.vote_s}

    @app.get("/s/{token}/next")
    async def subject_next(token: str):
        return await db_call(_next, token)

    def _image(token, trial_id):
        with fast.connect() as conn:
            ref = get_ref(conn, token)
            return conn.execute(
                select(Image.path, Image.media_type)
                .join(Trial, Trial.image_id == Image.id)
                .where(Trial.id == trial_id, Trial.subject_id == ref.subject_id,
                       Trial.status == SHOWN)).first()

    @app.get("/s/{token}/image/{trial_id}")
    async def subject_image(token: str, trial_id: int):
        row = await db_call(_image, token, trial_id)
        if row is None:
            raise HTTPException(404, "this image is not on screen")
        return FileResponse(data_dir / row.path, media_type=row.media_type)

    def _vote(token, body):
        with fast.connect() as conn:
            ref = get_ref(conn, token)
            return core.record_vote(conn, ref, body.trial, body.image, body.vote,
                                    lock=write_lock, sync=not inline)

    @app.post("/s/{token}/vote")
    async def subject_vote(token: str, body: VoteIn):
        status = await db_call(_vote, token, body)
        if inline:
            await flusher.flush()  # answered once on disk (group commit)
        return {"ok": True, "status": status}

    return app
