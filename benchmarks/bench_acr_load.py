"""Load check of the ACR web app: 50 subjects voting at once on loopback for 60 s.

Runs ``holo2d acr serve`` (one uvicorn process, SQLite in WAL mode, each vote
flushed to disk before it is answered) in a subprocess, and 50 simulated
subjects (asyncio, one keep-alive HTTP connection each, as browsers have) that
each loop: ask for the next image, wait the view time, think, vote; about one
in 20 votes is then replayed, which the server must refuse.  The pace
(view 0.2 s + think 0.1-0.5 s per image) is about 40 times a real session's
(10 s + up to 10 s), so 50 simulated subjects load the server like ~2000 real
ones.

Checks: every vote answered 200 is in the database with its value, no other
vote is (no lost, no duplicated vote), every replay was refused with 409 and
changed nothing, and the 99th percentile of the vote latency (request sent to
answer received, client side) is under 100 ms.

    python benchmarks/bench_acr_load.py [--subjects 50] [--seconds 60] [--view 0.2]
                                        [--think 0.1 0.5] [--json out.json]
    pytest benchmarks/bench_acr_load.py -m benchmark
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

import pytest

PASSWORD = "load-test-password"


def _percentile(values, q):
    values = sorted(values)
    if not values:
        return float("nan")
    k = (len(values) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(values) - 1)
    return values[lo] + (values[hi] - values[lo]) * (k - lo)


class _Connection:
    """A minimal keep-alive HTTP/1.1 client on asyncio streams, one per subject.

    Lean on purpose: on a 2-core machine the load generator shares the CPU with
    the server, and a full client library would spend more CPU than the server.
    """

    def __init__(self, host, port):
        self.host, self.port = host, port
        self.reader = self.writer = None

    async def open(self):
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)

    async def close(self):
        if self.writer is not None:
            self.writer.close()
            try:
                await self.writer.wait_closed()
            except OSError:
                pass

    async def request(self, method, path, body=None):
        head = f"{method} {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
        data = b""
        if body is not None:
            data = json.dumps(body).encode()
            head += f"Content-Type: application/json\r\nContent-Length: {len(data)}\r\n"
        self.writer.write(head.encode() + b"\r\n" + data)
        status = int((await self.reader.readline()).split()[1])
        length = 0
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value)
        payload = await self.reader.readexactly(length) if length else b""
        return status, payload


async def _subject(conn, path, seconds_left, rng, stats, think):
    acked, vote_ms, next_ms = stats["acked"], stats["vote_ms"], stats["next_ms"]
    end = time.monotonic() + seconds_left
    while time.monotonic() < end:
        t0 = time.perf_counter()
        status, payload = await conn.request("GET", path + "/next")
        next_ms.append((time.perf_counter() - t0) * 1000)
        if status != 200:
            stats["errors"].append((status, payload[:200]))
            return
        trial = json.loads(payload)
        if trial["done"]:
            stats["finished"] += 1
            return
        await asyncio.sleep(trial["view_s"] + rng.uniform(*think))
        vote = rng.randint(1, 5)
        body = dict(trial=trial["trial"], image=trial["image"], show=trial["show"], vote=vote)
        t0 = time.perf_counter()
        status, payload = await conn.request("POST", path + "/vote", body)
        vote_ms.append((time.perf_counter() - t0) * 1000)
        if status != 200:
            stats["errors"].append((status, payload[:200]))
            continue
        if trial["trial"] in acked:
            stats["duplicates"] += 1
        acked[trial["trial"]] = vote
        if rng.random() < 0.05:  # a replay, with another vote: must be refused
            body["vote"] = vote % 5 + 1
            status, _ = await conn.request("POST", path + "/vote", body)
            stats["replays"] += 1
            if status != 409:
                stats["replays_accepted"] += 1


async def _load(url, paths, seconds, seed, think):
    host, port = url.rsplit("/", 1)[1].rsplit(":", 1)
    stats = dict(acked={}, vote_ms=[], next_ms=[], errors=[], duplicates=0, replays=0,
                 replays_accepted=0, finished=0)
    conns = [_Connection(host, int(port)) for _ in paths]
    for conn in conns:
        await conn.open()
    rng = random.Random(seed)
    tasks = []
    try:
        for i, (conn, path) in enumerate(zip(conns, paths)):
            await asyncio.sleep(0.01)  # stagger the starts
            tasks.append(asyncio.create_task(
                _subject(conn, path, seconds - 0.01 * i, random.Random(rng.random()),
                         stats, think)))
        await asyncio.gather(*tasks)
    finally:
        for conn in conns:
            await conn.close()
    return stats


def run(subjects=50, seconds=60.0, images=200, seed=1, view_s=0.2, think=(0.1, 0.5)) -> dict:
    """Run the load check; returns the figures and the checks (``ok``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from _acr_helpers import Operator, ServerProcess, make_images

    with tempfile.TemporaryDirectory(prefix="holo2d-acr-load-") as tmp:
        tmp = Path(tmp)
        make_images(tmp / "images", 0, images, size=(16, 16))
        server = ServerProcess(tmp / "data", PASSWORD).start()
        try:
            op = Operator(server.url, PASSWORD)
            study = op.create_study(tmp / "images", "load", view_s=view_s, vote_s=10,
                                    n_subjects=subjects)
            paths = [op.register(study, f"S{i:03d}") for i in range(subjects)]
            load_avg_before = os.getloadavg()[0]
            t0 = time.monotonic()
            stats = asyncio.run(_load(server.url, paths, seconds, seed, think))
            elapsed = time.monotonic() - t0
            load_avg = os.getloadavg()[0]
            export_rows = op.votes_csv(study).splitlines()[1:]
            op.close()
        finally:
            server.stop()
        db = sqlite3.connect(tmp / "data" / "acr.sqlite3")
        stored = {tid: vote for tid, vote in db.execute(
            "SELECT id, vote FROM acr_trial WHERE status = 'voted'")}
        journal = db.execute("PRAGMA journal_mode").fetchone()[0]
        db.close()
    acked = stats["acked"]
    lost = [t for t, v in acked.items() if stored.get(t) != v]
    extra = [t for t in stored if t not in acked]
    pairs = [tuple(r.split(",")[:2]) for r in export_rows]
    figures = dict(
        subjects=subjects, seconds=round(elapsed, 1), view_s=view_s, think_s=list(think),
        votes=len(acked),
        votes_per_s=round(len(acked) / elapsed, 1),
        vote_ms_p50=round(_percentile(stats["vote_ms"], 0.50), 1),
        vote_ms_p95=round(_percentile(stats["vote_ms"], 0.95), 1),
        vote_ms_p99=round(_percentile(stats["vote_ms"], 0.99), 1),
        vote_ms_max=round(max(stats["vote_ms"], default=float("nan")), 1),
        vote_ms_mean=round(statistics.fmean(stats["vote_ms"]), 1) if stats["vote_ms"] else None,
        next_ms_p99=round(_percentile(stats["next_ms"], 0.99), 1),
        replays=stats["replays"], replays_accepted=stats["replays_accepted"],
        errors=len(stats["errors"]), lost=len(lost), unacknowledged_in_db=len(extra),
        duplicated=stats["duplicates"] + len(pairs) - len(set(pairs)),
        export_rows=len(export_rows), journal_mode=journal,
        cores=os.cpu_count(), load_avg_1min_before=round(load_avg_before, 2),
        load_avg_1min_after=round(load_avg, 2))
    figures["ok"] = (figures["lost"] == 0 and figures["unacknowledged_in_db"] == 0
                     and figures["duplicated"] == 0 and figures["errors"] == 0
                     and figures["replays_accepted"] == 0
                     and figures["export_rows"] == figures["votes"]
                     and figures["vote_ms_p99"] < 100.0)
    return figures


@pytest.mark.benchmark
def test_acr_load():
    figures = run()
    print(json.dumps(figures, indent=2))
    assert figures["ok"], figures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--images", type=int, default=200)
    parser.add_argument("--view", type=float, default=0.2, help="view time, s")
    parser.add_argument("--think", type=float, nargs=2, default=(0.1, 0.5),
                        metavar=("MIN", "MAX"), help="time from the vote screen to the vote")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    figures = run(args.subjects, args.seconds, args.images, view_s=args.view,
                  think=tuple(args.think))
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0 if figures["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
