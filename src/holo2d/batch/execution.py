"""The client of a batch: a Dask cluster, the jobs on it, the manifest kept current.

Dask schedules the tasks, retries those of a worker that died and reports
progress.  Workers read the inputs and write the outputs themselves, at the
same absolute paths as the client; only the small records (status, time,
camera) travel back.  Before any work every worker is asked to find a file
the client wrote into OUT (:func:`holo2d.batch.task._probe`).
"""
from __future__ import annotations

import contextlib
import hashlib
import itertools
import logging
import os
import sys
from pathlib import Path

from holo2d import __version__
from holo2d.batch.discovery import PROBE, BatchJob, _undo_out, check_out, find_inputs, plan_jobs
from holo2d.batch.manifest import COMPLETE, Manifest, _outputs_exist, _stat, settings_id
from holo2d.batch.report import BatchResult
from holo2d.batch.settings import Settings, check_settings
from holo2d.batch.task import _probe, _sweep, run_task
from holo2d.errors import InputError
from holo2d.video import VIDEO_SUFFIXES

log = logging.getLogger("holo2d")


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
