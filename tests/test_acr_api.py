"""ACR web app through FastAPI's TestClient: operator pages, subject API, security, exports."""
from __future__ import annotations

import csv
import io
import random
import re
import socket
import time

import pytest
from sqlalchemy import select

from _acr_client import (AUTH, VIEW_S, cast_vote, create, env, next_trial, play,  # noqa: F401
                         png, post_settings, register, settings, snapshot)
from _acr_helpers import make_images
from holo2d.acr import core
from holo2d.acr.db import Subject, Trial
from holo2d.cli import main as cli_main

# ------------------------------------------------------------------ operator, security

OPERATOR_GETS = ["/op/", "/op/studies/{id}", "/op/studies/{id}/progress",
                 "/op/studies/{id}/progress.json", "/op/studies/{id}/votes.csv",
                 "/op/studies/{id}/mos.csv", "/op/studies/{id}/images/1"]


@pytest.mark.parametrize("auth", [None, ("operator", "wrong"), ("operator", "")])
def test_operator_pages_refuse_without_the_password(env, auth):
    study_id = create(env)
    client = env["client"]
    for path in OPERATOR_GETS:
        r = client.get(path.format(id=study_id), auth=auth)
        assert r.status_code == 401, path
        assert r.headers["www-authenticate"].startswith("Basic")
    for path in ("/op/studies", "/op/studies/upload", f"/op/studies/{study_id}/subjects",
                 f"/op/studies/{study_id}/settings",
                 f"/op/studies/{study_id}/subjects/1/screening"):
        r = client.post(path, auth=auth, data=dict(settings(name="x"), csrf=env["csrf"],
                                                   folder=str(env["images"]), code="S9",
                                                   snellen_both=9, ishihara_read=17))
        assert r.status_code == 401, path
    with env["app"].state.sessionmaker() as session:
        assert session.scalars(select(Subject)).all() == []
    # the code as a word: the page's random form token may hold the letters "S9"
    assert not re.search(r"\bS9\b", client.get(f"/op/studies/{study_id}", auth=AUTH).text)


def test_operator_forms_need_the_form_token(env):
    r = env["client"].post("/op/studies", auth=AUTH,
                           data=dict(settings(), folder=str(env["images"])))
    assert r.status_code == 403
    r = env["client"].post("/op/studies", auth=AUTH,
                           data=dict(settings(), csrf="0" * 64, folder=str(env["images"])))
    assert r.status_code == 403
    assert "pilot" not in env["client"].get("/op/", auth=AUTH).text


def test_security_headers(env):
    study_id = create(env)
    token = register(env, study_id, "S1")
    for path in ("/op/", f"/s/{token}", f"/s/{token}/next"):
        r = env["client"].get(path, auth=AUTH if path == "/op/" else None)
        assert "script-src 'self'" in r.headers["content-security-policy"]
        assert r.headers["referrer-policy"] == "no-referrer"
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["cache-control"] == "no-store"


def test_create_study_from_a_folder_and_its_pages(env):
    study_id = create(env)
    page = env["client"].get(f"/op/studies/{study_id}", auth=AUTH).text
    assert "2 training images, 4 test images" in page and "0.05 s view, 2 s vote" in page
    for name in ("train_00.png", "test_03.png"):
        assert name in page
    # the same name again is refused
    r = env["client"].post("/op/studies", auth=AUTH, data=dict(
        settings(), csrf=env["csrf"], folder=str(env["images"])))
    assert r.status_code == 400 and "exists" in r.text


@pytest.mark.parametrize("change, message", [
    (dict(view_s="0"), "view_s"), (dict(vote_s="abc"), "vote_s"), (dict(label3=""), "labels"),
    (dict(n_subjects="0"), "number of subjects"), (dict(name=""), "study name"),
    (dict(ishihara_pass="18"), "Ishihara plates to pass"),
])
def test_bad_settings_are_refused(env, change, message):
    r = env["client"].post("/op/studies", auth=AUTH, data=dict(
        settings(**change), csrf=env["csrf"], folder=str(env["images"])))
    assert r.status_code == 400
    assert message in r.text
    assert not list((env["tmp"] / "data").glob("studies/*"))


def test_folder_errors(env, tmp_path):
    (tmp_path / "empty").mkdir()
    for folder, message in ((tmp_path / "missing", "is not a folder"),
                            (tmp_path / "empty", "has no test/ subfolder")):
        r = env["client"].post("/op/studies", auth=AUTH, data=dict(
            settings(), csrf=env["csrf"], folder=str(folder)))
        assert r.status_code == 400 and message in r.text
    (env["images"] / "test" / "notes.txt").write_text("not an image")
    r = env["client"].post("/op/studies", auth=AUTH, data=dict(
        settings(), csrf=env["csrf"], folder=str(env["images"])))
    assert r.status_code == 400 and "notes.txt" in r.text


def test_upload_study_accepts_images_only(env):
    client = env["client"]

    def upload(files, name="up"):
        return client.post(f"/op/studies/upload?csrf={env['csrf']}", auth=AUTH,
                           follow_redirects=False, data=dict(settings(name=name)),
                           files=files)

    good = [("training", ("a.png", png(), "image/png")),
            ("test", ("b.jpg", png((200, 0, 0), "JPEG"), "image/jpeg")),
            ("test", ("c.png", png((0, 200, 0)), "image/png"))]
    bad_cases = [
        ([("test", ("evil.png", b"<script>alert(1)</script>", "image/png"))], "evil.png"),
        ([("test", ("cut.png", png()[:60], "image/png"))], "cut.png"),
        ([("test", ("scan.tif", png(fmt="TIFF"), "image/tiff"))], "TIFF"),
        ([("test", ("../../escape.png", png(), "image/png"))], "path separator"),
        ([("test", (".hidden.png", png(), "image/png"))], "hidden"),
        ([("test", ("twice.png", png(), "image/png")),
          ("test", ("twice.png", png(), "image/png"))], "appears twice"),
        ([("training", ("a.png", png(), "image/png"))], "at least one test image"),
    ]
    for files, message in bad_cases:
        r = upload(files)
        assert r.status_code == 400, message
        assert message in r.text
    assert not list((env["tmp"] / "data").glob("studies/*"))
    assert not (env["tmp"] / "escape.png").exists()
    r = upload(good)
    assert r.status_code == 303, r.text
    study_id = int(r.headers["location"].rsplit("/", 1)[1])
    page = client.get(f"/op/studies/{study_id}", auth=AUTH).text
    assert "1 training image, 2 test images" in page
    image = client.get(f"/op/studies/{study_id}/images/2", auth=AUTH)
    assert image.headers["content-type"] == "image/jpeg"


def test_settings_change_locked_once_subjects_register(env):
    study_id = create(env)
    post = lambda **kw: post_settings(env, study_id, **kw)
    assert post(vote_s="3").status_code == 303
    register(env, study_id, "S1")
    r = post(vote_s="4")
    assert r.status_code == 400 and "only the number of subjects" in r.text
    assert post(vote_s="3", n_subjects="10").status_code == 303
    assert "of 10 subjects" in env["client"].get(f"/op/studies/{study_id}", auth=AUTH).text


# ------------------------------------------------------------------ subjects, screening

def test_registration_screening_and_recorded_seeded_order(env):
    study_id = create(env, n_subjects=3)
    tokens = [register(env, study_id, "S1"),
              register(env, study_id, "S2", snellen_left=7, snellen_right=9),
              register(env, study_id, "S3", ishihara_read=16)]
    with env["app"].state.sessionmaker() as session:
        study = session.get(core.Study, study_id)
        subjects = {s.code: s for s in study.subjects}
        assert [subjects[c].screening_passed(study) for c in ("S1", "S2", "S3")] == \
            [True, False, False]
        for s in subjects.values():
            assert len(s.token) >= 40 and s.token in tokens
            rng = random.Random(s.seed)
            expected = []
            for phase in ("training", "test"):
                ids = sorted(i.id for i in study.images if i.phase == phase)
                rng.shuffle(ids)
                expected += ids
            assert [t.image_id for t in s.trials] == expected
            assert [t.position for t in s.trials] == list(range(6))
            assert [t.phase for t in s.trials] == ["training"] * 2 + ["test"] * 4
    client = env["client"]
    r = client.post(f"/op/studies/{study_id}/subjects", auth=AUTH,
                    data=dict(csrf=env["csrf"], code="S4", snellen_both=9, ishihara_read=17))
    assert r.status_code == 400 and "has its 3 subjects" in r.text
    assert post_settings(env, study_id, n_subjects=5).status_code == 303
    for data, message in ((dict(code="S1"), "already registered"),
                          (dict(code="Jane Doe"), "must be 1-40 letters"),
                          (dict(code="S5", snellen_both=""), "Snellen, both eyes"),
                          (dict(code="S5", snellen_both=12), "outside 0-11"),
                          (dict(code="S5", ishihara_read=-1), "outside 0-17")):
        r = client.post(f"/op/studies/{study_id}/subjects", auth=AUTH, data=dict(
            dict(csrf=env["csrf"], snellen_both=9, ishihara_read=17), **data))
        assert r.status_code == 400 and message in r.text, data


def test_subject_page_shows_no_scores_and_unknown_tokens_404(env):
    study_id = create(env)
    token = register(env, study_id, "S1")
    other = register(env, study_id, "S2")
    play(env, other, [5, 4, 5, 1, 2, 3])
    page = env["client"].get(f"/s/{token}").text
    # the page's random tokens (its own link, the form token) may hold any letters: drop them
    words = re.sub(r"[A-Za-z0-9_-]{20,}", " ", page)
    assert "Excellent" in page and not re.search(r"\bS2\b", words)
    assert "mos" not in words.lower()
    assert "test_0" not in page  # image names are not shown to subjects
    trial = next_trial(env, token)
    assert set(trial) == {"done", "trial", "image", "show", "phase", "index", "count",
                          "image_url", "view_s", "vote_s"}
    for path in ("/s/" + "x" * 43, "/s/" + "x" * 43 + "/next", "/s/short/next"):
        assert env["client"].get(path).status_code == 404
    assert env["client"].get(f"/s/{token}/../../op/").status_code in (401, 404)
    assert env["client"].get("/s/" + "x" * 43).headers["content-type"].startswith("text/html")


def test_a_token_cannot_read_or_write_another_session(env):
    study_id = create(env)
    a, b = register(env, study_id, "A"), register(env, study_id, "B")
    ta, tb = next_trial(env, a), next_trial(env, b)
    client = env["client"]
    assert client.get(tb["image_url"].replace(b, a)).status_code == 404
    assert client.get(ta["image_url"]).status_code == 200
    before = snapshot(env)
    r = cast_vote(env, a, tb, 5)          # A votes with B's trial and image
    assert r.status_code == 404
    r = client.post(f"/s/{a}/vote", json=dict(trial=tb["trial"], image=ta["image"],
                                              show=1, vote=5))
    assert r.status_code == 404
    assert snapshot(env) == before
    assert cast_vote(env, b, tb, 2).status_code == 200
    assert cast_vote(env, a, ta, 4).status_code == 200
    with env["app"].state.sessionmaker() as session:
        votes = {t.id: t.vote for t in session.scalars(select(Trial)) if t.vote}
    assert votes == {ta["trial"]: 4, tb["trial"]: 2}


@pytest.mark.parametrize("body, status", [
    (dict(vote=0), 422), (dict(vote=6), 422), (dict(vote=-1), 422), (dict(vote="3"), 422),
    (dict(vote=3.5), 422), (dict(vote=True), 422), (dict(vote=[3]), 422),
    (dict(vote=3, extra=1), 422), ({"_drop": "vote"}, 422), ({"_drop": "image"}, 422),
    (dict(image=-1), 422), (dict(trial="1"), 422),
    ({"_image": "wrong"}, 409), ({"_trial": "later"}, 409), ({"_trial": "missing"}, 404),
])
def test_malformed_votes_are_refused_and_change_nothing(env, body, status):
    study_id = create(env)
    token = register(env, study_id, "S1")
    trial = next_trial(env, token)
    time.sleep(VIEW_S)
    payload = dict(trial=trial["trial"], image=trial["image"], show=trial["show"], vote=3)
    body = dict(body)
    if "_drop" in body:
        payload.pop(body.pop("_drop"))
    if body.pop("_image", None):
        payload["image"] = trial["image"] + 1 if trial["image"] < 6 else 1
    which = body.pop("_trial", None)
    if which == "later":
        payload["trial"] = trial["trial"] + 1
    elif which == "missing":
        payload["trial"] = 99999
    payload.update(body)
    before = snapshot(env)
    r = env["client"].post(f"/s/{token}/vote", json=payload)
    assert r.status_code == status, r.text
    assert snapshot(env) == before
    raw = env["client"].post(f"/s/{token}/vote", content=b"{not json",
                             headers={"content-type": "application/json"})
    assert raw.status_code == 422
    assert snapshot(env) == before


def test_replayed_early_and_late_votes_are_refused(env):
    study_id = create(env, view_s="0.5")
    token = register(env, study_id, "S1")
    trial = next_trial(env, token)
    before = snapshot(env)
    r = cast_vote(env, token, trial, 4, wait=False)      # during the view time
    assert r.status_code == 409 and "view time" in r.json()["detail"]
    assert snapshot(env) == before
    time.sleep(0.5)
    assert cast_vote(env, token, trial, 4, wait=False).status_code == 200
    after = snapshot(env)
    for vote in (4, 2, None):                        # replays, same or other vote
        r = cast_vote(env, token, trial, vote, wait=False)
        assert r.status_code == 409 and "answered already" in r.json()["detail"]
    assert snapshot(env) == after
    # late: past view + vote + grace, checked with the server's clock moved on
    nxt = next_trial(env, token)
    after = snapshot(env)
    with env["app"].state.sessionmaker() as session:
        ref = core.session_ref(session, token)
        shown_at = session.get(Trial, nxt["trial"]).shown_at
        with pytest.raises(core.Refused) as exc:
            core.record_vote(session, ref, nxt["trial"], nxt["image"], 3, show=nxt["show"],
                             now=shown_at + 0.5 + 2 + core.LATE_GRACE_S + 1)
        assert exc.value.status == 409
    assert snapshot(env) == after


def test_reload_resumes_at_the_unvoted_image_and_missed_votes_stay_missing(env):
    study_id = create(env)
    token = register(env, study_id, "S1")
    first = next_trial(env, token)
    again = next_trial(env, token)                         # a reload before voting
    assert again["trial"] == first["trial"]
    assert cast_vote(env, token, again, None).status_code == 200   # vote time ran out
    second = next_trial(env, token)
    assert second["trial"] != first["trial"] and second["index"] == 2
    with env["app"].state.sessionmaker() as session:
        t = session.get(Trial, first["trial"])
        assert (t.status, t.vote, t.shows) == ("missed", None, 2)
    assert env["client"].get(first["image_url"]).status_code == 404  # not on screen any more
    assert env["client"].get(second["image_url"]).status_code == 200
    assert second["phase"] == "training"
    assert cast_vote(env, token, second, 3).status_code == 200
    test_votes = play(env, token, [None, 4, 5, 1])      # finishes (2 + 4 trials)
    assert next_trial(env, token) == {"done": True}
    rows = list(csv.DictReader(io.StringIO(env["client"].get(
        f"/op/studies/{study_id}/votes.csv", auth=AUTH).text)))
    assert len(rows) == 4 and sum(r["vote"] == "" for r in rows) == 1
    assert sorted(int(r["vote"]) for r in rows if r["vote"]) == \
        sorted(v for v in test_votes.values() if v)
    progress = env["client"].get(f"/op/studies/{study_id}/progress.json", auth=AUTH).json()
    row = progress["subjects"][0]
    assert (row["state"], row["missed"], row["reshown"], row["test"]) == \
        ("finished", 2, 1, [4, 4])


def test_exports_votes_and_mos_against_the_votes_cast(env, tmp_path):
    from scipy import stats

    study_id = create(env)
    plans = {"S1": [3, 4, 5, 4, 3, 2], "S2": [1, 2, 4, None, 3, 3], "S3": [2, 2, 1, 1, 5, 5],
             "S4": [5, 5, 5, 5, 5, 5]}
    cast = {}
    for code, plan in plans.items():
        token = register(env, study_id, code,
                          **({"ishihara_read": 10} if code == "S4" else {}))
        cast[code] = play(env, token, plan)
    with env["app"].state.sessionmaker() as session:
        names = {i.id: i.name for i in session.get(core.Study, study_id).images}
    votes = list(csv.DictReader(io.StringIO(env["client"].get(
        f"/op/studies/{study_id}/votes.csv", auth=AUTH).text)))
    assert list(votes[0]) == ["subject", "image", "vote", "excluded"]
    got = {(r["subject"], r["image"]): r["vote"] for r in votes}
    want = {(c, names[i]): "" if v is None else str(v) for c, d in cast.items()
            for i, v in d.items()}
    assert got == want
    assert {r["subject"]: r["excluded"] for r in votes} == \
        {"S1": "0", "S2": "0", "S3": "0", "S4": "1"}
    mos = list(csv.DictReader(io.StringIO(env["client"].get(
        f"/op/studies/{study_id}/mos.csv", auth=AUTH).text)))
    assert list(mos[0]) == ["image", "n", "mos", "ci95_low", "ci95_high"]
    assert [r["image"] for r in mos] == sorted(n for i, n in names.items() if i > 2)
    for row in mos:
        scores = [v - 1 for c in ("S1", "S2", "S3") for i, v in cast[c].items()
                  if names[i] == row["image"] and v is not None]
        assert int(row["n"]) == len(scores)
        mean = sum(scores) / len(scores)
        assert float(row["mos"]) == pytest.approx(mean, abs=1e-4)
        if len(scores) > 1 and len(set(scores)) > 1:
            lo, hi = stats.t.interval(0.95, len(scores) - 1, loc=mean,
                                      scale=stats.sem(scores))
            assert (float(row["ci95_low"]), float(row["ci95_high"])) == \
                pytest.approx((lo, hi), abs=1e-4)
    # the command line gives the same files
    for flag, expected in (([], votes), (["--mos"], mos)):
        out = tmp_path / f"out{len(flag)}.csv"
        with pytest.raises(SystemExit) as exc:
            cli_main(["acr", "export", "--db", env["db"], "--study", "pilot",
                      "-o", str(out), *flag])
        assert exc.value.code == 0
        assert list(csv.DictReader(out.open())) == expected
    # correcting a subject's screening changes who counts
    with env["app"].state.sessionmaker() as session:
        s4 = session.scalar(select(Subject).where(Subject.code == "S4")).id
    r = env["client"].post(f"/op/studies/{study_id}/subjects/{s4}/screening", auth=AUTH,
                           data=dict(csrf=env["csrf"], snellen_both=9, ishihara_read=17),
                           follow_redirects=False)
    assert r.status_code == 303
    mos2 = list(csv.DictReader(io.StringIO(env["client"].get(
        f"/op/studies/{study_id}/mos.csv", auth=AUTH).text)))
    assert sum(int(r["n"]) for r in mos2) == sum(int(r["n"]) for r in mos) + 4


def test_cli_create_export_and_errors(tmp_path, capsys):
    make_images(tmp_path / "imgs", 1, 2)
    data = tmp_path / "data"

    def run(*argv):
        with pytest.raises(SystemExit) as exc:
            cli_main(list(argv))
        return exc.value.code, capsys.readouterr()

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    code, out = run("acr", "create", str(tmp_path / "imgs"), "--name", "cli",
                    "--data-dir", str(data), "--view", "5")
    assert code == 0 and "1 training, 2 test images" in out.out
    code, out = run("acr", "export", "--data-dir", str(data))
    assert code == 0 and out.out == "subject,image,vote,excluded\n"
    code, out = run("acr", "export", "--data-dir", str(data), "--mos")
    assert code == 0 and out.out.splitlines()[1:] == ["test_00.png,0,,,", "test_01.png,0,,,"]
    for argv, message in (
            (["acr", "export", "--data-dir", str(tmp_path / "none")], "no database"),
            (["acr", "export", "--data-dir", str(data), "--study", "x"], "no study 'x'"),
            (["acr", "create", str(tmp_path / "imgs"), "--name", "cli", "--data-dir",
              str(data)], "exists"),
            (["acr", "serve", "--data-dir", str(data)], "no operator password"),
            (["acr", "serve", "--data-dir", str(data), "--password", "short"], "8 characters"),
            (["acr", "serve", "--password", "long enough", "--db", "nonsense://",
              "--data-dir", str(tmp_path / "unused")], "database"),
            (["acr", "serve", "--password", "long enough", "--db", "sqlite://",
              "--data-dir", str(tmp_path / "unused")], "in-memory"),
            (["acr", "serve", "--password", "long enough", "--data-dir", str(data),
              "--port", str(busy.getsockname()[1])], "cannot listen")):
        code, out = run(*argv)
        assert code == 2, argv
        assert message in out.err and out.err.count("\n") == 1, out.err
    busy.close()
    assert not (tmp_path / "none").exists() and not (tmp_path / "unused").exists()


def test_oversized_votes_and_files_in_text_fields_are_refused(env):
    study_id = create(env)
    token = register(env, study_id, "S1")
    trial = next_trial(env, token)
    time.sleep(VIEW_S)
    before = snapshot(env)
    body = ('{"trial": %d, "image": %d, "vote": 3, "pad": "%s"}'
            % (trial["trial"], trial["image"], "x" * 5000)).encode()
    r = env["client"].post(f"/s/{token}/vote", content=body,
                           headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert r.headers["x-content-type-options"] == "nosniff"
    assert snapshot(env) == before
    r = env["client"].post(f"/op/studies/{study_id}/subjects", auth=AUTH,
                           data=dict(csrf=env["csrf"], snellen_both=9, ishihara_read=17),
                           files=[("code", ("code.txt", b"S2", "text/plain"))])
    assert r.status_code == 400 and "must be text" in r.text
