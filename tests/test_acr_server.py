"""The ACR server as a process: SIGKILL during voting loses no committed vote."""
from __future__ import annotations

import random
import sqlite3
import threading
import time

import httpx

from _acr_helpers import Operator, ServerProcess, make_images

PASSWORD = "kill-test-password"


def _voter(url, path, stop, acked, sent, errors):
    """Vote as fast as the server allows until the server dies or ``stop`` is set."""
    rng = random.Random(path)
    with httpx.Client(base_url=url, timeout=10.0) as client:
        while not stop.is_set():
            try:
                trial = client.get(path + "/next").json()
                if trial["done"]:
                    return
                time.sleep(trial["view_s"])
                vote = rng.randint(1, 5)
                sent[trial["trial"]] = vote
                r = client.post(path + "/vote", json=dict(
                    trial=trial["trial"], image=trial["image"], show=trial["show"], vote=vote))
            except httpx.TransportError:
                return  # the server is gone
            if r.status_code == 200:
                acked[trial["trial"]] = vote
            else:
                errors.append((r.status_code, r.text))


def test_sigkill_during_voting_loses_no_committed_vote(tmp_path):
    make_images(tmp_path / "images", 0, 200, size=(8, 8))
    data = tmp_path / "data"
    server = ServerProcess(data, PASSWORD).start()
    try:
        op = Operator(server.url, PASSWORD)
        study = op.create_study(tmp_path / "images", "kill", view_s=0.05, vote_s=5,
                                n_subjects=4)
        paths = [op.register(study, f"S{i}") for i in range(4)]
        op.close()
        stop = threading.Event()
        acked, sent, errors = {}, {}, []
        threads = [threading.Thread(target=_voter, args=(server.url, p, stop, acked, sent,
                                                         errors)) for p in paths]
        for t in threads:
            t.start()
        deadline = time.monotonic() + 20
        while len(acked) < 60 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert server.kill() == -9          # SIGKILL while the voters are voting
        stop.set()
        for t in threads:
            t.join(15)
        assert not errors
        assert len(acked) >= 60
    finally:
        server.stop()

    db = sqlite3.connect(data / "acr.sqlite3")  # what survived, read before any restart
    assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    stored = {tid: (status, vote) for tid, status, vote in
              db.execute("SELECT id, status, vote FROM acr_trial")}
    db.close()
    for tid, vote in acked.items():
        assert stored[tid] == ("voted", vote), tid
    unacked = [tid for tid, (status, _) in stored.items()
               if status == "voted" and tid not in acked]
    assert len(unacked) <= len(paths)    # at most the vote in flight per subject ...
    for tid in unacked:                  # ... and then it is the vote that was sent
        assert stored[tid][1] == sent[tid]

    server = ServerProcess(data, PASSWORD, port=server.port).start()
    try:
        with httpx.Client(base_url=server.url) as client:
            for path in paths:
                trial = client.get(path + "/next").json()
                assert stored[trial["trial"]][0] in ("pending", "shown")
                time.sleep(0.05)
                r = client.post(path + "/vote", json=dict(
                    trial=trial["trial"], image=trial["image"], show=trial["show"], vote=3))
                assert r.status_code == 200
        op = Operator(server.url, PASSWORD)
        rows = op.votes_csv(study).splitlines()[1:]
        op.close()
        assert len(rows) == len(acked) + len(unacked) + len(paths)
    finally:
        server.stop()
