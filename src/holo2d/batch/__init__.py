"""The extraction of many raws on dask.distributed, resumable (``holo2d batch``).

One task per input file (a still raw or a whole holoscopic video) runs the
``holo2d extract`` command's own function (:func:`holo2d.extraction.extract_file`)
on a Dask worker, with the batch's extract options (a video goes through its resumable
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
  to find a file the client wrote into OUT (:func:`holo2d.batch.task._probe`);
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


Modules, one concern each: :mod:`.discovery` (inputs, cameras, jobs, OUT),
:mod:`.manifest` (``batch.json`` and the resume keys), :mod:`.settings` (the
``extract`` options a batch passes on), :mod:`.task` (one input on a worker),
:mod:`.execution` (the Dask client and the jobs on it) and :mod:`.report`
(what a batch did).  Settings and task stand on the function of ``holo2d
extract`` (:mod:`holo2d.extraction`), so that a batch's raw gets exactly what
``extract`` gives; no module of the package imports the command line, whose
``holo2d batch`` is :mod:`holo2d.cli_batch`.

See ``docs/batch.md`` for the cluster set-up and the 100k-capture plan.
"""
from holo2d.batch.discovery import (PROBE, BatchJob, Found, camera_file, check_out, find_inputs,
                                    plan_jobs)
from holo2d.batch.execution import run_batch
from holo2d.batch.manifest import MANIFEST, Manifest, input_key, settings_id
from holo2d.batch.report import BatchResult
from holo2d.batch.settings import Settings, check_settings, extract_parameters
from holo2d.batch.task import _extract, _probe, run_task

__all__ = ["MANIFEST", "BatchJob", "BatchResult", "Found", "Manifest", "Settings", "find_inputs",
           "input_key", "plan_jobs", "run_batch", "run_task", "settings_id"]
