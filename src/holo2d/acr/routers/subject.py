"""Subject pages under ``/s/TOKEN``: the session page and its JSON API.

* ``GET /s/TOKEN`` the session page (HTML); an unknown link or a finished
  session gets a page that says so;
* ``GET /s/TOKEN/next`` serves the first unanswered trial and marks it shown:
  ``{"done": false, "trial": id, "image": id, "show": n, "phase": ..., "index": i,
  "count": n, "image_url": ..., "view_s": ..., "vote_s": ...}`` or
  ``{"done": true}``; 409 ``{"paused": true, "detail": ...}`` when the image's
  file is missing or changed (the operator's pages name it);
* ``GET /s/TOKEN/image/TRIAL`` the image of the trial on screen (only that
  one), checked against its SHA-256 before it is sent;
* ``POST /s/TOKEN/vote`` with ``{"trial": id, "image": id, "show": n,
  "vote": 1..5 | null}`` (null = the vote time ran out; ``show`` as ``/next``
  gave it): 200 once committed; 404 for a trial of another session, 409 for a
  replayed, early, late, wrong-image vote or one from a page whose image was
  shown again elsewhere since, 422 for a malformed one; a refused vote
  changes nothing.

SQLite calls take well under a millisecond: with SQLite these requests run
them on the event loop (thread hops and GIL hand-offs cost more than the
query), and only the disk flush of a vote goes to a thread.  Other databases
use threads.  They use Core connections on the subjects' engine (no ORM
session: less work per request).
"""
from __future__ import annotations

import time
from typing import Annotated, Optional

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select
from starlette.concurrency import run_in_threadpool

from holo2d.acr import core
from holo2d.acr.db import SHOWN, TEST, TRAINING, VOTED, MISSED, Image, Subject, Trial
from holo2d.acr.deps import MAX_DB_ID, AcrContext, DbId, DbSession, page
from holo2d.acr.images import read_stored

__all__ = ["router", "VoteIn"]

router = APIRouter(prefix="/s")

_PAUSED = ("This image cannot be shown: its file on the server is missing or damaged. "
           "Please call the operator; the test goes on from here once it is fixed.")


class VoteIn(BaseModel):
    """A subject's answer for the trial on screen; ``vote`` null = missed."""

    model_config = ConfigDict(extra="forbid", strict=True)
    trial: Annotated[int, Field(ge=1, le=MAX_DB_ID)]
    image: Annotated[int, Field(ge=1, le=MAX_DB_ID)]
    show: Annotated[int, Field(ge=1, le=MAX_DB_ID)]
    vote: Optional[Annotated[int, Field(ge=1, le=5)]]


def _known_length(token: str) -> bool:
    return 20 <= len(token) <= 64


@router.get("/{token}", response_class=HTMLResponse)
def subject_page(request: Request, token: str, session: DbSession):
    subject = (session.scalar(select(Subject).where(Subject.token == token))
               if _known_length(token) else None)
    if subject is None:
        return page(request, "subject_message.html", status_code=404,
                    heading="Unknown session link",
                    message="This session link is not known. Check that the whole link "
                            "was copied, or ask the operator for your link.")
    counts = {p: sum(t.phase == p for t in subject.trials) for p in (TRAINING, TEST)}
    finished = all(t.status in (VOTED, MISSED) for t in subject.trials)
    return page(request, "subject.html", token=token, study=subject.study, counts=counts,
                finished=finished)


def _ref(ctx: AcrContext, conn, token: str) -> core.SessionRef:
    ref = ctx.refs.get(token)
    if ref is None:
        ref = core.session_ref(conn, token) if _known_length(token) else None
        if ref is None:
            raise HTTPException(404, "unknown session link")
        ctx.refs[token] = ref
    return ref


def _sizes(ctx: AcrContext, conn, subject_id: int) -> dict:
    if subject_id not in ctx.phase_sizes:
        ctx.phase_sizes[subject_id] = {
            phase: (first, count) for phase, first, count in conn.execute(
                select(Trial.phase, func.min(Trial.position), func.count(Trial.id))
                .where(Trial.subject_id == subject_id).group_by(Trial.phase))}
    return ctx.phase_sizes[subject_id]


def _image_meta(ctx: AcrContext, conn, image_id: int) -> tuple:
    if image_id not in ctx.image_meta:
        ctx.image_meta[image_id] = tuple(conn.execute(
            select(Image.path, Image.sha256, Image.media_type)
            .where(Image.id == image_id)).one())
    return ctx.image_meta[image_id]


async def _db(ctx: AcrContext, fn, *args):
    return fn(*args) if ctx.inline else await run_in_threadpool(fn, *args)


def _next(ctx: AcrContext, token: str):
    """The trial to serve, or ``("check", image id, path, sha256)`` to hash a file first."""
    with ctx.fast.connect() as conn:
        ref = _ref(ctx, conn, token)
        upcoming = core.peek_next(conn, ref)
        if upcoming is not None:
            path, sha256, _ = _image_meta(ctx, conn, upcoming.image_id)
            if not ctx.files.known_good(ctx.data_dir / path, sha256):
                return ("check", upcoming.image_id, ctx.data_dir / path, sha256)
        trial = core.next_trial(conn, ref, lock=ctx.write_lock, upcoming=upcoming)
        if trial is None:
            ctx.refs[token] = ref._replace(finished_at=ref.finished_at or time.time())
            return {"done": True}
        if ref.started_at is None:
            ctx.refs[token] = ref._replace(started_at=trial.shown_at)
        first, count = _sizes(ctx, conn, ref.subject_id)[trial.phase]
        return {"done": False, "trial": trial.id, "image": trial.image_id,
                "show": trial.shows, "phase": trial.phase,
                "index": trial.position - first + 1, "count": count,
                "image_url": f"/s/{token}/image/{trial.id}",
                "view_s": ref.view_s, "vote_s": ref.vote_s}


def _flag(ctx: AcrContext, image_id: int, problem: str | None) -> None:
    """Store a file problem, or clear one stored before."""
    with ctx.flagged_lock:
        if problem is None and image_id not in ctx.flagged:
            return
        (ctx.flagged.add if problem else ctx.flagged.discard)(image_id)
    with ctx.fast.connect() as conn:
        core.record_image_problem(conn, image_id, problem, lock=ctx.write_lock)


# The three JSON routes below take the context from the request rather than as a
# dependency (``Ctx``): FastAPI's dependency solving costs about 0.2 ms a request, a
# quarter of these requests' own time (measured in-process), and they are the load.

@router.get("/{token}/next")
async def subject_next(token: str, request: Request):
    ctx = request.app.state.acr
    for _ in range(3):
        result = await _db(ctx, _next, ctx, token)
        if isinstance(result, dict):
            return result
        _, image_id, path, sha256 = result
        problem = await run_in_threadpool(ctx.files.check, path, sha256)
        await _db(ctx, _flag, ctx, image_id, problem)
        if problem is not None:
            return JSONResponse({"paused": True, "detail": _PAUSED}, status_code=409)
    raise HTTPException(409, "the image files change while they are served; reload the page")


def _image(ctx: AcrContext, token: str, trial_id: int):
    with ctx.fast.connect() as conn:
        ref = _ref(ctx, conn, token)
        return conn.execute(
            select(Image.id, Image.path, Image.sha256, Image.media_type)
            .join(Trial, Trial.image_id == Image.id)
            .where(Trial.id == trial_id, Trial.subject_id == ref.subject_id,
                   Trial.status == SHOWN)).first()


@router.get("/{token}/image/{trial_id}")
async def subject_image(token: str, trial_id: DbId, request: Request):
    ctx = request.app.state.acr
    row = await _db(ctx, _image, ctx, token, trial_id)
    if row is None:
        raise HTTPException(404, "this image is not on screen")
    data, problem = await run_in_threadpool(read_stored, ctx.data_dir / row.path, row.sha256)
    if problem is not None:
        await _db(ctx, _flag, ctx, row.id, problem)
        return JSONResponse({"paused": True, "detail": _PAUSED}, status_code=409)
    return Response(data, media_type=row.media_type)


def _vote(ctx: AcrContext, token: str, body: VoteIn) -> str:
    with ctx.fast.connect() as conn:
        ref = _ref(ctx, conn, token)
        return core.record_vote(conn, ref, body.trial, body.image, body.vote, show=body.show,
                                lock=ctx.write_lock, sync=not ctx.inline)


@router.post("/{token}/vote")
async def subject_vote(token: str, body: VoteIn, request: Request):
    ctx = request.app.state.acr
    status = await _db(ctx, _vote, ctx, token, body)
    if ctx.inline:
        await ctx.flusher.flush()  # answered once on disk (group commit)
    return {"ok": True, "status": status}
