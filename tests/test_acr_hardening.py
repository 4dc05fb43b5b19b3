"""The ACR app against the defects an attack test found, one test per defect."""
from __future__ import annotations

import csv
import hashlib
import hmac
import html
import io
import warnings

import pytest
from sqlalchemy import select

from _acr_client import (AUTH, PASSWORD, cast_vote, create, env, next_trial,  # noqa: F401
                         png, post_settings, register, settings, shown_settings, snapshot)
from holo2d.acr import core
from holo2d.acr.app import create_app
from holo2d.acr.db import Image, Subject
from holo2d.acr.export import safe_cell
from holo2d.errors import InputError

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


# ---------------------------------------------------------------- (1) password guessing

def test_wrong_passwords_are_throttled_per_client(env):
    app = env["app"]
    now = [1000.0]
    app.state.acr.throttle.clock = lambda: now[0]
    attacker = TestClient(app, client=("10.0.0.66", 4000))
    for _ in range(30):
        assert attacker.get("/op/", auth=("operator", "guess")).status_code == 401
    r = attacker.get("/op/", auth=AUTH)          # even the right password waits now
    assert r.status_code == 429 and r.headers["retry-after"] == "1"
    assert "too many wrong passwords" in r.json()["detail"]
    # another client logs in, and its own wrong passwords are plain 401s
    assert env["client"].get("/op/", auth=AUTH).status_code == 200
    other = TestClient(app, client=("10.0.0.7", 4000))
    assert other.get("/op/", auth=("operator", "guess")).status_code == 401
    assert other.get("/op/", auth=AUTH).status_code == 200
    # after the wait one more guess, then a longer wait: 1 s, 2 s, 4 s ...
    waits = []
    for _ in range(4):
        now[0] += int(attacker.get("/op/", auth=AUTH).headers["retry-after"])
        assert attacker.get("/op/", auth=("operator", "guess")).status_code == 401
        waits.append(int(attacker.get("/op/", auth=AUTH).headers["retry-after"]))
    assert waits == [2, 4, 8, 16]
    now[0] += 16
    assert attacker.get("/op/", auth=AUTH).status_code == 200   # the count starts again
    assert attacker.get("/op/", auth=("operator", "guess")).status_code == 401
    assert attacker.get("/op/", auth=AUTH).status_code == 200


@pytest.mark.parametrize("password", ["        ", "  short  ", "seven77", "", None])
def test_blank_or_short_passwords_are_refused_at_start(tmp_path, password):
    with pytest.raises(InputError, match="password"):
        create_app(None, password=password, data_dir=tmp_path / "data")
    assert not (tmp_path / "data").exists()


def test_serve_refuses_eight_spaces(tmp_path, capsys):
    from holo2d.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["acr", "serve", "--password", " " * 8, "--data-dir", str(tmp_path / "d")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "8 characters" in err and err.count("\n") == 1


# ---------------------------------------------------------------- (2) image files

def _first_image(env, token):
    """The image row of the subject's first trial and its stored file."""
    with env["app"].state.sessionmaker() as session:
        subject = session.scalar(select(Subject).where(Subject.token == token))
        image = subject.trials[0].image
        return image.id, image.name, env["tmp"] / "data" / image.path


@pytest.mark.parametrize("damage", ["delete", "replace"])
def test_a_bad_image_file_pauses_the_session_and_the_operator_sees_it(env, damage):
    client = env["client"]
    study_id = create(env)
    token = register(env, study_id, "S1")
    image_id, name, path = _first_image(env, token)
    good = path.read_bytes()
    if damage == "delete":
        path.unlink()
    else:
        path.write_bytes(png((1, 2, 3), size=(96, 64)))   # a valid image, other bytes
    before = snapshot(env)
    for _ in range(3):                                   # asked again: the same answer
        r = client.get(f"/s/{token}/next")
        assert r.status_code == 409 and r.json()["paused"] is True
        assert "call the operator" in r.json()["detail"] and name not in r.json()["detail"]
    assert snapshot(env) == before                       # nothing marked shown, no loop
    problem = "missing" if damage == "delete" else "SHA-256 differs"
    progress = client.get(f"/op/studies/{study_id}/progress", auth=AUTH).text
    assert name in progress and problem in progress
    listed = client.get(f"/op/studies/{study_id}/progress.json", auth=AUTH).json()
    assert [(p["image"], problem in p["problem"]) for p in listed["image_problems"]] == \
        [(name, True)]
    # the study page's check finds it too, and the operator's own view refuses the file
    r = client.post(f"/op/studies/{study_id}/verify", auth=AUTH, data=dict(csrf=env["csrf"]))
    assert r.status_code == 200 and name in r.text and "match their SHA-256" not in r.text
    assert client.get(f"/op/studies/{study_id}/images/{image_id}", auth=AUTH).status_code == 409
    # restored: the session goes on with that image, and the problem is gone
    path.write_bytes(good)
    trial = next_trial(env, token)
    assert trial["image"] == image_id
    image = client.get(trial["image_url"])
    assert image.status_code == 200 and image.content == good
    assert client.get(f"/op/studies/{study_id}/progress.json",
                      auth=AUTH).json()["image_problems"] == []
    r = client.post(f"/op/studies/{study_id}/verify", auth=AUTH, data=dict(csrf=env["csrf"]))
    assert "All 6 image files match their SHA-256" in r.text


def test_a_file_changed_while_on_screen_is_not_served(env):
    study_id = create(env)
    token = register(env, study_id, "S1")
    trial = next_trial(env, token)
    with env["app"].state.sessionmaker() as session:
        image = session.get(Image, trial["image"])
        path, name = env["tmp"] / "data" / image.path, image.name
    path.write_bytes(png((9, 9, 9), size=(96, 64)))
    r = env["client"].get(trial["image_url"])
    assert r.status_code == 409 and r.json()["paused"] is True
    assert name in env["client"].get(f"/op/studies/{study_id}/progress", auth=AUTH).text


# ---------------------------------------------------------------- (3) CSV formulas

def test_exported_cells_never_start_a_formula(env):
    names = ["=HYPERLINK(1).png", "+1.png", "-2.png", "@SUM(A1).png", "plain.png"]
    r = env["client"].post(
        f"/op/studies/upload?csrf={env['csrf']}", auth=AUTH, follow_redirects=False,
        data=settings(name="formulas", view_s=0.05),
        files=[("test", (n, png((10 * i, 0, 0)), "image/png")) for i, n in enumerate(names)])
    assert r.status_code == 303, r.text
    study_id = int(r.headers["location"].rsplit("/", 1)[1])
    for code, votes in (("-S1", [1, 2, 3, 4, 5]), ("S2", [5, 5, 1, 1, 3])):
        token = register(env, study_id, code)
        for v in votes:
            assert cast_vote(env, token, next_trial(env, token), v).status_code == 200
    cells = []
    for what in ("votes", "mos"):
        text = env["client"].get(f"/op/studies/{study_id}/{what}.csv", auth=AUTH).text
        cells += [c for row in csv.reader(io.StringIO(text)) for c in row]
    risky = [c for c in cells if c[:1] in ("=", "+", "-", "@", "\t", "\r")]
    for cell in risky:  # only numbers (a CI bound below 0) may start with a sign
        float(cell)
    texts = set(cells)
    assert {"'=HYPERLINK(1).png", "'+1.png", "'-2.png", "'@SUM(A1).png", "plain.png",
            "'-S1"} <= texts
    assert not texts & set(names[:4])
    assert [safe_cell(x) for x in ("\tx", "\rx", "a=b", "")] == ["'\tx", "'\rx", "a=b", ""]


# ---------------------------------------------------------------- (4) no 500s

@pytest.mark.parametrize("path", ["/op/studies/{big}", "/op/studies/{big}/progress",
                                  "/op/studies/1/images/{big}", "/op/studies/{big}/votes.csv"])
def test_ids_out_of_range_give_422_with_one_line(env, path):
    create(env)
    r = env["client"].get(path.format(big=2**63), auth=AUTH)
    assert r.status_code == 422
    text = r.json()["detail"] if path.endswith(".csv") else r.text
    assert "9223372036854775807" in text
    assert env["client"].get("/op/studies/9223372036854775807", auth=AUTH).status_code == 404


def test_forms_posted_to_ids_out_of_range_give_422(env):
    create(env)
    for path in ("/op/studies/{big}/subjects", "/op/studies/{big}/settings",
                 "/op/studies/1/subjects/{big}/screening", "/op/studies/{big}/verify"):
        r = env["client"].post(path.format(big=2**63), auth=AUTH, data=dict(
            settings(), csrf=env["csrf"], code="S1", snellen_both=9, ishihara_read=17))
        assert r.status_code == 422 and "9223372036854775807" in r.text, path


def test_subject_ids_out_of_range_give_4xx(env):
    study_id = create(env)
    token = register(env, study_id, "S1")
    trial = next_trial(env, token)
    before = snapshot(env)
    assert env["client"].get(f"/s/{token}/image/{2**63}").status_code == 422
    for key in ("trial", "image", "show"):
        r = env["client"].post(f"/s/{token}/vote", json=dict(
            dict(trial=trial["trial"], image=trial["image"], show=trial["show"], vote=3),
            **{key: 2**63}))
        assert r.status_code == 422 and isinstance(r.json()["detail"], str), key
    assert snapshot(env) == before


def test_the_same_name_created_at_once_gives_400(env, monkeypatch):
    create(env)
    # the race: both requests pass the name check before either commits
    monkeypatch.setattr(core, "_name_taken", lambda *a, **k: False)
    r = env["client"].post("/op/studies", auth=AUTH, data=dict(
        settings(), csrf=env["csrf"], folder=str(env["images"])))
    assert r.status_code == 400 and "a study named 'pilot' exists" in html.unescape(r.text)
    assert len(list((env["tmp"] / "data" / "studies").iterdir())) == 1   # nothing left over


# ---------------------------------------------------------------- (5) uploads

@pytest.fixture
def small_upload(tmp_path, monkeypatch):
    """An app that takes uploads up to 1 MiB, a spy on the multipart parser, a temp dir."""
    from starlette import formparsers

    spool = tmp_path / "spool"
    spool.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(spool))
    parsed = []
    original = formparsers.MultiPartParser.parse

    async def spy(self):
        parsed.append(1)
        return await original(self)

    monkeypatch.setattr(formparsers.MultiPartParser, "parse", spy)
    app = create_app(None, password=PASSWORD, data_dir=tmp_path / "data",
                     max_upload_bytes=2**20)
    client = TestClient(app)
    yield client, app.state.acr.csrf, parsed, spool, tmp_path / "data"
    client.close()


def test_uploads_are_refused_before_the_body_is_stored(small_upload):
    client, csrf, parsed, spool, data = small_upload
    big = [("test", ("big.png", b"\0" * (3 * 2**20), "image/png"))]
    for url, status in (("/op/studies/upload", 403), ("/op/studies/upload?csrf=wrong", 403),
                        (f"/op/studies/upload?csrf={csrf}", 413)):
        r = client.post(url, auth=AUTH, data=settings(name="big"), files=big)
        assert r.status_code == status, (url, r.text)
        assert parsed == [] and list(spool.iterdir()) == []
        assert not list(data.glob("upload-*")) and not list(data.glob("studies/*"))
    r = client.post(f"/op/studies/upload?csrf={csrf}", auth=AUTH, data=settings(name="big"),
                    files=big, headers={"sec-fetch-site": "cross-site"})
    assert r.status_code == 403 and parsed == []
    r = client.post("/op/studies", auth=AUTH, data=dict(settings(), csrf=csrf,
                                                        folder="x" * 70000))
    assert r.status_code == 413
    # under the limit it is read (so the spy sees a parse when there is one)
    r = client.post(f"/op/studies/upload?csrf={csrf}", auth=AUTH, follow_redirects=False,
                    data=settings(name="small"), files=[("test", ("a.png", png(), "image/png"))])
    assert r.status_code == 303 and parsed == [1]


# ---------------------------------------------------------------- (6) two operators

def test_a_stale_settings_form_is_refused_and_says_what_changed(env):
    study_id = create(env)
    stale = shown_settings(env, study_id)              # operator A opens the page
    assert post_settings(env, study_id, vote_s="3").status_code == 303  # B saves first
    r = post_settings(env, study_id, shown=stale, vote_s="5", n_subjects="9")  # A saves
    assert r.status_code == 409 and r.headers["content-type"].startswith("text/html")
    assert "vote_s 2.0 -&gt; 3.0" in r.text and "nothing was saved" in r.text
    with env["app"].state.sessionmaker() as session:
        study = session.get(core.Study, study_id)
        assert (study.vote_s, study.n_subjects) == (3.0, 4)
    r = env["client"].post(f"/op/studies/{study_id}/settings", auth=AUTH,
                           data=dict(settings(), csrf=env["csrf"]))
    assert r.status_code == 400 and "reload the page" in r.text


# ---------------------------------------------------------------- (7) two tabs

def test_a_vote_from_a_tab_whose_trial_was_shown_again_elsewhere_is_refused(env):
    study_id = create(env)
    token = register(env, study_id, "S1")
    tab_a = next_trial(env, token)
    tab_b = next_trial(env, token)                      # the same link in a second tab
    assert tab_b["trial"] == tab_a["trial"] and tab_b["show"] == tab_a["show"] + 1
    before = snapshot(env)
    r = cast_vote(env, token, tab_a, 5)
    assert r.status_code == 409 and "another tab" in r.json()["detail"]
    assert r.json()["reason"] == "shown_elsewhere"
    assert snapshot(env) == before
    assert cast_vote(env, token, tab_b, 2, wait=False).status_code == 200


# ---------------------------------------------------------------- (8) token, logout

def test_the_form_token_is_random_per_process(tmp_path):
    apps = [create_app(None, password=PASSWORD, data_dir=tmp_path / f"d{i}") for i in (0, 1)]
    tokens = [a.state.acr.csrf for a in apps]
    derived = hmac.new(PASSWORD.encode(), b"holo2d-acr-csrf", hashlib.sha256).hexdigest()
    assert tokens[0] != tokens[1] and derived not in tokens and len(tokens[0]) >= 40
    client = TestClient(apps[1])
    r = client.post("/op/studies", auth=AUTH, data=dict(settings(), csrf=tokens[0],
                                                        folder=str(tmp_path)))
    assert r.status_code == 403


def test_logout_asks_for_the_password_again(env):
    client = env["client"]
    r = client.post("/op/logout", auth=AUTH, data=dict(csrf=env["csrf"]))
    assert r.status_code == 200 and "Logged out" in r.text
    assert "holo2d_acr_logout" in client.cookies
    r = client.get("/op/", auth=AUTH)                  # the browser's cached password
    assert r.status_code == 401 and r.headers["www-authenticate"].startswith("Basic")
    assert "holo2d_acr_logout" not in client.cookies   # the 401 cleared the marker
    assert client.get("/op/", auth=AUTH).status_code == 200   # typed in again
    assert client.post("/op/logout", auth=AUTH, data={}).status_code == 403
