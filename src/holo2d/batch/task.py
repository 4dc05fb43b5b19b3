"""One input on a worker: ``holo2d extract``'s own function run on it, its manifest record.

The task runs the function that the ``extract`` command runs,
:func:`holo2d.extraction.extract_file`, in the worker's process, so a batch
writes what ``holo2d extract RAW -o OUTPUT [options]`` writes; a bad input is
one record with its one-line error, never an exception.
"""
from __future__ import annotations

import contextlib
import glob
import itertools
import logging
import os
import threading
import time
from pathlib import Path

from holo2d import __version__
from holo2d.batch.discovery import BatchJob, _file_sha256
from holo2d.batch.manifest import _stat, input_key, settings_id
from holo2d.batch.settings import Settings
from holo2d.errors import InputError
from holo2d.io import tagged_path

log = logging.getLogger("holo2d")


def _extract(job: BatchJob, s: Settings) -> tuple[list, object]:
    """Run ``holo2d extract`` on one input; (the paths it wrote, the camera it used).

    The command's own function runs (:func:`holo2d.extraction.extract_file`,
    in this process), so a batch writes what ``holo2d extract RAW -o OUTPUT
    [options]`` writes.
    """
    import inspect
    import tempfile

    from holo2d.camera import Camera
    from holo2d.extraction import extract_file

    kwargs = s.options()
    if job.camera_file:
        kwargs["camera"] = job.camera_file
    takes = set(inspect.signature(extract_file).parameters)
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
    _quiet()
    with tempfile.TemporaryDirectory(prefix="holo2d-batch-") as tmp:
        saved = Path(tmp) / "camera.toml"
        res = extract_file(raw=job.source, out=str(out), patch_map=None if pmap is None else str(pmap),
                           save_camera=str(saved), **kwargs)
        camera = Camera.load(saved)
    return res.outputs, camera


def _quiet() -> None:
    """The worker's output as ``holo2d extract -q`` sets it: no progress bars, holo2d's warnings."""
    from holo2d.progress import set_quiet

    logging.basicConfig(format="holo2d: %(message)s", level=logging.WARNING)
    logging.getLogger("holo2d").setLevel(logging.WARNING)
    set_quiet(True)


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
