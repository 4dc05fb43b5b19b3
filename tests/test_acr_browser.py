"""End to end in a real headless browser: two subjects, clicks and keys, reloads, a restart.

Debian's chromium (``/usr/bin/chromium``, or ``$HOLO2D_TEST_CHROMIUM``) driven by
Playwright for Python (a test dependency); skipped, with the reason, only where no
browser exists.
"""
from __future__ import annotations

import asyncio
import csv
import io
import os
import shutil

import playwright.async_api as playwright_api
import pytest

CHROMIUM = os.environ.get("HOLO2D_TEST_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)) and not shutil.which(CHROMIUM):
    pytest.skip(f"no browser: {CHROMIUM} does not exist (apt-get install chromium)",
                allow_module_level=True)

from _acr_helpers import Operator, ServerProcess, make_images  # noqa: E402

pytestmark = pytest.mark.browser
PASSWORD = "browser-test-password"
VIEW_S, VOTE_S = 0.3, 1.5
TIMEOUT_MS = 60_000  # a wait, not a speed check: a loaded 2-core machine needs the slack

# records every change of the subject page's stage with its time (ms)
STAGE_LOG = """
window.__log = [];
document.addEventListener("DOMContentLoaded", () => {
  new MutationObserver(() => window.__log.push([document.body.dataset.stage, performance.now()]))
    .observe(document.body, {attributes: true, attributeFilter: ["data-stage"]});
});
"""
# the colour of the image on screen (the test images are solid colours)
PIXEL = """() => {
  const img = document.getElementById("stimulus");
  const c = document.createElement("canvas");
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0);
  const d = g.getImageData(3, 3, 1, 1).data;
  return [d[0], d[1], d[2]];
}"""


class Subject:
    """One subject's browser tab, and what the test saw and cast there."""

    def __init__(self, page, code, colours):
        self.page, self.code, self.colours = page, code, colours
        self.cast = {}          # (phase, image name) -> vote or None
        self.logs = []

    async def start(self):
        await self.page.click("#start-button")

    async def at_vote(self):
        """Wait for the grey vote screen; return (phase, name) of the image just shown."""
        await self.page.wait_for_selector("body[data-stage=vote]", state="attached",
                                          timeout=TIMEOUT_MS)
        grey = await self.page.evaluate(
            "getComputedStyle(document.getElementById('vote')).backgroundColor")
        assert grey == "rgb(128, 128, 128)"
        assert await self.page.is_hidden("#stimulus")
        colour = tuple(await self.page.evaluate(PIXEL))
        return self.colours[colour]

    async def on_screen(self):
        """As soon as the vote screen is up: (phase, name) of the image just shown."""
        await self.page.wait_for_selector("body[data-stage=vote]", state="attached",
                                          timeout=TIMEOUT_MS)
        return self.colours[tuple(await self.page.evaluate(PIXEL))]

    async def vote(self, how, value):
        image = await self.at_vote()
        async with self.page.expect_response(
                lambda r: r.url.endswith("/vote") and r.request.method == "POST",
                timeout=TIMEOUT_MS) as info:
            if how == "click":
                await self.page.click(f"button.acr[data-vote='{value}']")
            else:
                await self.page.keyboard.press(str(value))
        assert (await info.value).status == 200
        self.cast[image] = value
        await self.left_vote()
        return image

    async def left_vote(self):
        """Wait until the page has moved on from this vote screen."""
        await self.page.wait_for_selector("body:not([data-stage=vote])", state="attached",
                                          timeout=TIMEOUT_MS)

    async def miss(self):
        image = await self.at_vote()
        async with self.page.expect_response(
                lambda r: r.url.endswith("/vote") and r.request.method == "POST",
                timeout=TIMEOUT_MS) as info:
            pass  # the vote time runs out
        response = await info.value
        assert response.status == 200
        assert response.request.post_data_json["vote"] is None
        self.cast[image] = None
        await self.left_vote()
        return image

    async def reload(self):
        self.logs.append(await self.page.evaluate("window.__log"))
        await self.page.reload()
        await self.page.wait_for_selector("#start-button", state="visible")
        await self.start()

    async def at_break(self):
        await self.page.wait_for_selector("body[data-stage=break]", state="attached",
                                          timeout=TIMEOUT_MS)

    async def finish(self):
        await self.page.wait_for_selector("body[data-stage=done]", state="attached",
                                          timeout=TIMEOUT_MS)
        self.logs.append(await self.page.evaluate("window.__log"))


async def _operator_setup(context, url, folder):
    """Create the study and register the subjects through the operator pages."""
    page = await context.new_page()
    await page.goto(url + "/op/")
    form = page.locator("#create")
    await form.locator("input[name=folder]").fill(str(folder))
    await form.locator("input[name=name]").fill("browser")
    await form.locator("input[name=view_s]").fill(str(VIEW_S))
    await form.locator("input[name=vote_s]").fill(str(VOTE_S))
    await form.locator("input[name=n_subjects]").fill("2")
    await form.locator("#create-from-folder").click()
    await page.wait_for_url("**/op/studies/*")
    study_id = int(page.url.rsplit("/", 1)[1])
    links = {}
    for code in ("S1", "S2"):
        reg = page.locator("#register")
        await reg.locator("input[name=code]").fill(code)
        await reg.locator("input[name=snellen_both]").fill("9")
        await reg.locator("input[name=ishihara_read]").fill("17")
        await reg.locator("button[type=submit]").click()
        await page.wait_for_selector(f"tr[data-code={code}] a.subject-link")
        links[code] = await page.locator(f"tr[data-code={code}] a.subject-link").get_attribute(
            "href")
    assert links["S1"] != links["S2"]
    await page.goto(url + f"/op/studies/{study_id}/progress")
    assert await page.locator("#progress tbody tr").count() == 2
    await page.close()
    return study_id, links


async def _session(tmp_path, server, colours):
    async with playwright_api.async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            operator = await browser.new_context(
                http_credentials={"username": "operator", "password": PASSWORD})
            study_id, links = await _operator_setup(operator, server.url,
                                                    tmp_path / "images")
            subjects = []
            for code in ("S1", "S2"):
                context = await browser.new_context(viewport={"width": 1280, "height": 720})
                await context.add_init_script(STAGE_LOG)
                page = await context.new_page()
                await page.goto(server.url + links[code])
                subjects.append(Subject(page, code, colours))
            a, b = subjects
            down, back = asyncio.Event(), asyncio.Event()

            async def through_break(s):
                await s.at_break()
                await down.wait()                       # the server is stopped now
                await s.page.click("#continue-button")  # the page waits for the server
                await s.page.wait_for_selector("#status:not(.hidden)", timeout=TIMEOUT_MS)
                assert "Waiting for the test server" in await s.page.inner_text("#status")
                await back.wait()

            async def subject_a():
                await a.start()
                await a.vote("click", 5)
                await a.vote("key", 4)
                await through_break(a)
                await a.vote("key", 3)
                shown = await a.on_screen()           # reload on the vote screen:
                await a.reload()                      # the same image comes again
                assert await a.vote("key", 2) == shown
                await a.miss()
                await a.vote("click", 1)
                await a.finish()

            async def subject_b():
                await b.start()
                await b.vote("key", 1)
                await b.vote("click", 2)
                await through_break(b)
                await b.vote("click", 3)
                voted = await b.vote("key", 4)        # reload right after a vote:
                await b.reload()                      # the next image comes
                assert await b.vote("key", 5) != voted
                await b.miss()
                await b.finish()

            async def restart():
                while not all([await s.page.evaluate("document.body.dataset.stage")
                               == "break" for s in subjects]):
                    await asyncio.sleep(0.05)
                await asyncio.to_thread(server.stop)
                down.set()
                await asyncio.sleep(1.0)
                await asyncio.to_thread(server.start)
                back.set()

            await asyncio.gather(subject_a(), subject_b(), restart())
            return study_id, subjects
        finally:
            await browser.close()


def _check_timing(subject):
    """Every image was on screen for the view time, then the grey screen came."""
    for log in subject.logs:
        stages = [s for s, _ in log]
        for (stage, t0), (after, t1) in zip(log, log[1:]):
            if stage == "view":
                assert after == "vote"
                assert t1 - t0 >= VIEW_S * 1000 - 20
            if stage == "vote" and after == "view":
                assert t1 - t0 <= VOTE_S * 1000 + 3000
        assert "view" in stages and "vote" in stages


def test_two_subjects_vote_reload_restart_and_export(tmp_path):
    from scipy import stats

    colours = make_images(tmp_path / "images", 2, 4, size=(320, 200))
    server = ServerProcess(tmp_path / "data", PASSWORD)
    server.start()
    try:
        study_id, subjects = asyncio.run(_session(tmp_path, server, colours))
        op = Operator(server.url, PASSWORD)
        votes = list(csv.DictReader(io.StringIO(op.votes_csv(study_id))))
        mos = list(csv.DictReader(io.StringIO(op.mos_csv(study_id))))
        training = list(csv.DictReader(io.StringIO(op.client.get(
            f"/op/studies/{study_id}/votes.csv?phase=training").text)))
        op.close()
    finally:
        server.stop()
    for s in subjects:
        _check_timing(s)
        assert len(s.cast) == 6                       # every image answered once
    expected = {(s.code, name): "" if v is None else str(v)
                for s in subjects for (phase, name), v in s.cast.items() if phase == "test"}
    assert {(r["subject"], r["image"]): r["vote"] for r in votes} == expected
    assert len(votes) == len(expected) == 8 and {r["excluded"] for r in votes} == {"0"}
    assert {(r["subject"], r["image"]): r["vote"] for r in training} == {
        (s.code, name): str(v) for s in subjects for (phase, name), v in s.cast.items()
        if phase == "training"}
    assert [r["image"] for r in mos] == [f"test_{i:02d}.png" for i in range(4)]
    for row in mos:
        scores = [v - 1 for s in subjects for (phase, name), v in s.cast.items()
                  if name == row["image"] and v is not None]
        assert int(row["n"]) == len(scores)
        if scores:
            assert float(row["mos"]) == pytest.approx(sum(scores) / len(scores), abs=1e-4)
        if len(scores) == 2 and scores[0] != scores[1]:
            lo, hi = stats.t.interval(0.95, 1, loc=sum(scores) / 2, scale=stats.sem(scores))
            assert (float(row["ci95_low"]), float(row["ci95_high"])) == \
                pytest.approx((lo, hi), abs=1e-4)
        elif len(scores) < 2:
            assert row["ci95_low"] == row["ci95_high"] == ""
