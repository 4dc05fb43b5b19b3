"""``holo2d batch`` on dask.distributed: local and real clusters, resume, failures, bad input.

Everything runs on loopback: a LocalCluster of two processes, and a real
``dask scheduler`` with two ``dask worker`` processes started here.  The
outputs are checked byte for byte against ``holo2d extract`` of each raw.
"""
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import dask
import pytest

from holo2d import __version__
from holo2d.batch import (MANIFEST, PROBE, BatchJob, _probe, check_out, find_inputs, input_key,
                          plan_jobs, run_batch, run_task, settings_id)
from holo2d.camera import Camera
from holo2d.cli_batch import settings_from_args
from holo2d.errors import InputError
from holo2d.io import write_image
from holo2d.methods import DEFAULT
from holo2d.synth import synthesize
from holo2d.video import write_video


HEIGHT = 48
CAM = Camera(pitch_x=20.0)                            # camera.toml of plane0/ and plane1/
CAM_C = Camera(pitch_x=24.0, inverted=True)           # deep/c0.toml: a raw's own camera
OPTS = ["--height", HEIGHT, "-m", DEFAULT, "-q"]


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _files(root) -> dict:
    """Relative path -> bytes of every file below ``root`` (hidden ones included)."""
    root = Path(root)
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Five raws in nested folders with their cameras, a video, and ``holo2d extract`` of each.

    The references are extracted in this process first, which also fills numba's
    cache, so the worker processes load the compiled kernels instead of compiling them.
    """
    from tests.conftest import run_cli

    base = tmp_path_factory.mktemp("batch")
    ds, ref = base / "ds", base / "ref"
    cams = {}
    layout = [("plane0/a0.png", CAM, 0), ("plane0/a1.png", CAM, 1), ("plane1/b0.png", CAM, 2),
              ("plane1/deep/c0.png", CAM_C, 3), ("top.png", CAM, 4)]
    for rel, cam, seed in layout:
        path = ds / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        s = synthesize("random", camera=cam, micro_images=(10, 8), supersample=1, seed=seed)
        write_image(path, s.raw, bits=8)
        toml = path.with_suffix(".toml") if cam is CAM_C else path.with_name("camera.toml")
        cam.save(toml)
        cams[rel] = toml
    frames = [synthesize("plane", camera=CAM, micro_images=(10, 8), supersample=1, seed=i,
                         patch_size=m).raw for i, m in enumerate((6.0, 8.0))]
    (ds / "shots").mkdir()
    write_video(ds / "shots" / "shot.mkv", frames, fps=24, lossless=True)
    CAM.save(ds / "shots" / "shot.toml")
    cams["shots/shot.mkv"] = ds / "shots" / "shot.toml"
    for rel, toml in cams.items():
        dest = (ref / rel).with_suffix(".mp4" if rel.endswith(".mkv") else ".png")
        dest.parent.mkdir(parents=True, exist_ok=True)
        assert run_cli(["extract", ds / rel, "-o", dest, "--camera", toml, *OPTS]) == 0
    return {"ds": ds, "ref": ref, "cams": cams}


def _copy(dataset, tmp_path) -> Path:
    ds = tmp_path / "ds"
    shutil.copytree(dataset["ds"], ds)
    return ds


def _manifest(out) -> dict:
    return {r["output"]: r for r in json.loads((Path(out) / MANIFEST).read_text())["inputs"]}


# ----------------------------------------------------------------------------- local runs
def test_local_batch_mirrors_the_inputs_with_the_bytes_of_extract_and_reruns_by_skipping(
        dataset, tmp_path, cli, capsys):
    ds, out = _copy(dataset, tmp_path), tmp_path / "out"
    assert cli(["batch", ds, "-o", out, "-j", 1, *OPTS]) == 0
    got = _files(out)
    ref = _files(dataset["ref"])
    assert sorted(got) == sorted([*ref, MANIFEST])          # mirrored, nothing else (no .part)
    for rel, data in ref.items():
        assert got[rel] == data, rel                        # the bytes of `holo2d extract`
    records = _manifest(out)
    settings = settings_from_args(OPTS).to_json()
    assert settings["extract"]["method"] == DEFAULT and settings["extract"]["height"] == HEIGHT
    for rel, toml in dataset["cams"].items():
        r = records[str(Path(rel).with_suffix(".mp4" if rel.endswith(".mkv") else ".png"))]
        assert r["status"] == "done" and r["error"] is None and r["time"] > 0
        assert r["camera"] == Camera.load(toml).to_dict()
        assert r["camera_source"] == str(ds / Path(toml).relative_to(dataset["ds"]))
        assert r["settings"] == settings_id(settings)
        assert r["key"] == input_key(_sha(ds / rel), settings, _sha(toml))
    assert json.loads((out / MANIFEST).read_text())["settings"] == {settings_id(settings): settings}
    mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*.png")}
    capsys.readouterr()

    t0 = time.perf_counter()
    assert cli(["batch", ds, "-o", out, "-j", 1, *OPTS]) == 0
    assert time.perf_counter() - t0 < 5.0                   # no cluster is even started
    assert "0 done, 6 skipped, 0 failed of 6" in capsys.readouterr().err
    assert all(r["status"] == "skipped" for r in _manifest(out).values())
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*.png")} == mtimes
    assert _files(out).keys() == got.keys()


def test_the_worker_skips_an_input_whose_content_gives_the_recorded_key(dataset, tmp_path):
    """A touched input (new mtime, same bytes) is hashed on the worker and not redone."""
    raw = dataset["ds"] / "plane0" / "a0.png"
    toml = dataset["cams"]["plane0/a0.png"]
    s = settings_from_args(OPTS)
    sj = s.to_json()
    key = input_key(_sha(raw), sj, _sha(toml))
    job = BatchJob(str(raw), str(tmp_path / "a0.png"), False, str(toml), _sha(toml), expect=key)
    rec = run_task(job, s, sj, str(tmp_path), __version__)
    assert rec["status"] == "skipped" and rec["key"] == key
    assert not (tmp_path / "a0.png").exists()
    other = BatchJob(**dict(job.__dict__, expect="0" * 64))  # settings or content changed
    rec = run_task(other, s, sj, str(tmp_path), __version__)
    assert rec["status"] == "done" and rec["outputs"] == ["a0.png"]
    assert (tmp_path / "a0.png").read_bytes() == (dataset["ref"] / "plane0" / "a0.png").read_bytes()


def test_a_task_writes_every_output_of_extract_with_the_batch_names(dataset, tmp_path, cli):
    """Stereo pair, anaglyph and patch map: the files and bytes of `holo2d extract`."""
    raw, toml = dataset["ds"] / "top.png", dataset["cams"]["top.png"]
    extra = ["--stereo", 2, "--anaglyph", "--patch-map"]
    s = settings_from_args([*OPTS, *extra])
    job = BatchJob(str(raw), str(tmp_path / "out" / "top.png"), False, str(toml), _sha(toml))
    rec = run_task(job, s, s.to_json(), str(tmp_path / "out"), __version__)
    assert rec["status"] == "done", rec["error"]
    names = ["top_anaglyph.png", "top_left.png", "top_patch_map.npy", "top_patch_map.png",
             "top_right.png"]
    assert sorted(rec["outputs"]) == names
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == names
    ref = tmp_path / "ref"
    ref.mkdir()
    assert cli(["extract", raw, "-o", ref / "top.png", "--camera", toml, *OPTS, *extra[:-1],
                "--patch-map", ref / "top_patch_map.npy"]) == 0
    assert _files(tmp_path / "out") == _files(ref)


# ----------------------------------------------------------------------------- bad input
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _one_error_line(capsys, *words):
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("holo2d: error: "), err
    for w in words:
        assert w in err[0], err[0]


def test_unreachable_scheduler_is_one_line_and_no_work(dataset, tmp_path, cli, capsys):
    out = tmp_path / "out"
    with dask.config.set({"distributed.comm.timeouts.connect": "0.5s"}):
        t0 = time.perf_counter()
        rc = cli(["batch", dataset["ds"], "-o", out, "--scheduler",
                  f"tcp://127.0.0.1:{_free_port()}", *OPTS])
    assert rc == 2 and time.perf_counter() - t0 < 30
    _one_error_line(capsys, "cannot reach the Dask scheduler", "dask scheduler")
    assert not out.exists()


def test_out_inside_an_input_is_refused_before_any_work(dataset, tmp_path, cli, capsys):
    ds = _copy(dataset, tmp_path)
    before = _files(ds)
    for out, inputs in ((ds / "out", [ds]), (ds / "plane1" / "x", [ds / "plane0", ds]),
                        (ds / "any", [str(ds / "*" / "*.png")]), (ds, [ds])):
        assert cli(["batch", *inputs, "-o", out, *OPTS]) == 2
        _one_error_line(capsys, "inside the input folder", "outside the inputs")
    assert _files(ds) == before                              # nothing made, nothing written


def test_a_glob_reaches_only_the_folders_it_matches(dataset, tmp_path):
    ds = _copy(dataset, tmp_path)
    pattern = str(ds / "plane*" / "*.png")
    check_out(ds / "out", find_inputs([pattern]))           # 'out' is not 'plane*': allowed
    assert (ds / "out" / PROBE).exists()
    for bad in (ds / "plane9", ds / "plane0"):
        with pytest.raises(InputError, match="inside the input folder"):
            check_out(bad, find_inputs([pattern]))
    with pytest.raises(InputError, match="inside the input folder"):
        check_out(ds / "x" / "y", find_inputs([str(ds / "**" / "*.png")]))


def test_outputs_are_absolute_mirrored_paths_for_a_relative_out(dataset, tmp_path, monkeypatch):
    """Workers elsewhere have another working folder: a task gets absolute paths."""
    monkeypatch.chdir(tmp_path)
    jobs = plan_jobs(find_inputs([dataset["ds"], dataset["ds"] / "top.png"]), Path("out"),
                     settings_from_args(OPTS))
    got = {os.path.relpath(j.output, tmp_path / "out"): j for j in jobs}
    assert sorted(got) == sorted(str(Path(r).with_suffix(".mp4" if r.endswith(".mkv") else ".png"))
                                 for r in dataset["cams"])
    assert all(Path(j.output).is_absolute() and Path(j.source).is_absolute() for j in jobs)
    assert got["plane1/deep/c0.png"].camera_file == str(dataset["cams"]["plane1/deep/c0.png"])
    assert got["plane0/a0.png"].camera_file == str(dataset["ds"] / "plane0" / "camera.toml")


def test_a_worker_that_cannot_see_out_or_runs_another_holo2d_is_named(tmp_path):
    assert "filesystem shared at the same path" in _probe(str(tmp_path / "missing"), __version__)
    (tmp_path / PROBE).write_text("x")
    assert _probe(str(tmp_path / PROBE), __version__) is None
    assert f"runs holo2d {__version__}, the client 0.0.0" in _probe(str(tmp_path / PROBE), "0.0.0")


def test_non_writable_out_is_one_line(dataset, tmp_path, cli, capsys):
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        out = locked / "out"
    else:                      # root writes through file modes: a filesystem that refuses it
        out = Path("/sys/holo2d-batch-test")
        if os.access("/sys", os.W_OK) and not out.parent.is_mount():
            pytest.skip("no unwritable folder for root here")
    assert cli(["batch", dataset["ds"] / "top.png", "-o", out, *OPTS]) == 2
    _one_error_line(capsys, "cannot write into", "writable output folder")
    assert not out.exists()


def test_two_raws_for_one_output_are_refused(dataset, tmp_path, cli, capsys):
    ds = tmp_path / "ds"
    ds.mkdir()
    shutil.copy(dataset["ds"] / "top.png", ds / "x.png")
    shutil.copy(dataset["ds"] / "top.png", ds / "x.tif")
    assert cli(["batch", ds, "-o", tmp_path / "out", "--pitch", 20, *OPTS]) == 2
    _one_error_line(capsys, "x.png", "x.tif", "would both be written")


def test_options_that_fail_everywhere_are_refused_first(dataset, tmp_path, cli, capsys):
    assert cli(["batch", dataset["ds"] / "top.png", "-o", tmp_path / "o", "-m", "sspbe"]) == 2
    _one_error_line(capsys, "needs a patch size")
    assert cli(["batch", dataset["ds"], "-o", tmp_path / "o", "--bits", "16"]) == 2
    _one_error_line(capsys, "8 bits")                        # the video in the dataset
    assert cli(["batch", dataset["ds"], "-o", tmp_path / "o", "-j", 2, "--scheduler",
                "tcp://127.0.0.1:1"]) == 2
    _one_error_line(capsys, "drop -j")
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- a real cluster
@pytest.fixture(scope="module")
def cluster_boot(tmp_path_factory):
    """Start ``dask scheduler`` and two ``dask worker`` processes (no nanny) on 127.0.0.1.

    :func:`cluster` waits for them.  The workers preload holo2d's extraction modules.
    """
    d = tmp_path_factory.mktemp("cluster")
    sched_file = d / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", sched_file],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    workers = {}
    for name in ("w0", "w1"):
        workers[name] = subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", "--scheduler-file", sched_file, "--name", name,
             "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
             "--preload", "holo2d.batch", "--preload", "holo2d.cli"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(workers[name])
    try:
        yield {"file": sched_file, "procs": procs, "workers": workers}
    finally:
        for p in procs[::-1]:        # nothing of theirs is kept: no need to wait for a clean close
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)


@pytest.fixture(scope="module")
def cluster(cluster_boot, dataset):
    """The booted cluster: its address, a client of the test's own, the worker processes."""
    from distributed import Client

    deadline = time.monotonic() + 90
    while True:                       # the scheduler writes its file in place: read it whole
        try:
            address = json.loads(cluster_boot["file"].read_text())["address"]
            break
        except (OSError, ValueError, KeyError):
            assert time.monotonic() < deadline and cluster_boot["procs"][0].poll() is None, \
                "the dask scheduler did not start"
            time.sleep(0.1)
    client = Client(address, timeout="30s")
    client.wait_for_workers(2, timeout=90)
    yield {"address": address, "client": client, "workers": cluster_boot["workers"]}
    client.close()


def test_cluster_gives_the_local_bytes_isolates_a_broken_raw_and_resumes(
        dataset, cluster, tmp_path, cli, capsys):
    ds, out = _copy(dataset, tmp_path), tmp_path / "out"
    broken = ds / "plane0" / "a0b.png"                      # sorted between a0 and a1
    broken.write_bytes((ds / "plane0" / "a1.png").read_bytes()[:300])
    assert cli(["batch", ds, "-o", out, "--scheduler", cluster["address"], *OPTS]) == 2
    err = capsys.readouterr().err
    assert f"holo2d: error: {broken}: " in err and "6 done, 0 skipped, 1 failed of 7" in err
    got = _files(out)
    ref = _files(dataset["ref"])
    assert sorted(got) == sorted([*ref, MANIFEST])          # no output for the broken raw
    assert all(got[rel] == data for rel, data in ref.items())
    records = _manifest(out)
    bad = records["plane0/a0b.png"]
    assert bad["status"] == "error" and bad["outputs"] == [] and "\n" not in bad["error"]
    assert cli(["extract", broken, "-o", tmp_path / "x.png", "--camera", ds / "plane0" /
                "camera.toml", *OPTS]) == 2                # the error extract gives, as one line
    assert bad["error"] == capsys.readouterr().err.strip().removeprefix("holo2d: error: ")
    assert {r["worker"] for r in records.values()} == {"w0", "w1"}

    # a rerun: a touched raw (same bytes) is skipped by its content hash, a changed one redone
    os.utime(ds / "plane0" / "a0.png", ns=(1, 10 ** 18))
    changed = ds / "plane1" / "b0.png"
    shutil.copy(ds / "plane0" / "a1.png", changed)
    assert cli(["batch", ds, "-o", out, "--scheduler", cluster["address"], *OPTS]) == 2
    records = _manifest(out)
    assert records["plane0/a0.png"]["status"] == "skipped"
    assert records["plane0/a0.png"]["mtime_ns"] == 10 ** 18
    assert records["plane1/b0.png"]["status"] == "done"
    assert (out / "plane1" / "b0.png").read_bytes() == ref["plane0/a1.png"]
    assert records["plane0/a0b.png"]["status"] == "error"
    assert [r["status"] for k, r in records.items() if k not in
            ("plane0/a0.png", "plane1/b0.png", "plane0/a0b.png")] == ["skipped"] * 4


def test_a_worker_killed_mid_run_leaves_every_output_once_and_none_partial(
        dataset, cluster, tmp_path):
    """SIGKILL of a worker while it extracts: its tasks run again on the other worker."""
    ds = tmp_path / "ds"
    for i in range(4):                                       # 24 inputs, known bytes
        shutil.copytree(dataset["ds"], ds / f"copy{i}")
    out = tmp_path / "out"
    client, victim = cluster["client"], cluster["workers"]["w0"]
    addr = next(a for a, w in client.scheduler_info()["workers"].items() if w["name"] == "w0")
    box = {}
    runner = threading.Thread(target=lambda: box.update(res=run_batch(
        [ds], out, settings_from_args(OPTS), scheduler=cluster["address"])))
    runner.start()
    deadline = time.monotonic() + 60
    while True:                 # a raw is done and w0 is in the middle of one
        assert time.monotonic() < deadline and runner.is_alive(), "the batch ended before the kill"
        busy = client.processing(workers=[addr]).get(addr, [])
        if any(str(k).startswith("holo2d-batch-") for k in busy) and any(out.rglob("*.png")):
            break
        time.sleep(0.02)
    done_before = len(list(out.rglob("*.png")))
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait(timeout=10)
    runner.join(timeout=120)
    assert not runner.is_alive()
    assert done_before < 24
    res = box["res"]
    assert len(res.records) == 24 and res.count("done") == 24, res.failed
    ref = _files(dataset["ref"])
    expected = sorted([f"copy{i}/{rel}" for i in range(4) for rel in ref] + [MANIFEST])
    assert sorted(_files(out)) == expected                   # each once, no .part, no probe
    for i in range(4):
        for rel, data in ref.items():
            assert (out / f"copy{i}" / rel).read_bytes() == data
    assert {r["worker"] for r in res.records.values()} <= {"w0", "w1"}
    assert not (out / PROBE).exists()
