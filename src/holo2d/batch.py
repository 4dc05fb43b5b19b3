"""``holo2d batch``: the extraction of many raws on dask.distributed, resumable.

One task per input file (a still raw or a whole holoscopic video) runs the
``holo2d extract`` command's own function on a Dask worker, with the batch's
extract options (a video goes through its resumable
:func:`holo2d.sequence.extract_sequence`), so a raw's outputs are those of
``holo2d extract RAW -o OUT/<its path>``.  Dask schedules, retries the tasks
of a worker that died and reports progress; holo2d adds what a dataset needs
around it:

* **inputs** are files, folders (walked recursively for raws and videos) and
  glob patterns; an output mirrors its input's path below the folder it was
  found in (``DS/plane/raw.png`` -> ``OUT/plane/raw.png``);
* **camera:** ``--camera`` for all; otherwise a ``<stem>.toml``, or else a
  ``camera.toml``, beside a raw is its camera; otherwise its grid is detected;
* **shared filesystem:** workers read the inputs and write the outputs
  themselves, at the same absolute paths as the client; only small records
  (status, time, camera) travel back.  Before any work every worker is asked
  to find a file the client wrote into OUT (:func:`_probe`);
* **atomic outputs:** every file goes through a temporary name and a rename
  (:func:`holo2d.io.write_image`), the stale temporary files of a killed task
  are removed by its retry and by the client at the end;
* **the manifest** ``OUT/batch.json`` records for each input its status
  (``done`` / ``skipped`` / ``error`` with the one-line error), time, camera,
  settings and key;
* **resuming:** the key is a SHA-256 of the input's content, the settings, the
  camera file's content and the holo2d version.  A rerun skips an input whose
  recorded key is unchanged and whose outputs exist: on the client, without
  reading the input, when its size and modification time are those recorded;
  otherwise the worker hashes the content and skips it when the key is the same.

See ``docs/batch.md`` for the cluster set-up and the 100k-capture plan.
"""
from __future__ import annotations

import contextlib
import fnmatch
import glob
import hashlib
import itertools
import json
import logging
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import click

from holo2d import __version__
from holo2d.cli import common_options
from holo2d.errors import InputError
from holo2d.io import READ_SUFFIXES, WRITE_SUFFIXES, atomic_write, tagged_path
from holo2d.methods import DEFAULT
from holo2d.video import VIDEO_SUFFIXES

__all__ = ["MANIFEST", "BatchJob", "BatchResult", "Found", "Manifest", "Settings", "batch_command",
           "find_inputs", "input_key", "plan_jobs", "run_batch", "run_task", "settings_from_args",
           "settings_id"]

log = logging.getLogger("holo2d")

#: the manifest of a batch, in OUT
MANIFEST = "batch.json"
#: the file the client writes into OUT for the workers to find (shared filesystem check)
PROBE = ".holo2d-batch-probe"
#: seconds between two writes of the manifest while a batch runs
FLUSH_EVERY = 2.0
#: statuses of a record whose outputs are complete
COMPLETE = ("done", "skipped")
#: options of ``holo2d extract`` that batch sets itself for each raw
NOT_PASSED = ("raw", "out", "patch_map", "save_camera", "overwrite", "verbose", "quiet")


# ----------------------------------------------------------------------------- settings
def extract_parameters() -> list:
    """The click options of ``holo2d extract`` that ``holo2d batch`` passes on to it."""
    from holo2d.cli import extract
    return [p for p in extract.params if p.name not in NOT_PASSED]


@dataclass(frozen=True)
class Settings:
    """The options of a batch: those of ``holo2d extract``, and the output types.

    Attributes
    ----------
    extract : dict
        Keyword arguments of the ``holo2d extract`` command, as its click
        options parse them (:func:`settings_from_args`); ``camera`` applies
        to every raw.  Missing keys take ``extract``'s defaults.
    patch_map : bool
        Also write each raw's patch-size map as ``<stem>_patch_map.npy`` (and
        its picture) beside its image.
    suffix : str
        Output type of still raws (``.png``, ``.tif``, ``.bmp``).
    video_suffix : str
        Output type of videos (``.mp4``, ``.mkv``, ...).
    """

    extract: dict = field(default_factory=dict)
    patch_map: bool = False
    suffix: str = ".png"
    video_suffix: str = ".mp4"

    def options(self) -> dict:
        """Every ``extract`` option: the given ones over ``extract``'s defaults."""
        return dict(settings_from_args().extract, **self.extract) if self.extract.keys() != \
            _extract_names() else dict(self.extract)

    def to_json(self) -> dict:
        """The settings as the manifest holds them (JSON types; ``--camera`` by its content)."""
        opts = self.options()
        if opts.get("camera"):
            path = Path(opts["camera"])
            opts["camera"] = {"path": str(path.resolve()), "sha256": _file_sha256(path)}
        return json.loads(json.dumps({"extract": opts, "patch_map": self.patch_map,
                                      "suffix": self.suffix, "video_suffix": self.video_suffix},
                                     sort_keys=True, default=str))


def _extract_names() -> set:
    return {p.name for p in extract_parameters()}


def settings_from_args(args=(), **kwargs) -> Settings:
    """:class:`Settings` from ``holo2d batch`` options as on the command line.

    >>> settings_from_args(["--pitch", "20", "--height", "48"]).extract["pitch"]
    20.0
    """
    ctx = batch_command.make_context("batch", ["IN", "-o", "OUT", *map(str, args)])
    names = _extract_names()
    return Settings(extract={k: v for k, v in ctx.params.items() if k in names},
                    patch_map=ctx.params["patch_map"], suffix=ctx.params["suffix"],
                    video_suffix=ctx.params["video_suffix"], **kwargs)


def check_settings(s: Settings, videos: bool = False) -> None:
    """Refuse options that would fail on every input, before any work (one line each).

    The rest (a malformed ``--pov``, an impossible geometry) is ``holo2d
    extract``'s to check, on each raw: its one-line error then stands in the
    record of every raw.
    """
    from holo2d import api

    o = s.options()
    method = o.get("method") or DEFAULT
    m = api.get_method(method)
    patch = o.get("patch")
    if m.takes_patch and not patch:
        raise InputError(f"method '{method}' needs a patch size; give --patch M "
                         "(the focus plane, in samples) or use --method dapbe")
    if s.patch_map and not m.has_patch_map:
        raise InputError(f"method '{method}' has no patch-size map; use dapbe, dme or dbe")
    if (o.get("side_by_side") or o.get("anaglyph")) and o.get("stereo") is None:
        raise InputError("--side-by-side and --anaglyph need --stereo BASELINE")
    if o.get("camera") and not Path(o["camera"]).is_file():
        raise InputError(f"camera file '{o['camera']}' not found; give a camera TOML file")
    if videos:
        if patch and ":" in str(patch):
            raise InputError("a --patch range gives several images per frame; give one M for "
                             "a batch with videos")
        if o.get("side_by_side") or o.get("anaglyph") or s.patch_map:
            raise InputError("--side-by-side, --anaglyph and --patch-map work on single images; "
                             "leave the videos out of this batch or drop them")
        if str(o.get("bits", 8)) != "8":
            raise InputError("a video file holds 8 bits per channel; use --bits 8 for a batch "
                             "with videos")


# ----------------------------------------------------------------------------- inputs
def _is_input(path: Path) -> bool:
    return (path.suffix.lower() in READ_SUFFIXES + VIDEO_SUFFIXES and not path.name.startswith(".")
            and path.is_file())


def _walk(folder: Path) -> list[Path]:
    """Raws and videos below ``folder``, hidden files and folders left out, sorted."""
    found = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not d.endswith(".partial"))
        found += [Path(root) / f for f in sorted(files) if _is_input(Path(root) / f)]
    return found


def _glob_base(pattern: str) -> Path:
    """The folder of a glob pattern before its first wildcard."""
    parts = Path(pattern).parts
    base = []
    for part in parts:
        if glob.has_magic(part):
            break
        base.append(part)
    return Path(*base) if base else Path(".")


@dataclass(frozen=True)
class Found:
    """A raw named by an INPUT: its absolute path, its path below ``root``, how it was named."""

    path: Path
    rel: Path
    root: Path
    pattern: str | None = None      # the glob it matched; None for a file or folder
    walked: bool = False            # found by walking the folder ``root``


def find_inputs(inputs) -> list[Found]:
    """The raws named by files, folders and glob patterns.

    Returns
    -------
    list of Found
        Each raw's absolute path, its path relative to the folder it was found
        in (a file's: its name) and that folder, in the given order (each
        folder sorted); a raw named twice is kept once.
    """
    out, seen = [], set()
    for item in inputs:
        text = str(item)
        path = Path(text)
        pattern, walked = None, False
        if path.is_dir():
            root, found, walked = path, _walk(path), True
            if not found:
                raise InputError(f"no raws found in the folder '{path}'; give a folder with images "
                                 f"({', '.join(READ_SUFFIXES)}) or videos")
        elif path.is_file():
            if not _is_input(path):
                raise InputError(f"'{path}' is not an image or video file; give a raw "
                                 f"({', '.join(READ_SUFFIXES)}) or a video")
            root, found = path.parent, [path]
        elif glob.has_magic(text):
            root, pattern = _glob_base(text), text
            found = []
            for hit in sorted(glob.glob(text, recursive=True)):
                hit = Path(hit)
                found += _walk(hit) if hit.is_dir() else [hit] if _is_input(hit) else []
            if not found:
                raise InputError(f"no raws match '{text}'; check the pattern (quote it)")
        else:
            raise InputError(f"input '{text}' not found; give raw files, folders or glob patterns")
        root = root.resolve()
        for p in found:
            p = p.resolve()
            if p not in seen:
                seen.add(p)
                out.append(Found(p, p.relative_to(root), root, pattern, walked))
    return out


def _reaches(found: Found, out: Path) -> bool:
    """Whether the INPUT that named ``found`` also names (or would walk) files in ``out``."""
    if out == found.root:
        return True
    if found.root not in out.parents:
        return False
    if found.walked:
        return True
    if found.pattern is None:
        return False
    rest = Path(found.pattern).parts[len(_glob_base(found.pattern).parts):]
    below = out.relative_to(found.root).parts
    return "**" in rest or all(fnmatch.fnmatchcase(o, p) for o, p in zip(below, rest))


def camera_file(raw: Path) -> Path | None:
    """The camera of a raw from its folder: ``<stem>.toml``, else ``camera.toml``, else None."""
    for candidate in (raw.with_suffix(".toml"), raw.with_name("camera.toml")):
        if candidate.is_file():
            return candidate
    return None


def _file_sha256(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class BatchJob:
    """One task: a raw (or video) and where its outputs go.

    Attributes
    ----------
    source : str
        Absolute path of the input.
    output : str
        Absolute path of its (main) output: ``OUT/<relative path>`` with the
        output suffix.
    video : bool
        The input is a video (one task runs every frame).
    camera_file : str or None
        A ``<stem>.toml`` / ``camera.toml`` beside it (when no ``--camera``).
    camera_sha256 : str or None
        That file's content hash (part of the key).
    expect : str or None
        The key of a previous complete run: the worker skips the input when
        the content gives that key again and the outputs exist.
    """

    source: str
    output: str
    video: bool
    camera_file: str | None = None
    camera_sha256: str | None = None
    expect: str | None = None


def plan_jobs(found, out: Path, settings: Settings) -> list[BatchJob]:
    """One :class:`BatchJob` per raw; refuses two raws that would write one output."""
    jobs, owner, hashes = [], {}, {}
    out = Path(out).resolve()       # workers elsewhere have another working folder
    given = bool(settings.extract.get("camera"))
    for f in found:
        path, rel = f.path, f.rel
        video = path.suffix.lower() in VIDEO_SUFFIXES
        dest = (out / rel).with_suffix(settings.video_suffix if video else settings.suffix)
        key = str(dest).lower()
        if key in owner:
            raise InputError(f"'{owner[key]}' and '{path}' would both be written to '{dest}'; "
                             "give them distinct names or run them as two batches")
        owner[key] = path
        cam = None if given else camera_file(path)
        if cam is not None and cam not in hashes:      # a folder's camera.toml: hashed once
            hashes[cam] = _file_sha256(cam)
        jobs.append(BatchJob(str(path), str(dest), video, None if cam is None else str(cam),
                             None if cam is None else hashes[cam]))
    return jobs


def check_out(out: Path, found) -> bool:
    """OUT must not be reached by an INPUT and must be writable; made here, before any work.

    Returns whether OUT was made (so that a refusal before any work can remove it again).
    """
    res = out.resolve()
    for f in found:
        if _reaches(f, res):
            raise InputError(f"cannot write into '{out}': it is inside the input folder "
                             f"'{f.root}'; choose an output folder outside the inputs")
    made = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / PROBE, b"holo2d batch\n")
    except OSError as exc:
        raise InputError(f"cannot write into '{out}' ({exc.strerror or exc}); choose a writable "
                         "output folder") from None
    return made


def _undo_out(out: Path, made: bool) -> None:
    """Leave OUT as it was found: the probe removed, and OUT itself if it was made and is empty."""
    (out / PROBE).unlink(missing_ok=True)
    if made:
        with contextlib.suppress(OSError):
            out.rmdir()


# ----------------------------------------------------------------------------- keys
def input_key(content_sha256: str, settings_json: dict, camera_sha256: str | None) -> str:
    """The resume key of an input: its content, the settings, its camera file, holo2d's version."""
    text = json.dumps({"holo2d": __version__, "input": content_sha256,
                       "settings": settings_json, "camera": camera_sha256}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _stat(path) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns


# ----------------------------------------------------------------------------- the task
class _ThreadStdout:
    """``sys.stdout`` of a worker that a thread can capture (the paths ``extract`` echoes)."""

    def __init__(self, real):
        self.real = real
        self.local = threading.local()

    def write(self, text):
        return (getattr(self.local, "buf", None) or self.real).write(text)

    def __getattr__(self, name):            # flush, encoding, isatty, ... of the real stream
        return getattr(getattr(self.local, "buf", None) or self.real, name)


_stdout_lock = threading.Lock()


@contextlib.contextmanager
def _captured_stdout():
    """What this thread writes to stdout, into a buffer (other threads write as before)."""
    import io as _io

    with _stdout_lock:
        if not isinstance(sys.stdout, _ThreadStdout):
            sys.stdout = _ThreadStdout(sys.stdout)
        proxy = sys.stdout
    buf = _io.StringIO()
    proxy.local.buf = buf
    try:
        yield buf
    finally:
        proxy.local.buf = None


def _extract(job: BatchJob, s: Settings) -> tuple[list, object]:
    """Run ``holo2d extract`` on one input; (the paths it wrote, the camera it used).

    The command itself runs (its click callback, in this process), so a batch
    writes what ``holo2d extract RAW -o OUTPUT [options]`` writes.
    """
    import tempfile

    from holo2d.cli import extract
    from holo2d.camera import Camera

    kwargs = s.options()
    if job.camera_file:
        kwargs["camera"] = job.camera_file
    takes = {p.name for p in extract.params}
    out = Path(job.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    pmap = tagged_path(out.with_suffix(".npy"), "patch_map") if s.patch_map and not job.video \
        else None
    if "overwrite" in takes:      # an output without a complete record: a killed run's
        kwargs["overwrite"] = True
    elif job.video:
        for stale in out.parent.glob(f"{glob.escape(out.stem)}*{out.suffix}"):
            stale.unlink()
    for path in [out] + ([pmap, pmap.with_suffix(".png")] if pmap else []):
        _remove_parts(path)
    with tempfile.TemporaryDirectory(prefix="holo2d-batch-") as tmp, _captured_stdout() as buf:
        saved = Path(tmp) / "camera.toml"
        extract.callback(raw=job.source, out=str(out), patch_map=None if pmap is None else str(pmap),
                         save_camera=str(saved), quiet=True, **kwargs)
        camera = Camera.load(saved)
    written = [Path(line) for line in buf.getvalue().splitlines() if line.strip()]
    return written, camera


def _remove_parts(path: Path) -> None:
    """What a killed write of ``path`` left beside it: ``.<name>.*`` temporary files and folders.

    :func:`holo2d.io.atomic_path` writes ``.<name>.XXXX.part``; ``extract -y`` sets a video
    aside in ``.<name>.old-XXXX/``.  Both are hidden names that no output has.
    """
    import shutil

    for part in path.parent.glob(f".{glob.escape(path.name)}.*"):
        if part.is_dir():
            shutil.rmtree(part, ignore_errors=True)
        else:
            part.unlink(missing_ok=True)


def _sweep(folders) -> None:
    """Remove what killed tasks left in ``folders``: hidden ``*.part*`` files, ``*.old-*`` folders."""
    import shutil

    for folder in folders:
        for entry in itertools.chain(folder.glob(".*.part"), folder.glob(".*.part.*"),
                                     folder.glob(".*.old-*")):
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)


def _outputs_exist(record: dict, out: Path) -> bool:
    return bool(record.get("outputs")) and all((out / p).exists() for p in record["outputs"])


class _Warnings(logging.Handler):
    """Collects the holo2d warnings of this thread's task (an uncertain grid detection, ...)."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.thread = threading.get_ident()
        self.lines = []

    def emit(self, record):
        if record.thread == self.thread:
            self.lines.append(record.getMessage().splitlines()[0])


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    return msg if isinstance(exc, InputError) else f"{type(exc).__name__}: {msg}".rstrip(": ")


def run_task(job: BatchJob, settings: Settings, settings_json: dict, out: str,
             version: str) -> dict:
    """Extract one input on a worker; its manifest record (never raises for a bad input).

    The record holds ``status`` (``done``, ``skipped`` or ``error``), the
    one-line ``error``, ``time`` in seconds, the ``camera`` used, its
    ``camera_source`` and the resume ``key`` (:func:`input_key`).
    """
    t0 = time.perf_counter()
    out_dir = Path(out)
    record = {"input": job.source, "output": os.path.relpath(job.output, out_dir),
              "settings": settings_id(settings_json), "worker": _worker_name()}
    collector = _Warnings()
    logger = logging.getLogger("holo2d")
    logger.addHandler(collector)
    try:
        if version != __version__:
            raise InputError(f"this worker runs holo2d {__version__}, the client {version}; "
                             "install the same holo2d on every worker")
        if not os.path.isfile(job.source):
            raise InputError(f"'{job.source}' is not found on this worker; holo2d batch needs the "
                             "inputs on a filesystem shared at the same path (docs/batch.md)")
        size, mtime = _stat(job.source)
        key = input_key(_file_sha256(job.source), settings_json, job.camera_sha256)
        record.update(size=size, mtime_ns=mtime, key=key)
        if job.expect == key and job.expect is not None:
            return dict(record, status="skipped", outputs=None)   # the client keeps the rest
        with _one_thread():
            written, cam = _extract(job, settings)
        record.update(status="done", error=None, camera=cam.to_dict(),
                      camera_source=_camera_source(job, settings),
                      outputs=[os.path.relpath(p, out_dir) for p in written])
    except Exception as exc:  # a bad input is one record, not the end of the batch
        if not isinstance(exc, (InputError, OSError, ValueError)):
            log.exception("holo2d batch: %s failed", job.source)
        record.update(status="error", error=_one_line(exc), outputs=[])
    finally:
        logger.removeHandler(collector)
    record["warnings"] = collector.lines
    record["time"] = round(time.perf_counter() - t0, 4)
    return record


def _camera_source(job: BatchJob, s: Settings) -> str:
    """Where the camera of an input came from: ``--camera``, its TOML, options or detection."""
    o = s.extract
    if o.get("camera"):
        return "--camera"
    if job.camera_file:
        return job.camera_file
    if o.get("pitch") or o.get("pitch_x"):
        return "options"
    return "detected"


@contextlib.contextmanager
def _one_thread():
    """One kernel thread for this task: a worker's parallelism is its tasks (its nthreads).

    Both thread counts are per Python thread and restored afterwards: the
    compiled core's (:mod:`holo2d.threads`) and, when a method has loaded it,
    numba's.  The output does not depend on either (:mod:`holo2d.render.projection`).
    """
    import sys

    from holo2d import threads

    numba = sys.modules.get("numba")
    before = numba.get_num_threads() if numba is not None else None
    if numba is not None:
        numba.set_num_threads(1)
    try:
        with threads.limited(1):
            yield
    finally:
        if numba is not None:
            numba.set_num_threads(before)


def _worker_name() -> str | None:
    try:
        from distributed import get_worker
        return str(get_worker().name)
    except (ImportError, ValueError):
        return None


def _probe(path: str, version: str) -> str | None:
    """On a worker: why it cannot run this batch (None: it can)."""
    if not os.path.isfile(path):
        return (f"does not see '{path}' that the client wrote; holo2d batch needs OUT and the "
                "inputs on a filesystem shared at the same path by the client and every worker")
    if not os.access(os.path.dirname(path), os.W_OK):
        return f"cannot write into '{os.path.dirname(path)}'; make OUT writable for the workers"
    if version != __version__:
        return f"runs holo2d {__version__}, the client {version}; install the same holo2d everywhere"
    return None


# ----------------------------------------------------------------------------- manifest
def settings_id(settings_json: dict) -> str:
    """A short name for a set of settings: the manifest lists them once, records by this name."""
    return hashlib.sha256(json.dumps(settings_json, sort_keys=True).encode()).hexdigest()[:16]


class Manifest:
    """``OUT/batch.json``: a record per input (by output path), the settings by name.

    Written atomically, and while a batch runs at most every :data:`FLUSH_EVERY`
    seconds or ten times as long as the last write took (a manifest of 100k
    records takes about a second to write), so that a stopped batch keeps most
    of its records; a record lost that way is redone, not corrupted.
    """

    def __init__(self, out: Path, cluster: str | None = None):
        self.path = Path(out) / MANIFEST
        self.records, self.settings = {}, {}
        self.started, self.cluster = time.time(), cluster
        self._last, self._cost = 0.0, 0.0

    @classmethod
    def load(cls, out: Path) -> "Manifest":
        m = cls(out)
        if not m.path.exists():
            return m
        try:
            data = json.loads(m.path.read_text())
            m.records = {r["output"]: r for r in data["inputs"]}
            m.settings = dict(data["settings"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            raise InputError(f"'{m.path}' is damaged; remove it to extract everything "
                             "again") from None
        return m

    def flush(self, force: bool = True) -> None:
        now = time.monotonic()
        if not force and now - self._last < max(FLUSH_EVERY, 10 * self._cost):
            return
        rows = [self.records[k] for k in sorted(self.records)]
        used = {r.get("settings") for r in rows}
        summary = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "error")}
        data = {"holo2d": __version__, "cluster": self.cluster, "started": _iso(self.started),
                "updated": _iso(time.time()), "summary": summary,
                "settings": {k: v for k, v in self.settings.items() if k in used},
                "inputs": rows}
        atomic_write(self.path, json.dumps(data, indent=1).encode())
        self._last = time.monotonic()
        self._cost = self._last - now


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


# ----------------------------------------------------------------------------- the client
@dataclass
class BatchResult:
    """What :func:`run_batch` did: the records of this run's inputs, by output path."""

    records: dict
    manifest: Path
    dashboard: str | None = None

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.records.values())

    @property
    def failed(self) -> list:
        return [r for r in self.records.values() if r["status"] == "error"]


def _connect(scheduler: str | None, workers: int | None):
    """A Dask client: of the cluster at ``scheduler``, or of a new local cluster of processes."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        timeout = dask.config.get("distributed.comm.timeouts.connect")
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at '{scheduler}' "
                             f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                             "start it with 'dask scheduler' or check the address") from None
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (TimeoutError, OSError):
            client.close()
            raise InputError(f"the Dask scheduler at '{scheduler}' has no workers; start some "
                             f"with 'dask worker {scheduler}'") from None
        return client, None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cluster = LocalCluster(n_workers=workers or cores or 1, threads_per_worker=1,
                           processes=True, dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster), cluster


def dashboard_link(client) -> str | None:
    """The scheduler's dashboard address, where it serves one (it needs bokeh there)."""
    from distributed.utils import format_dashboard_link

    port = client.scheduler_info().get("services", {}).get("dashboard")
    if port is None or not client.run_on_scheduler(_has_bokeh):
        return None
    host = client.scheduler.address.split("://")[-1].rsplit(":", 1)[0]
    return format_dashboard_link(host, port)


def _has_bokeh() -> bool:
    import importlib.util
    return importlib.util.find_spec("bokeh") is not None


def run_batch(inputs, out, settings: Settings | None = None, *, scheduler: str | None = None,
              workers: int | None = None, echo=None) -> BatchResult:
    """Extract every raw of ``inputs`` into ``out`` on dask.distributed, resumably.

    Parameters
    ----------
    inputs : sequence of str or Path
        Raw or video files, folders (walked recursively) and glob patterns.
    out : str or Path
        Output folder; the outputs mirror the inputs' paths, ``OUT/batch.json``
        is the manifest.
    settings : Settings
        The extraction options (default: ``holo2d extract``'s).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:8786``); default a
        ``LocalCluster`` of ``workers`` processes of one thread each.
    workers : int, optional
        Local worker processes (default one per core).
    echo : callable, optional
        Called with one line of text for a message to the user (the dashboard).

    Returns
    -------
    BatchResult
        The records of this run's inputs; the failed ones have status
        ``error`` and their one-line error.  Nothing raises for a bad raw.
    """
    from holo2d.progress import progress

    settings = settings or Settings()
    out = Path(out)
    if scheduler is not None and workers is not None:
        raise InputError("-j sets the local worker processes; with --scheduler the cluster's "
                         "workers run the batch: drop -j")
    found = find_inputs(inputs)
    check_settings(settings, videos=any(f.path.suffix.lower() in VIDEO_SUFFIXES for f in found))
    made = check_out(out, found)
    out = out.resolve()             # one spelling of OUT for every path below it
    try:
        manifest = Manifest.load(out)
        jobs = plan_jobs(found, out, settings)
    except InputError:
        _undo_out(out, made)
        raise
    manifest.cluster = scheduler or "local"
    settings_json = settings.to_json()
    sid = settings_id(settings_json)
    manifest.settings[sid] = settings_json
    records, todo = {}, []
    for job in jobs:
        rel = os.path.relpath(job.output, out)
        prev = manifest.records.get(rel)
        complete = (prev is not None and prev.get("status") in COMPLETE
                    and prev.get("input") == job.source and _outputs_exist(prev, out))
        if complete and prev.get("settings") == sid and prev.get("key") and \
                [prev.get("size"), prev.get("mtime_ns")] == list(_stat(job.source)) and \
                prev.get("camera_sha256") == job.camera_sha256 and prev.get("holo2d") == __version__:
            records[rel] = dict(prev, status="skipped")
        else:
            todo.append(BatchJob(**dict(job.__dict__, expect=prev.get("key") if complete else None)))
    result = BatchResult(records, manifest.path)
    manifest.records.update(records)
    if not todo:
        manifest.flush()
        (out / PROBE).unlink(missing_ok=True)
        return result
    with _quiet_dask():
        try:
            client, cluster = _connect(scheduler, workers)
            problems = {w: why for w, why in
                        client.run(_probe, str((out / PROBE).resolve()), __version__).items() if why}
            if problems:
                client.close()
                worker, why = next(iter(problems.items()))
                raise InputError(f"the Dask worker {worker} {why}")
        except InputError:
            _undo_out(out, made and not manifest.records)
            raise
        try:
            result.dashboard = dashboard_link(client)
            if result.dashboard and echo:
                echo(f"Dask dashboard: {result.dashboard}")
            _run_jobs(client, todo, settings, settings_json, out, manifest, records, progress)
        finally:
            manifest.flush()
            _sweep({Path(job.output).parent for job in todo})   # nothing runs now
            (out / PROBE).unlink(missing_ok=True)
            if cluster is not None:      # our own workers, all done: no slow interpreter exit
                with contextlib.suppress(Exception):
                    client.run(_exit_quickly)
            client.close()
            if cluster is not None:
                cluster.close()
    return result


def _exit_quickly() -> None:
    """On a local worker at the end: skip the interpreter's teardown when the process exits.

    Tearing down numba and LLVM takes a worker process 1.5-3 s (this machine), which the
    nanny waits for; every file is written and closed, so nothing of it is needed.
    """
    import atexit

    def now():
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(0)

    atexit.register(now)


@contextlib.contextmanager
def _quiet_dask():
    """Dask's own log lines (cluster start and stop) only with ``--verbose``."""
    import distributed  # noqa: F401 -- sets its loggers' levels on import: before ours

    logger = logging.getLogger("distributed")
    level = logger.level
    if not log.isEnabledFor(logging.INFO):
        logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _run_jobs(client, todo, settings, settings_json, out, manifest, records, progress) -> None:
    """Run the tasks and collect their records as they finish (the manifest kept current).

    At most :func:`_window` tasks are on the cluster at once, a new one submitted as
    each finishes: the scheduler holds a few thousand tasks, not the whole dataset.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    sid = settings_id(settings_json)
    [shared] = client.scatter([(settings, settings_json)], broadcast=True, hash=False)
    out_abs = str(out.resolve())
    pending = iter(enumerate(todo))
    jobs = {}

    def submit(i, job):
        key = f"holo2d-batch-{hashlib.sha1(job.source.encode()).hexdigest()[:12]}-{i}"
        jobs[key] = job
        return client.submit(_task, job, shared, out_abs, __version__, key=key, retries=0)

    running = as_completed([submit(i, j) for i, j in itertools.islice(pending, _window(client))])
    try:
        for fut in progress(running, total=len(todo), desc="batch", unit="raw"):
            job = jobs.pop(fut.key)
            nxt = next(pending, None)
            if nxt is not None:
                running.add(submit(*nxt))
            rel = os.path.relpath(job.output, out)
            try:
                rec = fut.result()
            except KilledWorker:
                rec = {"input": job.source, "output": rel, "status": "error", "outputs": [],
                       "time": None,
                       "error": "the workers running it died several times (out of memory?); "
                                "give the workers more memory or leave this raw out"}
            fut.release()
            if rec["status"] == "skipped":
                rec = dict(manifest.records[rel], status="skipped", size=rec["size"],
                           mtime_ns=rec["mtime_ns"])
            rec.update(settings=sid, camera_sha256=job.camera_sha256, holo2d=__version__)
            records[rel] = manifest.records[rel] = rec
            manifest.flush(force=False)
    except BaseException:
        client.cancel(list(running.futures))
        raise


def _window(client) -> int:
    """Tasks kept on the cluster at once: enough to keep every worker thread busy."""
    threads = sum(client.nthreads().values()) or 1
    return max(256, 16 * threads)


def _task(job: BatchJob, shared, out: str, version: str) -> dict:
    settings, settings_json = shared
    return run_task(job, settings, settings_json, out, version)


# ----------------------------------------------------------------------------- the command
@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("inputs", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", "out", required=True, type=click.Path(file_okay=False),
              help="Output folder: the outputs mirror the inputs' paths; OUT/batch.json "
                   "is the manifest.")
@click.option("--scheduler", help="Address of a running Dask scheduler (tcp://HOST:8786); "
                                  "default: local worker processes.")
@click.option("-j", "--jobs", "workers", type=click.IntRange(min=1),
              help="Local worker processes (default one per core).")
@click.option("--to", "suffix", type=click.Choice(list(WRITE_SUFFIXES)), default=".png",
              show_default=True, help="Output type of still raws.")
@click.option("--video-to", "video_suffix", type=click.Choice(list(VIDEO_SUFFIXES)),
              default=".mp4", show_default=True, help="Output type of videos.")
@click.option("--patch-map", is_flag=True,
              help="Also write each patch-size map as <stem>_patch_map.npy (and .png).")
@common_options
def batch_command(inputs, out, scheduler, workers, suffix, video_suffix, patch_map, **extract):
    """Extract many raws on Dask (local processes, or a cluster), resumable.

    INPUT is a raw or video file, a folder (walked recursively) or a quoted
    glob.  Every raw gets what 'holo2d extract RAW -o OUT/<its path>' with
    the same options gives; outputs mirror the inputs' paths in OUT, and
    OUT/batch.json records each input's status, time, camera and settings.
    A <stem>.toml or camera.toml beside a raw is its camera (--camera: one
    for all), otherwise the grid is detected.  The same command again skips
    what is done and unchanged.  Workers read and write the files
    themselves: on a cluster, OUT and the inputs must be on a filesystem
    shared at the same path (docs/batch.md).  Exit status 2 if any input
    failed.

    \b
    Examples:
      holo2d batch dataset/ -o out/                        (local, one process per core)
      holo2d batch 'shots/*/raw.png' -o out/ -j 2 --height 720
      holo2d batch dataset/ -o /shared/out --scheduler tcp://head:8786
    """
    settings = Settings(extract=extract, patch_map=patch_map, suffix=suffix,
                        video_suffix=video_suffix)
    t0 = time.perf_counter()
    try:
        res = run_batch(inputs, out, settings, scheduler=scheduler, workers=workers,
                        echo=lambda line: click.echo(f"holo2d: {line}", err=True))
    except KeyboardInterrupt:
        click.echo(f"holo2d: stopped; what is done is kept in '{out}': give the same command "
                   "to go on", err=True)
        sys.exit(130)
    for rec in sorted(res.records.values(), key=lambda r: r["output"]):
        if rec["status"] == "done":
            for path in rec["outputs"]:
                click.echo(str(Path(out) / path))
    for rec in res.failed:
        click.echo(f"holo2d: error: {rec['input']}: {rec['error']}", err=True)
    click.echo(f"holo2d: {res.count('done')} done, {res.count('skipped')} skipped, "
               f"{len(res.failed)} failed of {len(res.records)} input(s) in "
               f"{time.perf_counter() - t0:.1f} s; manifest {res.manifest}", err=True)
    if res.failed:
        sys.exit(2)


# the options of `holo2d extract`, shared (not copied): a raw gets exactly what extract gives
batch_command.params[-2:-2] = extract_parameters()
