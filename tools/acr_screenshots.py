"""Screenshots of the ACR web app for docs/acr.md: the subject's screens and the study page.

Runs ``holo2d acr serve`` on a free loopback port with a small synthetic
study (1 training and 4 test images), lets two simulated subjects vote over
HTTP so that the study page has results, then drives a third subject and the
operator in headless Chromium (Playwright) and writes:

    docs/acr/subject-start.png   the instructions and the Start button
    docs/acr/subject-view.png    an image on screen
    docs/acr/subject-vote.png    the grey vote screen with the countdown bar
    docs/acr/subject-break.png   the break between training and test
    docs/acr/subject-done.png    the end of the session
    docs/acr/operator-study.png  the study page with MOS table and CI chart

    python tools/acr_screenshots.py [--out docs/acr] [--chromium /usr/bin/chromium]
"""
from __future__ import annotations

import argparse
import asyncio
import random
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from _acr_helpers import Operator, ServerProcess  # noqa: E402

PASSWORD = "screenshot-password"
VIEW_S, VOTE_S = 1.0, 10.0
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--hide-scrollbars"]


def _stimuli(folder: Path) -> None:
    """Five synthetic test images: soft gradients with shapes, more blur on later ones."""
    from PIL import Image, ImageDraw, ImageFilter

    for phase, names in (("training", ["train_a.png"]),
                         ("test", [f"scene_{i}.png" for i in range(1, 5)])):
        (folder / phase).mkdir(parents=True, exist_ok=True)
        for name in names:
            rng = random.Random(name)
            im = Image.new("RGB", (640, 400))
            draw = ImageDraw.Draw(im)
            for y in range(400):
                draw.line([(0, y), (640, y)], fill=(60 + y // 4, 90 + y // 5, 140 - y // 6))
            for _ in range(12):
                x, y, r = rng.randrange(640), rng.randrange(400), rng.randrange(15, 60)
                draw.ellipse([x - r, y - r, x + r, y + r],
                             fill=tuple(rng.randrange(40, 240) for _ in range(3)))
            im = im.filter(ImageFilter.GaussianBlur(rng.uniform(0, 3)))
            im.save(folder / phase / name)


def _simulated_votes(url: str, path: str, seed: int) -> None:
    """One subject votes through the whole session over HTTP."""
    import httpx

    rng = random.Random(seed)
    with httpx.Client(base_url=url, timeout=30) as client:
        while not (trial := client.get(path + "/next").json())["done"]:
            time.sleep(trial["view_s"])
            client.post(path + "/vote", json=dict(trial=trial["trial"], image=trial["image"],
                                                  show=trial["show"],
                                                  vote=rng.choice([2, 3, 3, 4, 4, 5])))


async def _shoot(url: str, study_id: int, link: str, out: Path, chromium: str) -> None:
    from playwright.async_api import async_playwright

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=chromium, headless=True, args=ARGS)
        try:
            context = await browser.new_context(viewport={"width": 960, "height": 600})
            page = await context.new_page()
            await page.goto(url + link)
            await page.screenshot(path=out / "subject-start.png")
            await page.click("#start-button")
            await page.wait_for_selector("body[data-stage=view]", state="attached")
            await page.mouse.move(5, 5)
            await page.screenshot(path=out / "subject-view.png")
            await page.wait_for_selector("body[data-stage=vote]", state="attached")
            await page.wait_for_timeout(2500)              # the countdown bar has moved
            await page.screenshot(path=out / "subject-vote.png")
            await page.keyboard.press("4")
            await page.wait_for_selector("body[data-stage=break]", state="attached")
            await page.screenshot(path=out / "subject-break.png")
            await page.click("#continue-button")
            for _ in range(4):
                await page.wait_for_selector("body[data-stage=vote]", state="attached")
                await page.keyboard.press("3")
                await page.wait_for_selector("body:not([data-stage=vote])", state="attached")
            await page.wait_for_selector("body[data-stage=done]", state="attached")
            await page.screenshot(path=out / "subject-done.png")

            operator = await browser.new_context(
                viewport={"width": 1100, "height": 800},
                http_credentials={"username": "operator", "password": PASSWORD})
            op = await operator.new_page()
            await op.goto(f"{url}/op/studies/{study_id}")
            await op.screenshot(path=out / "operator-study.png", full_page=True)
        finally:
            await browser.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "acr"))
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="holo2d-acr-shots-") as tmp:
        tmp = Path(tmp)
        _stimuli(tmp / "images")
        with ServerProcess(tmp / "data", PASSWORD) as server:
            op = Operator(server.url, PASSWORD)
            study_id = op.create_study(tmp / "images", "pilot", view_s=VIEW_S, vote_s=VOTE_S,
                                       n_subjects=3)
            links = [op.register(study_id, f"S{i:02d}") for i in (1, 2, 3)]
            op.close()
            for seed, link in enumerate(links[:2]):
                _simulated_votes(server.url, link, seed)
            asyncio.run(_shoot(server.url, study_id, links[2], out, args.chromium))
    for name in sorted(out.glob("*.png")):
        print(name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
