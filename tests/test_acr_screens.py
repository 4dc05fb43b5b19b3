"""What a subject and the operator see, in a real headless browser.

The countdown bar moves; no vote button looks chosen before the subject
chooses, even with the mouse left over one; unknown and finished links get a
page that says so; a tab whose image went on in another tab stops; the study page
shows the MOS once there are votes.
Debian's chromium through Playwright, as in ``test_acr_browser.py``.
"""
from __future__ import annotations

import asyncio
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
PASSWORD = "screens-test-password"
TIMEOUT_MS = 60_000  # a wait, not a speed check: a loaded 2-core machine needs the slack
VOTE_S = 3.0
# when the vote screen came up (page clock, ms)
VOTE_START = """
document.addEventListener("DOMContentLoaded", () => {
  new MutationObserver(() => {
    if (document.body.dataset.stage === "vote") window.__voteStart = performance.now();
  }).observe(document.body, {attributes: true, attributeFilter: ["data-stage"]});
});
"""
# seconds since the vote screen came up, and the countdown fill's horizontal scale
FILL_SCALE = """() => {
  const m = getComputedStyle(document.getElementById("timebar-fill")).transform;
  return [(performance.now() - window.__voteStart) / 1000,
          m === "none" ? 1 : new DOMMatrixReadOnly(m).a];
}"""
BUTTON_LOOK = """() => Array.from(document.querySelectorAll("button.acr")).map((b) => {
  const s = getComputedStyle(b);
  return [b.dataset.vote, s.backgroundColor, s.borderColor, s.outlineStyle];
})"""
PLAIN = ["rgb(154, 154, 154)", "rgb(85, 85, 85)", "none"]   # #9a9a9a, #555, no outline


async def _vote_screen(page):
    await page.wait_for_selector("body[data-stage=vote]", state="attached",
                                 timeout=TIMEOUT_MS)
    return await page.evaluate("performance.now()")


async def _screens(url, study_id, link, second, uploads):
    seen = {}
    async with playwright_api.async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            operator = await browser.new_context(
                http_credentials={"username": "operator", "password": PASSWORD},
                permissions=["clipboard-read", "clipboard-write"])
            op = await operator.new_page()
            await op.goto(f"{url}/op/studies/{study_id}")
            seen["before"] = await op.locator("#no-results").inner_text()
            seen["mos_rows_before"] = await op.locator("#mos-table tbody tr").count()
            copy = op.locator("tr[data-code=S1] button.copy")
            await copy.click()
            await op.wait_for_function("() => document.querySelector("
                                       "'tr[data-code=S1] button.copy').textContent == 'Copied'")
            seen["copied"] = await op.evaluate("navigator.clipboard.readText()")
            # the one create form, its upload button
            await op.goto(f"{url}/op/")
            form = op.locator("#create")
            await form.locator("input[name=name]").fill("uploaded")
            await form.locator("input[name=test]").set_input_files(uploads)
            await form.locator("#create-from-upload").click()
            await op.wait_for_url("**/op/studies/*")
            seen["uploaded"] = await op.locator("#summary").inner_text()

            context = await browser.new_context(viewport={"width": 1280, "height": 720})
            await context.add_init_script(VOTE_START)
            page = await context.new_page()
            await page.goto(url + link)
            await page.click("#start-button")
            # first vote screen: the countdown's fill at about 0.2 s and 1 s into the vote
            await _vote_screen(page)
            samples = []
            for at in (0.2, 1.0):
                elapsed = (await page.evaluate(FILL_SCALE))[0]
                await page.wait_for_timeout(max(0, (at - elapsed) * 1000))
                samples.append(await page.evaluate(FILL_SCALE))
            seen["countdown"] = samples
            # vote with the mouse; it stays over the button for the next vote screen
            await page.hover("button.acr[data-vote='5']")
            seen["hover_before"] = await page.evaluate(BUTTON_LOOK)
            await page.click("button.acr[data-vote='5']")
            await page.wait_for_selector("body:not([data-stage=vote])", state="attached",
                                         timeout=TIMEOUT_MS)
            await _vote_screen(page)
            seen["look_fresh"] = await page.evaluate(BUTTON_LOOK)
            box = await page.locator("button.acr[data-vote='5']").bounding_box()
            await page.mouse.move(box["x"] + box["width"] / 2 + 12, box["y"] + box["height"] / 2)
            await page.wait_for_timeout(50)
            seen["look_moved"] = await page.evaluate(BUTTON_LOOK)
            await page.keyboard.press("2")
            await page.wait_for_selector("body[data-stage=done]", state="attached",
                                         timeout=TIMEOUT_MS)
            # the same link again: finished; a made-up link: unknown
            for key, target in (("finished", url + link), ("unknown", url + "/s/" + "x" * 43)):
                response = await page.goto(target)
                seen[key] = (response.status, response.headers["content-type"],
                             await page.inner_text("body"),
                             await page.locator("#start-button").count())
            # one link in two tabs: the older tab's vote is refused and that tab stops
            newer = await (await browser.new_context()).new_page()
            await newer.goto(url + second)
            older = await context.new_page()
            await older.goto(url + second)
            await older.click("#start-button")
            await _vote_screen(older)
            await newer.click("#start-button")
            await newer.wait_for_selector("body[data-stage=view]", state="attached",
                                          timeout=TIMEOUT_MS)
            await older.keyboard.press("3")   # (or its vote time runs out: refused the same)
            await older.wait_for_selector("body[data-stage=paused]", state="attached",
                                          timeout=TIMEOUT_MS)
            seen["older_text"] = await older.inner_text("#paused")
            await op.goto(f"{url}/op/studies/{study_id}")
            seen["mos_rows"] = await op.locator("#mos-table tbody tr").all_inner_texts()
            seen["dots"] = await op.locator("#mos-chart circle").count()
        finally:
            await browser.close()
    return seen


def test_vote_screens_pages_and_the_mos_table(tmp_path):
    make_images(tmp_path / "images", 0, 2, size=(320, 200))
    with ServerProcess(tmp_path / "data", PASSWORD) as server:
        op = Operator(server.url, PASSWORD)
        study_id = op.create_study(tmp_path / "images", "screens", view_s=0.3, vote_s=VOTE_S,
                                   n_subjects=2)
        link, second = op.register(study_id, "S1"), op.register(study_id, "S2")
        op.close()
        uploads = sorted(str(p) for p in (tmp_path / "images" / "test").iterdir())
        seen = asyncio.run(_screens(server.url, study_id, link, second, uploads))

    assert "No test votes yet" in seen["before"] and seen["mos_rows_before"] == 0
    assert seen["copied"] == server.url + link          # the copy button's link
    assert seen["uploaded"].startswith("0 training images, 2 test images;")
    # the fill shrinks linearly over the vote time: 0.93 at 0.2 s, 0.67 at 1 s (the times
    # are read in the page with each sample, so a loaded machine only shifts them)
    (t1, early), (t2, later) = seen["countdown"]
    assert t1 < 2.0 and t2 - t1 > 0.2 and early > later, seen["countdown"]
    for t, scale in seen["countdown"]:
        assert scale == pytest.approx(1 - t / VOTE_S, abs=0.12), seen["countdown"]
    # the hover style exists (the mouse over "5" on the first screen shows it) ...
    assert [x[1:] for x in seen["hover_before"] if x[0] == "5"] != [PLAIN]
    # ... but on a new vote screen no button looks chosen until the mouse moves
    assert [x[1:] for x in seen["look_fresh"]] == [PLAIN] * 5, seen["look_fresh"]
    assert [x[1:] for x in seen["look_moved"] if x[0] == "5"] != [PLAIN]
    status, kind, text, start_buttons = seen["finished"]
    assert status == 200 and kind.startswith("text/html") and start_buttons == 0
    assert "This session is finished" in text
    status, kind, text, start_buttons = seen["unknown"]
    assert status == 404 and kind.startswith("text/html") and start_buttons == 0
    assert "This session link is not known" in text and "{" not in text
    assert "went on in another tab or window" in seen["older_text"]
    rows = sorted(seen["mos_rows"])
    assert len(rows) == 2 and seen["dots"] == 2
    # MOS on 0-4 is vote - 1: one vote 5 (4.00) and one vote 2 (1.00), no CI with n=1
    assert sorted(r.split("\t")[2] for r in rows) == ["1.00", "4.00"], rows
