"""What the ACR web app does, apart from HTTP: studies, subjects, trials, votes.

Every function takes an open SQLAlchemy session and commits what it changes
before it returns, so that the web layer answers only after the database has
the change (a vote is committed before the next image is served).

The ACR procedure is the thesis's (§5.3, after ITU-T P.910): screening (Snellen
chart, Ishihara plates), a training phase, then the test phase; each image is
shown for ``view_s`` seconds, then a mid-grey screen asks for the vote for at
most ``vote_s`` seconds.  A vote arriving after that is refused; a subject who
does not vote gets a *missed* trial (vote NULL).

Choices where the thesis leaves room:

* screening passes when every Snellen line count recorded (left eye, right eye,
  both eyes; left and right are optional) reaches ``snellen_pass`` (8 of 11
  lines = 20/20, §5.3.2) and at least ``ishihara_pass`` of the
  ``ishihara_plates`` plates (17 of 17) were read; a subject who fails still
  takes the test (so the session runs as planned) but is left out of MOS;
* the order is ``random.Random(seed).shuffle`` of the training images, then of
  the test images (sorted by id), with a 62-bit seed drawn per subject by
  :mod:`secrets`; seed and positions are stored, so the order is recorded;
* a trial that was served but not answered (reload, closed browser, server
  restart) is served again, in full, when the subject comes back: the subject
  resumes at the first image without a vote or a recorded miss.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import random
import re
import secrets
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from sqlalchemy import bindparam, delete, func, insert, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from holo2d.acr.db import (DEFAULT_LABELS, MISSED, PENDING, SHOWN, TEST, TRAINING, VOTED,
                           Image, ImageProblem, Study, Subject, Trial, sync_wal)
from holo2d.acr.images import CheckedImage, check_file, stored_problem
from holo2d.errors import InputError

__all__ = ["StudySettings", "Refused", "create_study", "images_from_folder",
           "update_settings", "settings_of", "register_subject", "record_screening",
           "session_ref", "peek_next", "next_trial", "record_vote", "progress", "find_study",
           "record_image_problem", "image_problems", "verify_images", "SessionRef",
           "TrialRef", "LATE_GRACE_S", "SETTINGS_KEYS"]

#: a vote may arrive this long after the vote time (a retry across a server restart)
LATE_GRACE_S = 30.0
#: the study settings the operator edits, in the order the forms show them
SETTINGS_KEYS = ("name", "n_subjects", "view_s", "vote_s", "labels", "snellen_lines",
                 "snellen_pass", "ishihara_plates", "ishihara_pass")
_CODE = re.compile(r"^[A-Za-z0-9_.-]{1,40}$")


class Refused(Exception):
    """A request that is refused and changes nothing; ``status`` is its HTTP code.

    ``reason`` is a short fixed word for a client that acts on it (the subject's
    page stops when its image went on in another tab: ``"shown_elsewhere"``).
    """

    def __init__(self, status: int, message: str, reason: str | None = None):
        super().__init__(message)
        self.status = status
        self.message = message
        self.reason = reason


@dataclass
class StudySettings:
    """What the operator sets for a study (defaults: thesis §5.3)."""

    name: str
    view_s: float = 10.0
    vote_s: float = 10.0
    labels: list = field(default_factory=lambda: list(DEFAULT_LABELS))
    n_subjects: int = 32
    snellen_lines: int = 11
    snellen_pass: int = 8
    ishihara_plates: int = 17
    ishihara_pass: int = 17

    def check(self) -> "StudySettings":
        """Validate every field; raise :class:`InputError` naming the bad one."""
        self.name = (self.name or "").strip()
        if not self.name or len(self.name) > 100 or any(ord(c) < 32 for c in self.name):
            raise InputError("study name must be 1-100 printable characters")
        for key in ("view_s", "vote_s"):
            value = _number(getattr(self, key), key)
            if not 0.05 <= value <= 120:
                raise InputError(f"{key} = {value:g} s is outside 0.05-120 s; the thesis "
                                 "uses 10 s")
            setattr(self, key, value)
        labels = [str(x).strip() for x in (self.labels or [])]
        if len(labels) != 5 or not all(0 < len(x) <= 40 for x in labels):
            raise InputError("the ACR scale needs 5 labels (for votes 5 to 1) of 1-40 "
                             "characters each")
        self.labels = labels
        self.n_subjects = _integer(self.n_subjects, "number of subjects", 1, 10000)
        self.snellen_lines = _integer(self.snellen_lines, "Snellen chart lines", 1, 20)
        self.snellen_pass = _integer(self.snellen_pass, "Snellen pass line", 0,
                                     self.snellen_lines)
        self.ishihara_plates = _integer(self.ishihara_plates, "Ishihara plates", 1, 38)
        self.ishihara_pass = _integer(self.ishihara_pass, "Ishihara plates to pass", 0,
                                      self.ishihara_plates)
        return self


def _number(value, what: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number, not {value!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise InputError(f"{what} must be a finite number")
    return value


def _integer(value, what: str, low: int, high: int) -> int:
    try:
        number = int(str(value).strip())
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a whole number, not {value!r}") from None
    if not low <= number <= high:
        raise InputError(f"{what} = {number} is outside {low}-{high}")
    return number


def images_from_folder(folder) -> tuple[list[CheckedImage], list[CheckedImage]]:
    """Read ``folder/training/*`` and ``folder/test/*`` (hidden files skipped).

    ``training/`` may be absent (no training phase); every other file must be
    an image (:func:`~holo2d.acr.images.check_image`).
    """
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; give a folder with training/ and "
                         "test/ subfolders of images")
    test_dir = folder / "test"
    if not test_dir.is_dir():
        raise InputError(f"{folder} has no test/ subfolder; put the test images in "
                         f"{test_dir} (and the training images in {folder / 'training'})")
    phases = []
    for sub in (folder / "training", test_dir):
        files = sorted(p for p in sub.iterdir()
                       if p.is_file() and not p.name.startswith(".")) if sub.is_dir() else []
        phases.append([check_file(p) for p in files])
    return phases[0], phases[1]


def create_study(session: Session, data_dir, settings: StudySettings,
                 training: list[CheckedImage], test: list[CheckedImage]) -> Study:
    """Store the images under ``data_dir`` and the study in the database."""
    settings.check()
    if not test:
        raise InputError("a study needs at least one test image")
    for phase, images in ((TRAINING, training), (TEST, test)):
        seen = set()
        for im in images:
            if im.name in seen:
                raise InputError(f"{phase} image name {im.name!r} appears twice; "
                                 "rename one of the files")
            seen.add(im.name)
    if _name_taken(session, settings.name):
        raise _name_exists(settings.name)
    data_dir = Path(data_dir)
    storage = f"studies/{secrets.token_hex(8)}"
    root = data_dir / storage
    study = Study(name=settings.name, created_at=time.time(), storage=storage,
                  view_s=settings.view_s, vote_s=settings.vote_s, labels=settings.labels,
                  n_subjects=settings.n_subjects, snellen_lines=settings.snellen_lines,
                  snellen_pass=settings.snellen_pass,
                  ishihara_plates=settings.ishihara_plates,
                  ishihara_pass=settings.ishihara_pass)
    try:
        for phase, images in ((TRAINING, training), (TEST, test)):
            (root / phase).mkdir(parents=True, exist_ok=True)
            for i, im in enumerate(images):
                rel = f"{storage}/{phase}/{i:04d}{im.suffix}"
                _copy_checked(im, data_dir / rel)
                study.images.append(Image(phase=phase, name=im.name, path=rel,
                                          media_type=im.media_type, sha256=im.sha256,
                                          width=im.width, height=im.height))
        session.add(study)
        session.commit()
    except IntegrityError:  # the same name, created at the same time by another request
        session.rollback()
        shutil.rmtree(root, ignore_errors=True)
        raise _name_exists(settings.name) from None
    except BaseException:
        session.rollback()
        shutil.rmtree(root, ignore_errors=True)
        raise
    return study


def _name_taken(session: Session, name: str, other_than: int | None = None) -> bool:
    query = select(Study.id).where(Study.name == name)
    if other_than is not None:
        query = query.where(Study.id != other_than)
    return session.scalar(query) is not None


def _name_exists(name: str) -> InputError:
    return InputError(f"a study named {name!r} exists; choose another name")


def _copy_checked(im: CheckedImage, target: Path) -> None:
    """Copy a checked image's file, refusing it if it changed since it was checked."""
    digest = hashlib.sha256()
    with open(im.source, "rb") as src, open(target, "wb") as dst:
        while chunk := src.read(1 << 20):
            digest.update(chunk)
            dst.write(chunk)
        dst.flush()
        os.fsync(dst.fileno())
    if digest.hexdigest() != im.sha256:
        raise InputError(f"{im.name} changed while the study was created; try again")


def _has_subjects(session: Session, study: Study) -> bool:
    return session.scalar(select(func.count(Subject.id))
                          .where(Subject.study_id == study.id)) > 0


def settings_of(study) -> dict:
    """The operator-editable settings of a Study (or StudySettings), as plain values."""
    return {k: (list(getattr(study, k)) if k == "labels" else getattr(study, k))
            for k in SETTINGS_KEYS}


def _stale(shown: dict, current: dict) -> list[str]:
    """``key: shown -> now`` for every setting that differs from what the form showed."""
    def same(a, b):
        if isinstance(b, float):
            try:
                return float(a) == b
            except (TypeError, ValueError):
                return False
        return a == b

    return [f"{k} {shown.get(k)!r} -> {current[k]!r}" for k in SETTINGS_KEYS
            if not same(shown.get(k), current[k])]


def update_settings(session: Session, study: Study, settings: StudySettings,
                    shown: dict) -> Study:
    """Change a study's settings; once a subject is registered only the subject count.

    ``shown`` is :func:`settings_of` the study as the operator's form showed
    it: when the study's settings have changed since (another operator saved
    first), nothing is saved and :class:`Refused` (409) says what changed.
    The caller locks the study's row (``with_for_update``) or the database.
    """
    settings.check()
    changed_meanwhile = _stale(shown, settings_of(study))
    if changed_meanwhile:
        raise Refused(409, "the settings were changed since this page was loaded ("
                      + "; ".join(changed_meanwhile) + "); nothing was saved. The form "
                      "shows your values: check them against the new settings and save "
                      "again, or reload the page")
    if _has_subjects(session, study):
        fixed = ("view_s", "vote_s", "labels", "snellen_lines", "snellen_pass",
                 "ishihara_plates", "ishihara_pass")
        changed = [k for k in fixed if getattr(settings, k) != getattr(study, k)]
        if changed or settings.name != study.name:
            raise InputError("subjects are registered: only the number of subjects can "
                             f"change now (not {', '.join(changed) or 'the name'}); "
                             "create a new study for other settings")
        count = session.scalar(select(func.count(Subject.id))
                               .where(Subject.study_id == study.id))
        if settings.n_subjects < count:
            raise InputError(f"{count} subjects are registered; the number of subjects "
                             "cannot be lower")
    elif settings.name != study.name and _name_taken(session, settings.name, study.id):
        raise _name_exists(settings.name)
    for key in SETTINGS_KEYS:
        setattr(study, key, getattr(settings, key))
    try:
        session.commit()
    except IntegrityError:
        session.rollback()
        raise _name_exists(settings.name) from None
    return study


def _screening(study: Study, snellen_left, snellen_right, snellen_both, ishihara_read):
    def line(value, what, required):
        if value is None or str(value).strip() == "":
            if required:
                raise InputError(f"{what}: enter the number of Snellen lines read")
            return None
        return _integer(value, what, 0, study.snellen_lines)

    return dict(snellen_left=line(snellen_left, "Snellen, left eye", False),
                snellen_right=line(snellen_right, "Snellen, right eye", False),
                snellen_both=line(snellen_both, "Snellen, both eyes", True),
                ishihara_read=_integer(ishihara_read, "Ishihara plates read", 0,
                                       study.ishihara_plates))


def register_subject(session: Session, study: Study, code: str, *, snellen_left=None,
                     snellen_right=None, snellen_both=None, ishihara_read=None) -> Subject:
    """Register a subject with screening results, a secret token and a random order."""
    code = (code or "").strip()
    if not _CODE.match(code):
        raise InputError(f"subject code {code!r} must be 1-40 letters, digits, '.', '_' "
                         "or '-' (no names: keep subjects anonymous)")
    screening = _screening(study, snellen_left, snellen_right, snellen_both, ishihara_read)
    count = session.scalar(select(func.count(Subject.id)).where(Subject.study_id == study.id))
    if count >= study.n_subjects:
        raise InputError(f"the study has its {study.n_subjects} subjects; raise the "
                         "number of subjects in the study settings to add more")
    seed = secrets.randbits(62)
    subject = Subject(study_id=study.id, code=code, token=secrets.token_urlsafe(32),
                      seed=seed, registered_at=time.time(), **screening)
    rng = random.Random(seed)
    position = 0
    for phase in (TRAINING, TEST):
        images = sorted((im for im in study.images if im.phase == phase), key=lambda i: i.id)
        rng.shuffle(images)
        for im in images:
            subject.trials.append(Trial(image_id=im.id, phase=phase, position=position,
                                        status=PENDING, shows=0))
            position += 1
    session.add(subject)
    try:
        session.commit()
    except IntegrityError:
        session.rollback()
        raise InputError(f"subject code {code!r} is already registered in this study; "
                         "choose another code") from None
    return subject


def record_screening(session: Session, subject: Subject, *, snellen_left=None,
                     snellen_right=None, snellen_both=None, ishihara_read=None) -> Subject:
    """Correct a subject's screening results (this can change who is excluded)."""
    for key, value in _screening(subject.study, snellen_left, snellen_right, snellen_both,
                                 ishihara_read).items():
        setattr(subject, key, value)
    session.commit()
    return subject


class SessionRef(NamedTuple):
    """What the subject's requests need of a subject and its study (one query)."""

    subject_id: int
    started_at: float | None
    finished_at: float | None
    view_s: float
    vote_s: float


class TrialRef(NamedTuple):
    """The trial served to a subject."""

    id: int
    image_id: int
    phase: str
    position: int
    shows: int
    shown_at: float | None


_TRIAL_COLUMNS = (Trial.id, Trial.image_id, Trial.phase, Trial.position, Trial.shows,
                  Trial.shown_at)
_UNANSWERED = (PENDING, SHOWN)
# the subjects' requests run these few statements many times: built once
_SELECT_REF = (select(Subject.id, Subject.started_at, Subject.finished_at, Study.view_s,
                      Study.vote_s)
               .join(Study, Study.id == Subject.study_id)
               .where(Subject.token == bindparam("b_token")))
_SELECT_NEXT = (select(*_TRIAL_COLUMNS)
                .where(Trial.subject_id == bindparam("b_subject"),
                       Trial.status.in_(_UNANSWERED))
                .order_by(Trial.position).limit(1))
_MARK_SHOWN = (update(Trial)
               .where(Trial.id == bindparam("b_trial"), Trial.status.in_(_UNANSWERED),
                      Trial.shows == bindparam("b_shows"))
               .values(status=SHOWN, shown_at=bindparam("b_now"),
                       shows=bindparam("b_new_shows")))
_MARK_STARTED = (update(Subject)
                 .where(Subject.id == bindparam("b_subject"), Subject.started_at.is_(None))
                 .values(started_at=bindparam("b_now")))
_MARK_FINISHED = (update(Subject)
                  .where(Subject.id == bindparam("b_subject"), Subject.finished_at.is_(None))
                  .values(finished_at=bindparam("b_now")))
_SELECT_TRIAL = (select(Trial.subject_id, Trial.image_id, Trial.status, Trial.shows,
                        Trial.shown_at)
                 .where(Trial.id == bindparam("b_trial")))
_ANSWER = (update(Trial)
           .where(Trial.id == bindparam("b_trial"), Trial.status == SHOWN,
                  Trial.shows == bindparam("b_shows"))
           .values(status=bindparam("b_status"), vote=bindparam("b_vote"),
                   answered_at=bindparam("b_now")))


def session_ref(conn, token: str) -> SessionRef | None:
    """The subject whose secret session token is ``token`` (None if there is none).

    ``conn`` is a SQLAlchemy Connection or Session (so are the next two functions').
    """
    row = conn.execute(_SELECT_REF, {"b_token": token}).first()
    return None if row is None else SessionRef(*row)


def peek_next(conn, ref: SessionRef) -> TrialRef | None:
    """The subject's first unanswered trial, not marked shown; None when done."""
    row = conn.execute(_SELECT_NEXT, {"b_subject": ref.subject_id}).first()
    return None if row is None else TrialRef(*row)


_UNKNOWN = object()


def next_trial(conn, ref: SessionRef, now: float | None = None, *,
               lock=contextlib.nullcontext(), upcoming=_UNKNOWN) -> TrialRef | None:
    """Serve the subject's first unanswered trial (marked shown now); None when done.

    ``lock`` (the app's writer lock) is held while writing only.  ``upcoming``:
    what :func:`peek_next` just gave on this connection (saves the first query).
    """
    for _ in range(5):
        now = time.time() if now is None else now
        if upcoming is _UNKNOWN:
            row = conn.execute(_SELECT_NEXT, {"b_subject": ref.subject_id}).first()
        else:
            row, upcoming = upcoming, _UNKNOWN
        if row is None:
            if ref.finished_at is None:
                with lock:
                    conn.execute(_MARK_FINISHED, {"b_subject": ref.subject_id, "b_now": now})
                    conn.commit()
            return None
        trial = row if isinstance(row, TrialRef) else TrialRef(*row)
        with lock:
            result = conn.execute(_MARK_SHOWN, {"b_trial": trial.id, "b_shows": trial.shows,
                                                "b_now": now, "b_new_shows": trial.shows + 1})
            if result.rowcount == 1:
                if ref.started_at is None:
                    conn.execute(_MARK_STARTED, {"b_subject": ref.subject_id, "b_now": now})
                conn.commit()
                return trial._replace(shows=trial.shows + 1, shown_at=now)
            conn.rollback()  # answered or served by a concurrent request: look again
        now = None
    raise Refused(409, "the session changed under this request; reload the page")


def record_vote(conn, ref: SessionRef, trial_id: int, image_id: int,
                vote: int | None, now: float | None = None, *, show: int,
                lock=contextlib.nullcontext(), sync: bool = True) -> str:
    """Record ``vote`` (1-5, or None for a missed vote) for the trial being shown.

    ``show`` is the trial's show count that :func:`next_trial` gave the page
    that votes (``TrialRef.shows``).  Returns the trial's new status (``voted``
    or ``missed``).  Refused (and nothing changed) when the trial is not this
    subject's (404), names another image, is not the one on screen, was
    answered already, was shown again since (in another tab or window), or
    the vote comes during the view time or after the vote time (409).  When it returns, the
    vote is committed and on disk (with ``sync=False`` committed only: the
    caller then runs :func:`~holo2d.acr.db.sync_wal`).  ``lock`` (the app's
    writer lock) is held for the conditional update and its commit only.
    """
    now = time.time() if now is None else now
    if vote is not None and (isinstance(vote, bool) or not isinstance(vote, int)
                             or not 1 <= vote <= 5):
        raise Refused(422, f"vote {vote!r} is not one of 1, 2, 3, 4, 5")
    row = conn.execute(_SELECT_TRIAL, {"b_trial": trial_id}).first()
    if row is None or row.subject_id != ref.subject_id:
        raise Refused(404, "no such trial in this session")
    if row.image_id != image_id:
        raise Refused(409, "the vote names another image than the one shown")
    if row.status in (VOTED, MISSED):
        raise Refused(409, "this image has been answered already")
    if row.status != SHOWN:
        raise Refused(409, "this image has not been shown yet")
    if row.shows != show:
        raise Refused(409, "this image was shown again in another tab or window since; "
                      "this vote does not count: vote there", reason="shown_elsewhere")
    elapsed = now - row.shown_at
    if elapsed < ref.view_s * 0.95 - 0.05:
        raise Refused(409, "the view time is not over: vote on the grey screen")
    if elapsed > ref.view_s + ref.vote_s + LATE_GRACE_S:
        raise Refused(409, "the vote time is over; the image will be shown again")
    status = VOTED if vote is not None else MISSED
    with lock:
        result = conn.execute(_ANSWER, {"b_trial": trial_id, "b_shows": show,
                                        "b_status": status, "b_vote": vote, "b_now": now})
        if result.rowcount != 1:
            conn.rollback()
            raise Refused(409, "this image was answered or shown again meanwhile")
        conn.commit()
    if sync:
        sync_wal(conn)  # outside the lock: concurrent votes share the flush
    return status


def progress(session: Session, study: Study) -> list[dict]:
    """Per subject: screening, answered / total per phase, misses, last activity, state."""
    counts = {}
    rows = session.execute(
        select(Trial.subject_id, Trial.phase, Trial.status, func.count(Trial.id),
               func.sum(Trial.shows), func.max(Trial.shown_at), func.max(Trial.answered_at))
        .join(Subject, Subject.id == Trial.subject_id)
        .where(Subject.study_id == study.id)
        .group_by(Trial.subject_id, Trial.phase, Trial.status))
    for subject_id, phase, status, n, shows, shown_at, answered_at in rows:
        c = counts.setdefault(subject_id, {"training": [0, 0], "test": [0, 0],
                                           "missed": 0, "reshown": 0, "seen_at": None})
        c["seen_at"] = max([t for t in (c["seen_at"], shown_at, answered_at) if t],
                           default=None)
        c[phase][1] += n
        if status in (VOTED, MISSED):
            c[phase][0] += n
        if status == MISSED:
            c["missed"] += n
        c["reshown"] += max(0, (shows or 0) - (n if status != PENDING else 0))
    out = []
    for s in study.subjects:
        c = counts.get(s.id, {"training": [0, 0], "test": [0, 0], "missed": 0,
                              "reshown": 0, "seen_at": None})
        done = c["training"][0] + c["test"][0]
        total = c["training"][1] + c["test"][1]
        state = ("finished" if done == total else
                 "in progress" if s.started_at is not None else "not started")
        out.append(dict(subject=s, passed=s.screening_passed(study), training=c["training"],
                        test=c["test"], missed=c["missed"], reshown=c["reshown"],
                        seen_at=c["seen_at"], state=state))
    return out


def find_study(session: Session, key: str | None) -> Study:
    """The study named ``key`` (or with id ``key``); the only one when ``key`` is None."""
    studies = session.scalars(select(Study).order_by(Study.id)).all()
    if key is None:
        if len(studies) == 1:
            return studies[0]
        names = ", ".join(repr(s.name) for s in studies) or "none"
        raise InputError(f"choose the study with --study NAME (studies: {names})")
    for s in studies:
        if s.name == key or str(s.id) == str(key).strip():
            return s
    names = ", ".join(repr(s.name) for s in studies) or "none"
    raise InputError(f"no study {key!r} in the database (studies: {names})")


def record_image_problem(conn, image_id: int, problem: str | None, now: float | None = None,
                         *, lock=contextlib.nullcontext()) -> None:
    """Store (or, with ``problem`` None, clear) what is wrong with an image's file."""
    with lock:
        conn.execute(delete(ImageProblem).where(ImageProblem.image_id == image_id))
        if problem is not None:
            conn.execute(insert(ImageProblem).values(
                image_id=image_id, problem=problem[:300],
                found_at=time.time() if now is None else now))
        conn.commit()


def image_problems(session: Session, study: Study) -> list[tuple[Image, str, float]]:
    """``(image, problem, found_at)`` of the study's images whose files were found bad."""
    rows = session.execute(
        select(Image, ImageProblem.problem, ImageProblem.found_at)
        .join(ImageProblem, ImageProblem.image_id == Image.id)
        .where(Image.study_id == study.id).order_by(Image.phase, Image.name))
    return [tuple(r) for r in rows]


def verify_images(session: Session, data_dir, study: Study, *,
                  lock=contextlib.nullcontext()) -> list[tuple[Image, str | None]]:
    """Check every image file of ``study`` against its SHA-256; store what is found.

    Returns ``(image, problem or None)`` per image, in the study's order.
    """
    out = []
    for image in study.images:
        problem = stored_problem(Path(data_dir) / image.path, image.sha256)
        record_image_problem(session, image.id, problem, lock=lock)
        out.append((image, problem))
    return out
