"""Exports of a study: the raw votes (for ``holo2d study``) and MOS with 95% CI.

Votes CSV, header ``subject,image,vote,excluded``: one row per answered trial
(in each subject's presentation order), ``vote`` 1 (Bad) ... 5 (Excellent) or
empty for a missed vote, ``excluded`` 1 when the subject failed the screening
(Snellen / Ishihara, thesis §5.3.2).  Nothing is left out of this file.

MOS CSV, header ``image,n,mos,ci95_low,ci95_high``: per image (sorted by name),
over the votes of the subjects who passed the screening, missed votes left out:
``n`` votes, MOS on the 0-4 scale (vote - 1, SPEC §7), and the Student-t 95%
confidence interval ``mos -/+ t(0.975, n-1) * s / sqrt(n)`` (sample standard
deviation ``s``).  Empty fields where they are undefined (no vote; one vote has
no interval).

Both files are safe to open in a spreadsheet: a text cell (an image name, a
subject code) that begins with ``=``, ``+``, ``-``, ``@``, a tab or a carriage
return, which a spreadsheet would run as a formula, is written with a leading
``'`` (OWASP's advice on CSV injection); numbers are written as numbers.
"""
from __future__ import annotations

import csv
import io
import math

from sqlalchemy import select
from sqlalchemy.orm import Session

from holo2d.acr.db import MISSED, TEST, VOTED, Image, Study, Subject, Trial

__all__ = ["vote_rows", "mos_rows", "votes_csv", "mos_csv", "mos", "safe_cell"]

_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def safe_cell(text: str) -> str:
    """``text`` for a CSV cell that no spreadsheet runs as a formula (a leading ``'``)."""
    return "'" + text if text.startswith(_FORMULA_START) else text


def vote_rows(session: Session, study: Study, phase: str = TEST) -> list[tuple]:
    """``(subject, image, vote or None, excluded)`` for every answered trial."""
    subjects = {s.id: s for s in study.subjects}
    rows = session.execute(
        select(Trial.subject_id, Image.name, Trial.vote)
        .join(Image, Image.id == Trial.image_id)
        .join(Subject, Subject.id == Trial.subject_id)
        .where(Subject.study_id == study.id, Trial.phase == phase,
               Trial.status.in_((VOTED, MISSED)))
        .order_by(Subject.code, Trial.position))
    return [(subjects[sid].code, name, vote, int(not subjects[sid].screening_passed(study)))
            for sid, name, vote in rows]


def mos(votes) -> tuple[int, float | None, float | None, float | None]:
    """``(n, mos, ci95_low, ci95_high)`` of 1-5 votes, MOS on the 0-4 scale."""
    scores = [v - 1 for v in votes]
    n = len(scores)
    if n == 0:
        return 0, None, None, None
    mean = sum(scores) / n
    if n == 1:
        return 1, mean, None, None
    from scipy.stats import t

    sd = math.sqrt(sum((x - mean) ** 2 for x in scores) / (n - 1))
    half = float(t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return n, mean, mean - half, mean + half


def mos_rows(session: Session, study: Study, phase: str = TEST) -> list[tuple]:
    """``(image, n, mos, ci95_low, ci95_high)`` per image of ``phase``, by name."""
    votes = {im.name: [] for im in study.images if im.phase == phase}
    for _, name, vote, excluded in vote_rows(session, study, phase):
        if vote is not None and not excluded:
            votes[name].append(vote)
    return [(name, *mos(v)) for name, v in sorted(votes.items())]


def _fmt(x) -> str:
    return "" if x is None else f"{x:.4f}"


def votes_csv(session: Session, study: Study, phase: str = TEST) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["subject", "image", "vote", "excluded"])
    for code, name, vote, excluded in vote_rows(session, study, phase):
        writer.writerow([safe_cell(code), safe_cell(name), "" if vote is None else vote,
                         excluded])
    return buf.getvalue()


def mos_csv(session: Session, study: Study, phase: str = TEST) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["image", "n", "mos", "ci95_low", "ci95_high"])
    for name, n, m, lo, hi in mos_rows(session, study, phase):
        writer.writerow([safe_cell(name), n, _fmt(m), _fmt(lo), _fmt(hi)])
    return buf.getvalue()
