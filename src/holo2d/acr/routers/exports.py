"""The operator's downloads: a study's votes and its MOS with 95% CI, as CSV."""
from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import Response

from holo2d.acr.db import TEST, TRAINING
from holo2d.acr.deps import DbId, DbSession, get_study, require_operator
from holo2d.acr.export import mos_csv, votes_csv
from holo2d.errors import InputError

__all__ = ["router"]

router = APIRouter(prefix="/op", dependencies=[Depends(require_operator)])


def _csv(session, study_id: int, phase: str, write, what: str) -> Response:
    if phase not in (TRAINING, TEST):
        raise InputError(f"phase {phase!r} is neither 'test' nor 'training'")
    study = get_study(session, study_id)
    text = write(session, study, phase)
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in study.name)
    suffix = "" if phase == TEST else "-training"
    return Response(text, media_type="text/csv; charset=utf-8", headers={
        "content-disposition": f'attachment; filename="{safe}-{what}{suffix}.csv"'})


@router.get("/studies/{study_id}/votes.csv")
def op_votes(study_id: DbId, session: DbSession, phase: str = TEST):
    return _csv(session, study_id, phase, votes_csv, "votes")


@router.get("/studies/{study_id}/mos.csv")
def op_mos(study_id: DbId, session: DbSession, phase: str = TEST):
    return _csv(session, study_id, phase, mos_csv, "mos")
