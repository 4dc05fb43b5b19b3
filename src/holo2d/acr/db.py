"""The ACR test's database: SQLAlchemy 2 models and the engine.

One database holds any number of studies.  A study owns its images (training
and test phase), its subjects and, for each subject, one trial per image in the
subject's own random order (thesis §5.3.3-5.3.4).  A trial is ``pending``, then
``shown`` (the image is on the subject's screen), then ``voted`` or ``missed``
(the vote time ran out); votes are 1 (Bad) ... 5 (Excellent), a missed vote is
NULL, never invented.

SQLite is the default store, opened in WAL mode: a committed transaction
survives a killed server.  By default commits use ``synchronous=FULL`` (the WAL
is flushed to disk before the commit returns).  The web app runs the subjects'
frequent writes on a second engine with ``synchronous=NORMAL``, under its writer
lock, and makes each vote power-cut safe by a flush of the WAL file *outside*
that lock before answering it (:class:`WalFlusher`: one flusher thread, so that
concurrent votes share a disk flush instead of queueing one flush each; "image
shown" marks are not flushed: losing one to a power cut means the image is
shown again).
Any SQLAlchemy URL works, e.g. ``postgresql+psycopg://user:pw@host/acr`` for a
lab that keeps its data on a PostgreSQL server (the driver is then needed).
The code uses only portable SQL: a vote is one conditional ``UPDATE`` whose row
count tells whether it was accepted, which is atomic on every database.
"""
from __future__ import annotations

import functools
import os
from pathlib import Path

from sqlalchemy import (JSON, BigInteger, Float, ForeignKey, Integer, String,
                        UniqueConstraint, create_engine, event)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, NoSuchModuleError
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship, sessionmaker

from holo2d.errors import InputError

__all__ = ["Base", "Study", "Image", "ImageProblem", "Subject", "Trial", "make_engine", "init_db",
           "session_factory", "default_db_url", "sync_wal", "WalFlusher",
           "start_checkpointer", "PENDING", "SHOWN", "VOTED", "MISSED", "TRAINING", "TEST",
           "DEFAULT_LABELS"]

PENDING, SHOWN, VOTED, MISSED = "pending", "shown", "voted", "missed"
TRAINING, TEST = "training", "test"
#: labels of votes 5, 4, 3, 2, 1 (thesis Fig. 5.4, ITU-T P.910 ACR)
DEFAULT_LABELS = ("Excellent", "Good", "Fair", "Poor", "Bad")


class Base(DeclarativeBase):
    pass


class Study(Base):
    """A subjective test: its images, timings, scale labels and screening rules."""

    __tablename__ = "acr_study"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    created_at: Mapped[float] = mapped_column(Float)
    #: folder of the study's image files, relative to the data directory
    storage: Mapped[str] = mapped_column(String(200))
    view_s: Mapped[float] = mapped_column(Float, default=10.0)
    vote_s: Mapped[float] = mapped_column(Float, default=10.0)
    #: labels of votes 5 .. 1
    labels: Mapped[list] = mapped_column(JSON)
    n_subjects: Mapped[int] = mapped_column(Integer, default=32)
    #: Snellen chart lines (11) and the lines a subject must read to pass (8, thesis §5.3.2)
    snellen_lines: Mapped[int] = mapped_column(Integer, default=11)
    snellen_pass: Mapped[int] = mapped_column(Integer, default=8)
    #: Ishihara plates shown (17 of the 24-plate test) and plates to read to pass (all)
    ishihara_plates: Mapped[int] = mapped_column(Integer, default=17)
    ishihara_pass: Mapped[int] = mapped_column(Integer, default=17)

    images: Mapped[list["Image"]] = relationship(back_populates="study",
                                                 order_by="Image.id")
    subjects: Mapped[list["Subject"]] = relationship(back_populates="study",
                                                     order_by="Subject.id")


class Image(Base):
    """One stimulus of a study; ``name`` is the file name the exports use."""

    __tablename__ = "acr_image"
    __table_args__ = (UniqueConstraint("study_id", "phase", "name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("acr_study.id"), index=True)
    phase: Mapped[str] = mapped_column(String(10))
    name: Mapped[str] = mapped_column(String(200))
    #: file path relative to the data directory
    path: Mapped[str] = mapped_column(String(300))
    media_type: Mapped[str] = mapped_column(String(40))
    sha256: Mapped[str] = mapped_column(String(64))
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)

    study: Mapped[Study] = relationship(back_populates="images")


class ImageProblem(Base):
    """A stored image file found missing or changed (its SHA-256 differs) on disk.

    Written when a subject's page asks for the image, or when the operator
    verifies a study's files; removed when a later check finds the file intact.
    A table of its own, so that databases made before it keep working.
    """

    __tablename__ = "acr_image_problem"

    image_id: Mapped[int] = mapped_column(ForeignKey("acr_image.id"), primary_key=True)
    problem: Mapped[str] = mapped_column(String(300))
    found_at: Mapped[float] = mapped_column(Float)

    image: Mapped[Image] = relationship()


class Subject(Base):
    """A test subject: screening results, random seed and secret session token."""

    __tablename__ = "acr_subject"
    __table_args__ = (UniqueConstraint("study_id", "code"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("acr_study.id"), index=True)
    code: Mapped[str] = mapped_column(String(40))
    token: Mapped[str] = mapped_column(String(64), unique=True)
    seed: Mapped[int] = mapped_column(BigInteger)
    #: Snellen lines read correctly with the left eye, the right eye, both eyes
    snellen_left: Mapped[int | None] = mapped_column(Integer, nullable=True)
    snellen_right: Mapped[int | None] = mapped_column(Integer, nullable=True)
    snellen_both: Mapped[int] = mapped_column(Integer)
    ishihara_read: Mapped[int] = mapped_column(Integer)
    registered_at: Mapped[float] = mapped_column(Float)
    started_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)

    study: Mapped[Study] = relationship(back_populates="subjects")
    trials: Mapped[list["Trial"]] = relationship(back_populates="subject",
                                                 order_by="Trial.position")

    def screening_passed(self, study: Study) -> bool:
        """True when every Snellen line recorded and the Ishihara count reach the pass marks."""
        lines = [v for v in (self.snellen_left, self.snellen_right, self.snellen_both)
                 if v is not None]
        return (all(v >= study.snellen_pass for v in lines)
                and self.ishihara_read >= study.ishihara_pass)


class Trial(Base):
    """One image of one subject's sequence, at ``position`` (0 = first shown)."""

    __tablename__ = "acr_trial"
    __table_args__ = (UniqueConstraint("subject_id", "position"),
                      UniqueConstraint("subject_id", "image_id"))

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    subject_id: Mapped[int] = mapped_column(ForeignKey("acr_subject.id"), index=True)
    image_id: Mapped[int] = mapped_column(ForeignKey("acr_image.id"))
    phase: Mapped[str] = mapped_column(String(10))
    position: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(10), default=PENDING)
    #: server time (Unix seconds) when the image was last served for viewing
    shown_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: how often it was served (more than once after a reload or restart)
    shows: Mapped[int] = mapped_column(Integer, default=0)
    vote: Mapped[int | None] = mapped_column(Integer, nullable=True)
    answered_at: Mapped[float | None] = mapped_column(Float, nullable=True)

    subject: Mapped[Subject] = relationship(back_populates="trials")
    image: Mapped[Image] = relationship()


def default_db_url(data_dir) -> str:
    """The SQLite database inside the data directory."""
    return f"sqlite:///{Path(data_dir).resolve() / 'acr.sqlite3'}"


def _sqlite_pragmas(synchronous, dbapi_connection, connection_record):
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA synchronous={synchronous}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=30000")
        # the server checkpoints in a background thread (start_checkpointer); this is
        # only the backstop, so that a commit on the request path rarely checkpoints
        cursor.execute("PRAGMA wal_autocheckpoint=10000")
    finally:
        cursor.close()


def _engine_of(bind):
    """The engine behind a Session, a Connection or an Engine."""
    if hasattr(bind, "get_bind"):
        bind = bind.get_bind()
    return getattr(bind, "engine", bind)


def sync_wal(bind) -> None:
    """On SQLite, flush the WAL file to disk: what was committed is power-cut safe.

    ``bind``: a Session, a Connection or an Engine.

    Frames that a checkpoint moved on to the database file are safe already
    (the checkpoint flushes it); other databases flush at commit themselves.
    """
    bind = _engine_of(bind)  # a Session, a Connection or an Engine
    if bind.dialect.name != "sqlite":
        return
    try:
        fd = os.open(f"{bind.url.database}-wal", os.O_RDONLY)
    except FileNotFoundError:
        return
    try:
        # data and the size, not the times: the WAL is mostly rewritten in place
        # (the server checkpoints every second), so this rarely needs the journal
        getattr(os, "fdatasync", os.fsync)(fd)
    finally:
        os.close(fd)


class WalFlusher:
    """Group commit for SQLite: one thread flushes the WAL for all votes waiting.

    ``await flusher.flush()`` after a commit returns once a flush that began
    after the call has finished, i.e. once that commit is on disk.  Votes that
    arrive while a flush runs share the next one: at most one flush is in
    flight, instead of one per vote queueing at the disk.
    """

    def __init__(self, engine: Engine):
        import threading

        self.engine = engine
        self._cond = threading.Condition()
        self._waiters = []
        self._thread = None
        self._stopped = False

    async def flush(self) -> None:
        import asyncio
        import threading

        loop = asyncio.get_running_loop()
        future = loop.create_future()
        with self._cond:
            if self._stopped:
                raise RuntimeError("the WAL flusher is stopped")
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, daemon=True,
                                                name="holo2d-acr-flush")
                self._thread.start()
            self._waiters.append((loop, future))
            self._cond.notify()
        await future

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._waiters and not self._stopped:
                    self._cond.wait()
                if not self._waiters:
                    return
                batch, self._waiters = self._waiters, []
            error = None
            try:
                sync_wal(self.engine)
            except OSError as exc:
                error = exc
            for loop, future in batch:
                try:
                    loop.call_soon_threadsafe(_resolve, future, error)
                except RuntimeError:  # the event loop is closed
                    pass

    def stop(self) -> None:
        """Flush what waits, then end the thread."""
        with self._cond:
            self._stopped = True
            self._cond.notify()
            thread = self._thread
        if thread is not None:
            thread.join(10)


def _resolve(future, error) -> None:
    if not future.done():
        if error is None:
            future.set_result(None)
        else:
            future.set_exception(error)


def start_checkpointer(engine: Engine, interval: float = 1.0):
    """On SQLite, checkpoint the WAL every ``interval`` s in a daemon thread.

    A PASSIVE checkpoint blocks neither readers nor writers; done here it keeps
    the checkpoints' disk flushes off the requests.  Returns a function that
    stops the thread (a no-op for other databases).
    """
    import threading

    if engine.dialect.name != "sqlite":
        return lambda: None
    stop = threading.Event()

    def run():
        while not stop.wait(interval):
            try:
                with engine.connect() as conn:
                    conn.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)")
            except Exception:  # a busy or closing database: try again later
                pass

    thread = threading.Thread(target=run, name="holo2d-acr-checkpoint", daemon=True)
    thread.start()

    def stopper():
        stop.set()
        thread.join(5)

    return stopper


def make_engine(url: str, *, synchronous: str = "FULL") -> Engine:
    """An engine for ``url``; SQLite files are opened in WAL mode.

    ``synchronous`` (SQLite only): ``"FULL"`` flushes the WAL at each commit,
    ``"NORMAL"`` leaves that to the caller (:func:`sync_wal`) or the checkpoints.

    Raises :class:`~holo2d.errors.InputError` for a URL that cannot be parsed
    or whose driver is not installed.
    """
    try:
        parsed = make_url(url)
    except ArgumentError:
        raise InputError(f"--db {url!r} is not a database URL; use e.g. "
                         "sqlite:///acr.sqlite3 or postgresql+psycopg://user@host/acr") from None
    kwargs = {}
    if parsed.get_backend_name() == "sqlite":
        database = parsed.database or ""
        if database in ("", ":memory:") or database.startswith("file:"):
            raise InputError("--db must name an SQLite file (an in-memory database loses "
                             "the votes); use e.g. sqlite:///acr.sqlite3")
        parent = Path(database).expanduser().resolve().parent
        if not parent.is_dir():
            raise InputError(f"--db: folder {parent} does not exist; create it or "
                             "choose another path")
        kwargs.update(connect_args={"check_same_thread": False, "timeout": 30},
                      pool_size=8, max_overflow=56, pool_timeout=30)
    else:
        kwargs.update(pool_pre_ping=True, pool_size=8, max_overflow=32)
    try:
        engine = create_engine(parsed, **kwargs)
    except (NoSuchModuleError, ImportError) as exc:
        raise InputError(f"--db {parsed.drivername}: the database driver is not installed "
                         f"({exc}); pip install it, e.g. 'psycopg[binary]' for PostgreSQL"
                         ) from None
    if parsed.get_backend_name() == "sqlite":
        if synchronous not in ("FULL", "NORMAL"):
            raise ValueError(f"synchronous={synchronous!r} is neither FULL nor NORMAL")
        event.listen(engine, "connect", functools.partial(_sqlite_pragmas, synchronous))
    return engine


def init_db(engine: Engine) -> None:
    """Create the tables that do not exist yet (an existing database is kept)."""
    Base.metadata.create_all(engine)


def session_factory(engine: Engine) -> sessionmaker:
    """Sessions that keep loaded objects usable after commit."""
    return sessionmaker(engine, expire_on_commit=False)
