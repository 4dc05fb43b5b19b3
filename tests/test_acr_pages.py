"""The operator's pages as HTML: results, forms that keep what was typed, labels."""
from __future__ import annotations

import csv
import html
import io
import re

import pytest

from _acr_client import AUTH, create, env, play, post_settings, register, settings  # noqa: F401
from holo2d.acr.chart import mos_chart


def _study_page(env, study_id):
    return env["client"].get(f"/op/studies/{study_id}", auth=AUTH).text


def test_the_study_page_shows_mos_and_ci_once_there_are_votes(env):
    study_id = create(env)
    page = _study_page(env, study_id)
    assert 'id="no-results"' in page and 'id="mos-table"' not in page
    for code, votes in (("S1", [3, 3, 5, 4, 2, 1]), ("S2", [1, 1, 4, 4, 4, 2]),
                        ("S3", [2, 2, 1, 5, 3, 3])):
        play(env, register(env, study_id, code), votes)
    page = _study_page(env, study_id)
    mos = list(csv.DictReader(io.StringIO(env["client"].get(
        f"/op/studies/{study_id}/mos.csv", auth=AUTH).text)))
    rows = re.findall(r'<tr data-image="([^"]+)"><td>[^<]*</td><td class="num">(\d+)</td>\s*'
                      r'<td class="num">([^<]+)</td>\s*<td class="num">([^<]+)</td>', page)
    assert [(r[0], r[1]) for r in rows] == [(m["image"], m["n"]) for m in mos]
    for (_, _, shown_mos, shown_ci), m in zip(rows, mos):
        assert shown_mos == f"{float(m['mos']):.2f}"
        assert shown_ci == (f"{float(m['ci95_low']):.2f} to {float(m['ci95_high']):.2f}"
                            if m["ci95_low"] else "-")
    assert page.count("<circle ") == 4    # one dot per test image in the chart


def test_mos_chart_geometry_and_clipping():
    chart = mos_chart([dict(image="a", n=3, mos=2.0, low=1.0, high=3.0),
                       dict(image="b", n=2, mos=0.5, low=-3.0, high=4.5),
                       dict(image="c", n=0, mos=None, low=None, high=None)],
                      width=640, label_w=220)
    x0, x1 = chart["x0"], chart["x1"]
    assert [t[1] for t in chart["ticks"]] == [0, 1, 2, 3, 4]
    a, b, c = chart["bars"]
    assert a["x"] == pytest.approx((x0 + x1) / 2, abs=0.1)
    assert (a["lo"], a["hi"]) == pytest.approx((x0 + (x1 - x0) / 4, x0 + 3 * (x1 - x0) / 4),
                                               abs=0.1)
    assert (b["lo"], b["hi"], b["clipped_low"], b["clipped_high"]) == (x0, x1, True, True)
    assert (c["x"], c["lo"]) == (None, None)
    assert a["y"] < b["y"] < c["y"] < chart["height"]


def test_one_create_form_and_counts_in_words(env):
    index = env["client"].get("/op/", auth=AUTH).text
    assert index.count('name="view_s"') == 1 and index.count("<form") == 2  # + logout
    assert 'formaction="/op/studies"' in index
    assert f'formaction="/op/studies/upload?csrf={env["csrf"]}"' in index
    study_id = create(env, n_subjects=1)
    assert "2 training images, 4 test images" in _study_page(env, study_id)
    assert "0 of 1 subject registered" in _study_page(env, study_id)


def test_screening_boxes_have_labels_and_locked_settings_look_locked(env):
    study_id = create(env)
    page = _study_page(env, study_id)
    readonly = re.compile(r"<input[^>]*\sreadonly[\s>]")
    assert 'class="locked"' not in page and not readonly.search(page)
    token = register(env, study_id, "S1")
    page = _study_page(env, study_id)
    row = page[page.index('data-code="S1"'):]
    row = row[:row.index("</tr>")]
    for label, name in (("L", "snellen_left"), ("R", "snellen_right"),
                        ("both", "snellen_both"), ("Ishihara", "ishihara_read")):
        assert re.search(rf'<label>{label} <input name="{name}"', row), label
    assert f'data-copy="http://testserver/s/{token}"' in row
    # all settings but the number of subjects: name, 2 times, 5 labels, 4 screening marks
    assert page.count('class="locked"') == 3 and len(readonly.findall(page)) == 12
    assert not re.search(r'name="n_subjects"[^>]*readonly', page)


def test_a_refused_form_comes_back_filled_in_on_its_page(env):
    client = env["client"]
    # the create form: the settings as typed, the message above
    r = client.post("/op/studies", auth=AUTH, data=dict(
        settings(name="typed name", view_s="0", vote_s="7"), csrf=env["csrf"],
        folder=str(env["images"])))
    assert r.status_code == 400 and "view_s = 0 s is outside" in r.text
    assert 'value="typed name"' in r.text and 'value="7"' in r.text
    assert f'value="{html.escape(str(env["images"]))}"' in r.text
    # the registration form, on the study's page
    study_id = create(env)
    r = client.post(f"/op/studies/{study_id}/subjects", auth=AUTH, data=dict(
        csrf=env["csrf"], code="Jane Doe", snellen_both="9", ishihara_read="16"))
    assert r.status_code == 400 and "must be 1-40 letters" in r.text
    assert "<h1>pilot</h1>" in r.text and 'value="Jane Doe"' in r.text
    assert 'name="ishihara_read" type="number" min="0" max="17" required value="16"' in r.text
    # the settings form keeps the typed values too
    register(env, study_id, "S1")
    r = post_settings(env, study_id, vote_s="9")
    assert r.status_code == 400 and "only the number of subjects" in r.text
    assert re.search(r'name="vote_s"[^>]*value="9"', r.text)
    # elsewhere: the error page, with a way back to the study
    r = client.post(f"/op/studies/{study_id}/subjects/1/screening", auth=AUTH,
                    data=dict(csrf=env["csrf"], snellen_both="99", ishihara_read="17"))
    assert r.status_code == 400 and f'href="/op/studies/{study_id}" id="back"' in r.text
