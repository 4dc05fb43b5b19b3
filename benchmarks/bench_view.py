"""``holo2d view`` over HTTP: time to the first view, and the latency of each kind of change.

    python benchmarks/bench_view.py [--baseline-src DIR] [--changes 8] [--stage 980x800]

A generated 1 MP raw (``holo2d synth three_planes --grid hex --pitch 32
--aperture 0.95 --shape 1224x816``: 37 x 29 micro-images of 32 samples, an X
plane of 1200 x 804) is opened with ``python -m holo2d view RAW --no-open``,
with ``--camera`` and without it (the grid detected), in a fresh process each.

- **first view**: from the command's start to the first ``/api/view`` image
  received, polling ``/api/info`` every 10 ms as the page does (every 50 ms).
- **changes**: the requests the page makes for ``--changes`` changes of each
  kind, each to a value not seen before: the focus (aperture 2), the aperture,
  the PoV (all in focus, and with aperture 2) and the method (default, DAPBe,
  SSPBe, refocus in turn, the focus moved each round).  *first* is the time
  to the first image that shows the change (the page's half-height answer
  where the previous view took the server over 100 ms), *final* to the view
  at the screen's resolution; the view's height is what the page asks for on
  a ``--stage`` of CSS pixels at device pixel ratio 1 (980 x 800: a 1280 x 800
  window less the control panel; 664 rows).

With ``--baseline-src`` (the ``src`` folder of another checkout, its compiled
modules copied in) the same is run on it, alternated with the current one
case by case; its page's requests are replayed (its views are 720 rows
whatever the screen, with a half-resolution depth-of-field answer first).

Measured on the 2-core machine while other work loaded it (load average 6-9:
each process gets a fraction of a core, so every figure is several times an
idle machine's and noisy; the ratios are of medians in the same run).
``python benchmarks/bench_view.py --baseline-src /tmp/base/src --changes 8
--repeat 2``, the baseline being the viewer before the views at the screen's
resolution (commit f9ef476), ms, median / max::

                               current first  current final  baseline first  baseline final  ratio (final)
    first view, --camera                         1292 / 1323                     1995 / 2175     0.65
    first view, grid detected                    6518 / 8115                     8183 / 9765     0.80
    focus (aperture 2)          107 /  147        414 /  684     130 /  199       618 /  816     0.67
    aperture                    128 /  199        468 /  661     130 /  204       514 /  711     0.91
    PoV (all in focus)          142 /  158        142 /  158     189 /  289       189 /  289     0.75
    PoV (aperture 2)            419 /  591       1242 / 2044     951 / 1262      1427 / 1812     0.87
    method                       42 /   95         42 /   95      39 / 7231        39 / 7231     1.08

(the baseline's 7.2 s is its refocus: plenoptic 1.0's shift-and-add run on
this plenoptic 2.0 raw; the current one renders SSPBe at the focal plane.)
An earlier run of the same command, under a heavier load (``--changes 6``),
gave first views of 3.0 s (current, then on FastAPI) and 3.6 s (baseline),
and focus changes of 125 / 506 ms (first / final) against 205 / 942 ms.
The baseline's first images are its half-resolution depth of field, an
approximation; every image the current viewer shows is an ``extract``
output at its height.
"""
from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import httpx

SYNTH = ["three_planes", "--grid", "hex", "--pitch", "32", "--aperture", "0.95",
         "--shape", "1224x816", "--seed", "401"]
#: the page's budget: a view slower than this is answered at half the height first
BUDGET_MS = 100.0


def scene(data: Path) -> Path:
    out = data / "view1mp"
    if not (out / "raw.png").exists():
        subprocess.run([sys.executable, "-m", "holo2d", "synth", *SYNTH, "-o", str(out)],
                       check=True, stdout=subprocess.DEVNULL)
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Session:
    """One ``holo2d view`` process and the requests its page would make."""

    def __init__(self, src: str, raw: Path, camera: Path | None, stage, current: bool):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.current = current
        self.stage = stage
        env = dict(os.environ, PYTHONPATH=src)
        cmd = [sys.executable, "-m", "holo2d", "view", str(raw), "--port", str(self.port),
               "--no-open", "-q"] + (["--camera", str(camera)] if camera else [])
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE)
        self.client = httpx.Client(timeout=120)
        self.last_ms = 0.0

    def first_view(self) -> tuple[float, float]:
        """Seconds from the start to the analysis ready, and to the first view received."""
        info = None
        while info is None:
            if self.proc.poll() is not None:
                raise SystemExit(f"holo2d view failed: {self.proc.stderr.read().decode()}")
            try:
                j = self.client.get(self.url + "/api/info").json()
                if j.get("error"):
                    raise SystemExit(f"holo2d view: {j['error']}")
                if j.get("ready"):
                    info = j
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.01)
        ready = time.perf_counter() - self.t0
        self.info = info
        native = info.get("native", [804, 1200])
        w, h = self.stage
        base = min(h, w * native[0] / native[1])
        self.height = max(16, min(native[0], -(-int(base * 1000) // 8000) * 8))
        self.view(dict(method="default", focus=info["focus"]))
        return ready, time.perf_counter() - self.t0

    def _get(self, q: dict) -> float:
        r = self.client.get(self.url + "/api/view", params=q)
        r.raise_for_status()
        return float(r.headers.get("X-Render-Ms", 0.0))

    def view(self, params: dict) -> tuple[float, float]:
        """The page's requests for one change: (ms to the first image, ms to the final one)."""
        q = dict(method="default", pov_x=0, pov_y=0, aperture=0, stereo="none", baseline=4,
                 overlay="none")
        q.update(params)
        t = time.perf_counter()
        first = None
        if self.current:
            if (self.last_ms > BUDGET_MS and self.height >= 64 and float(q["aperture"]) > 0
                    and q["method"] in ("default", "dapbe")):
                self._get(dict(q, height=max(16, round(self.height / 16) * 8)))
                first = time.perf_counter() - t
            self.last_ms = self._get(dict(q, height=self.height))
        else:   # the earlier page: 720 rows, depth of field at half resolution first
            if float(q["aperture"]) > 0:
                self._get(dict(q, preview="true"))
                first = time.perf_counter() - t
            self._get(q)
        final = time.perf_counter() - t
        return 1e3 * (first if first is not None else final), 1e3 * final

    def close(self):
        self.client.close()
        self.proc.terminate()
        self.proc.wait(10)
        self.proc.stderr.close()


def changes(n: int, focus: float, m_range) -> dict:
    """``kind -> [params, ...]``: ``n`` changes of each kind, every value new."""
    lo, hi = m_range
    fs = [round(lo + (hi - lo) * ((0.37 * (i + 1)) % 1.0), 1) for i in range(n)]
    povs = [(round(((i * 3) % 9 - 4) * 0.5 + 0.25 * (i % 2), 2), round(((i * 5) % 7 - 3) * 0.5, 2))
            for i in range(n)]
    methods = ["dapbe", "sspbe", "refocus", "default"]
    return {
        "focus (aperture 2)": [dict(aperture=2, focus=f) for f in fs],
        "aperture": [dict(aperture=round(0.5 + 3.5 * ((0.41 * (i + 1)) % 1.0), 2), focus=focus)
                     for i in range(n)],
        "PoV (all in focus)": [dict(pov_x=x, pov_y=y, focus=focus) for x, y in povs],
        "PoV (aperture 2)": [dict(pov_x=y, pov_y=x, aperture=2, focus=focus) for x, y in povs],
        "method": [dict(method=methods[i % 4], focus=fs[i]) for i in range(n)],
    }


def run_case(src, raw, camera, stage, current, n, with_changes=True):
    s = Session(src, raw, camera, stage, current)
    try:
        ready, first = s.first_view()
        out = {"ready": ready, "first": first}
        if with_changes:
            for kind, seq in changes(n, s.info["focus"], s.info["m_range"]).items():
                # each kind starts from its own first state (not timed)
                s.view(dict(seq[0], **({"pov_x": 0, "pov_y": 0} if "PoV" in kind else {})))
                out[kind] = [s.view(p) for p in seq]
        return out
    finally:
        s.close()


def fmt(values) -> str:
    return f"{statistics.median(values):6.0f} / {max(values):6.0f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("/tmp/holo2d-bench-view"))
    ap.add_argument("--baseline-src", help="src folder of the version to compare with")
    ap.add_argument("--changes", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=2, help="first-view runs of each case")
    ap.add_argument("--stage", default="980x800", help="the page's image area, CSS pixels")
    a = ap.parse_args()
    stage = tuple(int(v) for v in a.stage.split("x"))
    d = scene(a.data)
    raw, cam = d / "raw.png", d / "camera.toml"
    here = str(Path(__file__).resolve().parents[1] / "src")
    versions = [("current", here, True)] + ([("baseline", a.baseline_src, False)]
                                            if a.baseline_src else [])
    res = {name: {"first_cam": [], "ready_cam": [], "first_nocam": [], "ready_nocam": []}
           for name, _, _ in versions}
    for name, src, cur in versions:     # warm-up: numba caches, the page cache
        run_case(src, raw, cam, stage, cur, 1, with_changes=False)
    for r in range(a.repeat):
        for name, src, cur in versions:
            out = run_case(src, raw, cam, stage, cur, a.changes, with_changes=(r == 0))
            res[name]["first_cam"].append(out.pop("first"))
            res[name]["ready_cam"].append(out.pop("ready"))
            for kind, v in out.items():
                res[name].setdefault(kind, v)
        for name, src, cur in versions:
            out = run_case(src, raw, None, stage, cur, 0, with_changes=False)
            res[name]["first_nocam"].append(out["first"])
            res[name]["ready_nocam"].append(out["ready"])
    cols = [name for name, _, _ in versions]
    print(f"1 MP raw ({raw}), views {stage[0]} x {stage[1]} CSS px; ms, median / max")
    head = f"{'':34s}" + "".join(f"{c + ' first':>18s}{c + ' final':>18s}" for c in cols)
    if len(cols) == 2:
        head += f"{'ratio (final)':>15s}"
    print(head)
    for key, label in (("first_cam", "first view, --camera"),
                       ("first_nocam", "first view, grid detected")):
        row = f"{label:34s}"
        for c in cols:
            v = [1e3 * x for x in res[c][key]]
            row += f"{'':18s}{fmt(v):>18s}"
        if len(cols) == 2:
            row += f"{statistics.median(res['current'][key]) / statistics.median(res['baseline'][key]):15.2f}"
        print(row)
    for kind in changes(1, 1.0, (1.0, 2.0)):
        row = f"{kind:34s}"
        for c in cols:
            v = res[c][kind]
            row += f"{fmt([x[0] for x in v]):>18s}{fmt([x[1] for x in v]):>18s}"
        if len(cols) == 2:
            row += (f"{statistics.median([x[1] for x in res['current'][kind]]) / statistics.median([x[1] for x in res['baseline'][kind]]):15.2f}")
        print(row)


if __name__ == "__main__":
    main()
