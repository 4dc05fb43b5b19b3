"""``holo2d view`` in a real headless browser, on a synthetic scene with known depths.

Debian's chromium (``/usr/bin/chromium``, or ``$HOLO2D_TEST_CHROMIUM``) driven by
Playwright for Python; skipped, with the reason, only where no browser exists.
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

CHROMIUM = os.environ.get("HOLO2D_TEST_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)) and not shutil.which(CHROMIUM):
    pytest.skip(f"no browser: {CHROMIUM} does not exist (apt-get install chromium)",
                allow_module_level=True)

from _acr_helpers import free_port  # noqa: E402

pytestmark = pytest.mark.browser
TIMEOUT_MS = 60_000
# the displayed image's pixels, as the browser decoded them
PIXELS = """() => {
  const img = document.querySelector("img[data-view]");
  const c = document.createElement("canvas");
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext("2d"); g.drawImage(img, 0, 0);
  return [c.width, c.height, Array.from(g.getImageData(0, 0, c.width, c.height).data)];
}"""


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from holo2d.io import write_image
    from holo2d.synth import synthesize

    d = tmp_path_factory.mktemp("view")
    s = synthesize("three_planes", seed=5)
    write_image(d / "raw.png", s.raw, bits=16)
    s.camera.save(d / "cam.toml")
    return s, d


@pytest.fixture(scope="module")
def server(scene):
    s, d = scene
    port = free_port()
    cmd = [sys.executable, "-m", "holo2d", "view", str(d / "raw.png"), "--camera",
           str(d / "cam.toml"), "--port", str(port), "--no-open"]
    log = open(d / "view.log", "wb")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    import httpx
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.1)
    yield url
    proc.terminate()
    proc.wait(10)
    log.close()


@pytest.fixture(scope="module")
def page(server):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1200, "height": 800})
        pg.set_default_timeout(TIMEOUT_MS)
        pg.goto(server + "/")
        pg.wait_for_function("document.querySelector('img[data-view]').dataset.query")
        yield pg
        browser.close()


def _settled(page):
    page.wait_for_function("""() => {
      const v = (id) => document.getElementById(id).value;
      const p = new URLSearchParams({method: v('method'), focus: v('focus'),
        aperture: v('aperture'), pov_x: v('pov-x'), pov_y: v('pov-y'), stereo: v('stereo'),
        baseline: v('baseline')});
      p.set('overlay', v('overlay'));
      return document.querySelector('img[data-view]').dataset.query === p.toString();
    }""")


def _image(page):
    w, h, data = page.evaluate(PIXELS)
    return np.asarray(data, np.float64).reshape(h, w, 4)[..., :3] / 255


def _sharpness(img, mask):
    g = img.mean(-1)
    gx = np.abs(np.diff(g, axis=1))[:-1]
    gy = np.abs(np.diff(g, axis=0))[:, :-1]
    return float((gx + gy)[mask[:-1, :-1]].mean())


def _control(page, control, value):
    _set_value(page, control, value)
    _settled(page)


def _set_value(page, control, value):
    el = page.locator(f'[data-control="{control}"]')
    if el.evaluate("e => e.tagName") == "SELECT":
        el.select_option(str(value))
    else:
        el.focus()
        el.evaluate("(e, v) => { e.value = v; e.dispatchEvent(new Event('input', {bubbles: true})); }",
                    str(value))


def test_page_has_labelled_keyboard_controls(page):
    for control in ("method", "focus", "pov-x", "pov-y", "aperture", "overlay"):
        el = page.locator(f'[data-control="{control}"]')
        assert el.count() == 1
        ident = el.get_attribute("id")
        assert page.locator(f'label[for="{ident}"]').count() == 1, control
    # keyboard: tab reaches the controls, an arrow key moves a range and re-renders
    page.locator('[data-control="pov-x"]').focus()
    before = page.locator('[data-control="pov-x"]').input_value()
    page.keyboard.press("ArrowRight")
    assert page.locator('[data-control="pov-x"]').input_value() != before
    _settled(page)
    _control(page, "pov-x", 0)


def test_focus_near_sharpens_the_near_layer_and_far_the_far(page, scene):
    s, _ = scene
    pix = s.patch_map(per="pixel")
    lo, hi = np.nanmin(pix), np.nanmax(pix)
    from scipy import ndimage
    near = ndimage.binary_erosion(np.abs(pix - hi) < 1e-6, iterations=6)
    far = ndimage.binary_erosion(np.abs(pix - lo) < 1e-6, iterations=6)
    _control(page, "aperture", 3)
    _control(page, "focus", f"{hi:.1f}")
    img_near = _image(page)
    assert img_near.shape[:2] == pix.shape
    _control(page, "focus", f"{lo:.1f}")
    img_far = _image(page)
    assert _sharpness(img_near, near) > 1.3 * _sharpness(img_far, near)
    assert _sharpness(img_far, far) > 1.3 * _sharpness(img_near, far)
    # aperture 0: all in focus, both layers sharp
    _control(page, "aperture", 0)
    sharp = _image(page)
    assert _sharpness(sharp, far) > 1.3 * _sharpness(img_near, far)
    assert _sharpness(sharp, near) > 1.3 * _sharpness(img_far, near)


def test_click_focuses_on_the_layer_under_the_pointer(page, scene):
    s, _ = scene
    pix = s.patch_map(per="pixel")
    hi = np.nanmax(pix)
    ys, xs = np.nonzero(np.abs(pix - hi) < 1e-6)
    i = len(ys) // 2
    box = page.locator("img[data-view]").bounding_box()
    page.mouse.click(box["x"] + (xs[i] + 0.5) / pix.shape[1] * box["width"],
                     box["y"] + (ys[i] + 0.5) / pix.shape[0] * box["height"])
    page.wait_for_function(
        f"Math.abs(Number(document.getElementById('focus').value) - {hi}) < 1.0")
    _settled(page)


def test_pov_method_overlay_and_stereo_change_the_image(page):
    base = _image(page)
    _control(page, "pov-x", 4)
    moved = _image(page)
    assert np.abs(moved - base).mean() > 0.01
    _control(page, "pov-x", 0)
    for control, value in (("method", "dapbe"), ("method", "sspbe"), ("overlay", "patch-map"),
                           ("overlay", "grid"), ("stereo", "anaglyph")):
        _control(page, control, value)
        other = _image(page)
        assert other.shape != base.shape or np.abs(other - base).mean() > 0.005, value
        _control(page, control, {"method": "default", "overlay": "none", "stereo": "none"}[control])
    assert np.abs(_image(page) - base).mean() < 0.002


def test_latency_of_focus_pov_and_aperture_changes(page):
    """Measured and printed, not held to the speed target (timing belongs in benchmarks)."""
    page.evaluate("window.__latencies = []")
    for control, value in (("aperture", 2), ("focus", 8), ("focus", 10), ("aperture", 3),
                           ("pov-x", 2), ("pov-y", 2), ("pov-x", 0), ("pov-y", 0),
                           ("aperture", 0)):
        _control(page, control, value)
    lat = page.evaluate("window.__latencies")
    print(f"\nview latency, ms: median {np.median(lat):.0f}, max {max(lat):.0f} ({len(lat)} changes)")
    assert len(lat) >= 9 and max(lat) < 5000


def test_downloaded_command_line_gives_the_same_pixels(page, server, scene, tmp_path):
    import httpx

    from holo2d.io import read_image

    _, d = scene
    _control(page, "aperture", 2.5)
    _control(page, "focus", 9)
    _control(page, "pov-x", 1.5)
    png = httpx.get(server + page.locator('[data-control="download-png"]').get_attribute("href"),
                    timeout=60)
    assert png.status_code == 200
    (tmp_path / "shown.png").write_bytes(png.content)
    page.wait_for_function("document.getElementById('command').textContent.includes('--dof 2.5')")
    cmd = shlex.split(page.locator("#command").text_content())
    assert cmd[:2] == ["holo2d", "extract"] and "--pov=1.5,0" in cmd
    out = tmp_path / "cli.png"
    cmd[cmd.index("-o") + 1] = str(out)
    run = subprocess.run([sys.executable, "-m"] + cmd + ["-q"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert np.array_equal(read_image(out), read_image(tmp_path / "shown.png"))
    for control, value in (("aperture", 0), ("focus", 9), ("pov-x", 0)):
        _control(page, control, value)
