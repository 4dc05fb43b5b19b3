"""Operator pages under ``/op/``: studies, subjects, screening, progress, image files.

Every route needs the operator password (:func:`~holo2d.acr.deps.require_operator`);
every form post its token (:func:`~holo2d.acr.deps.operator_form`).
"""
from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from holo2d.acr import core
from holo2d.acr.chart import mos_chart
from holo2d.acr.db import TEST, TRAINING, Study, Subject
from holo2d.acr.deps import (LOGOUT_COOKIE, MAX_DB_ID, Ctx, DbId, DbSession, OperatorForm,
                             UploadForm, field, get_image, get_study, page, require_operator,
                             settings_from)
from holo2d.acr.export import mos_rows
from holo2d.acr.images import MAX_IMAGE_BYTES, check_file, read_stored
from holo2d.errors import InputError

__all__ = ["router", "progress_data", "index_context", "study_context", "form_page"]

router = APIRouter(prefix="/op", dependencies=[Depends(require_operator)])


def _redirect(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


def index_context(session) -> dict:
    """What the studies page shows."""
    studies = session.scalars(select(Study).order_by(Study.id)).all()
    rows = [dict(study=s, n_training=sum(i.phase == TRAINING for i in s.images),
                 n_test=sum(i.phase == TEST for i in s.images), n_registered=len(s.subjects))
            for s in studies]
    return dict(studies=rows, defaults=core.StudySettings(name=""), values={})


def study_context(request: Request, session, study_id: int) -> dict:
    """What a study's page shows."""
    study = get_study(session, study_id)
    rows = core.progress(session, study)
    images = {p: [i for i in study.images if i.phase == p] for p in (TRAINING, TEST)}
    mos = [dict(zip(("image", "n", "mos", "low", "high"), r))
           for r in mos_rows(session, study, TEST)]
    return dict(study=study, rows=rows, images=images, settings=study,
                new=request.query_params.get("new"),
                verified=request.query_params.get("verified"),
                problems=core.image_problems(session, study), mos=mos,
                chart=mos_chart(mos) if any(r["n"] for r in mos) else None,
                shown_settings=json.dumps(core.settings_of(study)), values={},
                base=str(request.base_url).rstrip("/"))


def _text_fields(form) -> dict:
    return {k: v for k, v in form.multi_items()
            if isinstance(v, str) and k not in ("csrf", "shown_settings")}


def form_page(request: Request, session, status: int, message: str):
    """The page of the form that failed, with ``message`` and what was typed; None if none.

    A study's create form, the registration form and the settings form come
    back filled in as they were sent (file fields excepted: browsers do not
    let a page fill those).
    """
    form = getattr(request.state, "form", None)
    parts = request.url.path.strip("/").split("/")
    if form is None or request.method != "POST":
        return None
    values = _text_fields(form)
    if parts in (["op", "studies"], ["op", "studies", "upload"]):
        context = index_context(session)
        context["defaults"] = settings_from(form)
    elif (len(parts) == 4 and parts[3] in ("subjects", "settings") and parts[2].isdigit()
          and 1 <= int(parts[2]) <= MAX_DB_ID):
        try:
            context = study_context(request, session, int(parts[2]))
        except HTTPException:
            return None
        if parts[3] == "settings":
            context["settings"] = settings_from(form)
    else:
        return None
    context.update(values=values, error=message, failed=parts[-1])
    return page(request, "op_index.html" if len(parts) < 4 else "op_study.html",
                status_code=status, **context)


@router.get("/", response_class=HTMLResponse)
def op_index(request: Request, session: DbSession):
    return page(request, "op_index.html", **index_context(session))


@router.post("/studies")
def op_create_from_folder(form: OperatorForm, ctx: Ctx, session: DbSession):
    training, test = core.images_from_folder(str(field(form, "folder")).strip())
    study = core.create_study(session, ctx.data_dir, settings_from(form), training, test)
    return _redirect(f"/op/studies/{study.id}")


@router.post("/studies/upload")
async def op_create_from_upload(form: UploadForm, ctx: Ctx):
    staging = Path(tempfile.mkdtemp(prefix="upload-", dir=ctx.data_dir))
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
                images.append(await run_in_threadpool(check_file, staged, upload.filename))
            phases[phase] = images

        def create():
            with ctx.Session() as session:
                return core.create_study(session, ctx.data_dir, settings_from(form),
                                         phases[TRAINING], phases[TEST]).id

        study_id = await run_in_threadpool(create)
    finally:
        await form.close()
        shutil.rmtree(staging, ignore_errors=True)
    return _redirect(f"/op/studies/{study_id}")


@router.get("/studies/{study_id}", response_class=HTMLResponse)
def op_study(request: Request, study_id: DbId, session: DbSession):
    return page(request, "op_study.html", **study_context(request, session, study_id))


def _shown_settings(form) -> dict:
    try:
        shown = json.loads(str(field(form, "shown_settings")))
    except ValueError:
        shown = None
    if not isinstance(shown, dict):
        raise InputError("the settings form lacks what it showed (shown_settings); reload "
                         "the page and make your change again")
    return shown


@router.post("/studies/{study_id}/settings")
def op_settings(study_id: DbId, form: OperatorForm, ctx: Ctx, session: DbSession):
    settings, shown = settings_from(form), _shown_settings(form)
    with ctx.write_lock:
        study = session.get(Study, study_id, with_for_update=True)
        if study is None:
            raise HTTPException(404, "no such study")
        core.update_settings(session, study, settings, shown)
    return _redirect(f"/op/studies/{study_id}")


@router.post("/studies/{study_id}/subjects")
def op_register(study_id: DbId, form: OperatorForm, ctx: Ctx, session: DbSession):
    with ctx.write_lock:
        subject = core.register_subject(
            session, get_study(session, study_id), field(form, "code"),
            snellen_left=field(form, "snellen_left", None),
            snellen_right=field(form, "snellen_right", None),
            snellen_both=field(form, "snellen_both", None),
            ishihara_read=field(form, "ishihara_read", None))
    return _redirect(f"/op/studies/{study_id}?new={subject.id}#subjects")


@router.post("/studies/{study_id}/subjects/{subject_id}/screening")
def op_screening(study_id: DbId, subject_id: DbId, form: OperatorForm, ctx: Ctx,
                 session: DbSession):
    with ctx.write_lock:
        subject = session.get(Subject, subject_id)
        if subject is None or subject.study_id != study_id:
            raise HTTPException(404, "no such subject in this study")
        core.record_screening(session, subject,
                              snellen_left=field(form, "snellen_left", None),
                              snellen_right=field(form, "snellen_right", None),
                              snellen_both=field(form, "snellen_both", None),
                              ishihara_read=field(form, "ishihara_read", None))
    return _redirect(f"/op/studies/{study_id}#subjects")


@router.post("/studies/{study_id}/verify")
def op_verify(study_id: DbId, form: OperatorForm, ctx: Ctx, session: DbSession):
    """Check every image file of the study against its SHA-256 (the result shows on its page)."""
    study = get_study(session, study_id)
    results = core.verify_images(session, ctx.data_dir, study, lock=ctx.write_lock)
    with ctx.flagged_lock:
        for image, problem in results:
            (ctx.flagged.add if problem else ctx.flagged.discard)(image.id)
    return _redirect(f"/op/studies/{study_id}?verified={len(results)}#files")


def progress_data(session, study_id: int) -> dict:
    """What the progress page and ``progress.json`` show."""
    study = get_study(session, study_id)
    rows = core.progress(session, study)
    return {"study": study.name, "planned": study.n_subjects, "subjects": [
        {"subject": r["subject"].code, "passed": r["passed"], "state": r["state"],
         "training": r["training"], "test": r["test"], "missed": r["missed"],
         "reshown": r["reshown"], "seen_at": r["seen_at"]} for r in rows],
        "image_problems": [{"image": image.name, "phase": image.phase, "problem": problem,
                            "found_at": found_at}
                           for image, problem, found_at in core.image_problems(session, study)]}


@router.get("/studies/{study_id}/progress", response_class=HTMLResponse)
def op_progress(request: Request, study_id: DbId, session: DbSession):
    return page(request, "op_progress.html", data=progress_data(session, study_id),
                study_id=study_id, now=time.time())


@router.get("/studies/{study_id}/progress.json")
def op_progress_json(study_id: DbId, session: DbSession):
    return progress_data(session, study_id)


@router.get("/studies/{study_id}/images/{image_id}")
def op_image(study_id: DbId, image_id: DbId, ctx: Ctx, session: DbSession):
    image = get_image(session, study_id, image_id)
    data, problem = read_stored(ctx.data_dir / image.path, image.sha256)
    if problem is not None:
        core.record_image_problem(session, image.id, problem, lock=ctx.write_lock)
        with ctx.flagged_lock:
            ctx.flagged.add(image.id)
        raise HTTPException(409, f"{image.phase} image {image.name}: {problem}")
    return Response(data, media_type=image.media_type)


@router.post("/logout", response_class=HTMLResponse)
def op_logout(request: Request, form: OperatorForm):
    """The next operator page asks for the password again (HTTP Basic has no logout)."""
    response = page(request, "logged_out.html")
    response.set_cookie(LOGOUT_COOKIE, "1", path="/op/", httponly=True, samesite="strict")
    return response
