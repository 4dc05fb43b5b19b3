"""The ACR app in-process (FastAPI's TestClient): the ``env`` fixture and helpers."""
from __future__ import annotations

import html
import io
import os
import re
import time
import warnings

import pytest
from PIL import Image
from sqlalchemy import select

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note about httpx vs. httpx2
    from fastapi.testclient import TestClient

from _acr_helpers import make_images
from holo2d.acr.app import create_app
from holo2d.acr.db import Subject, Trial

__all__ = ["PASSWORD", "AUTH", "VIEW_S", "env", "settings", "create", "register",
           "shown_settings", "post_settings", "next_trial", "cast_vote", "snapshot", "play", "png"]

PASSWORD = "correct horse"
AUTH = ("operator", PASSWORD)
VIEW_S = 0.05


def settings(**extra):
    data = dict(name="pilot", view_s=VIEW_S, vote_s=2, n_subjects=4, label5="Excellent",
                label4="Good", label3="Fair", label2="Poor", label1="Bad", snellen_lines=11,
                snellen_pass=8, ishihara_plates=17, ishihara_pass=17)
    data.update(extra)
    return data


# HOLO2D_ACR_TEST_PG=postgresql+psycopg://user:pw@host/db runs these tests on PostgreSQL too
# (the tables in that database are dropped first)
DATABASES = ["sqlite"] + (["postgresql"] if os.environ.get("HOLO2D_ACR_TEST_PG") else [])


@pytest.fixture(params=DATABASES)
def env(tmp_path, request):
    images = tmp_path / "images"
    make_images(images, 2, 4)
    db_url = None
    if request.param == "postgresql":
        from holo2d.acr.db import Base, make_engine

        db_url = os.environ["HOLO2D_ACR_TEST_PG"]
        engine = make_engine(db_url)
        Base.metadata.drop_all(engine)
        engine.dispose()
    app = create_app(db_url, password=PASSWORD, data_dir=tmp_path / "data")
    db_url = db_url or f"sqlite:///{tmp_path / 'data' / 'acr.sqlite3'}"
    client = TestClient(app)
    page = client.get("/op/", auth=AUTH)
    csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    yield dict(app=app, client=client, csrf=csrf, images=images, tmp=tmp_path, db=db_url)
    client.close()
    app.state.fast_engine.dispose()
    app.state.engine.dispose()


def create(env, **extra):
    r = env["client"].post("/op/studies", auth=AUTH, follow_redirects=False,
                           data=dict(settings(**extra), csrf=env["csrf"],
                                     folder=str(env["images"])))
    assert r.status_code == 303, r.text
    return int(r.headers["location"].rsplit("/", 1)[1])


def register(env, study_id, code, **screening):
    data = dict(csrf=env["csrf"], code=code, snellen_both=9, ishihara_read=17)
    data.update(screening)
    r = env["client"].post(f"/op/studies/{study_id}/subjects", auth=AUTH, data=data,
                           follow_redirects=False)
    assert r.status_code == 303, r.text
    with env["app"].state.sessionmaker() as session:
        subject = session.scalar(select(Subject).where(Subject.code == code,
                                                       Subject.study_id == study_id))
        return subject.token


def shown_settings(env, study_id):
    """The settings form's record of what it showed, read from the study page."""
    page = env["client"].get(f"/op/studies/{study_id}", auth=AUTH).text
    return html.unescape(re.search(r'name="shown_settings" value="([^"]*)"', page).group(1))


def post_settings(env, study_id, shown=None, **change):
    shown = shown_settings(env, study_id) if shown is None else shown
    return env["client"].post(f"/op/studies/{study_id}/settings", auth=AUTH,
                              data=dict(settings(**change), csrf=env["csrf"],
                                        shown_settings=shown), follow_redirects=False)


def next_trial(env, token):
    r = env["client"].get(f"/s/{token}/next")
    assert r.status_code == 200, r.text
    return r.json()


def cast_vote(env, token, trial, vote, wait=True):
    if wait:
        time.sleep(VIEW_S)
    return env["client"].post(f"/s/{token}/vote", json=dict(
        trial=trial["trial"], image=trial["image"], show=trial["show"], vote=vote))


def snapshot(env):
    with env["app"].state.sessionmaker() as session:
        return [(t.id, t.status, t.vote, t.shows, t.shown_at, t.answered_at)
                for t in session.scalars(select(Trial).order_by(Trial.id))]


def play(env, token, votes):
    """Vote ``votes`` (1-5 or None) in order; returns {image id: vote} of the test phase."""
    cast = {}
    for v in votes:
        trial = next_trial(env, token)
        assert not trial["done"]
        r = cast_vote(env, token, trial, v)
        assert r.status_code == 200, r.text
        if trial["phase"] == "test":
            cast[trial["image"]] = v
    return cast


def png(colour=(10, 20, 30), fmt="PNG", size=(32, 24)):
    buf = io.BytesIO()
    Image.new("RGB", size, colour).save(buf, fmt)
    return buf.getvalue()
