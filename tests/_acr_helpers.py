"""Helpers for the ACR tests and the load benchmark: images, a server process, an operator.

Everything here talks to a real ``holo2d acr serve`` process on a free loopback
port, through HTTP only, as a lab's browsers would.
"""
from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["make_images", "colour_of", "free_port", "ServerProcess", "Operator"]


def colour_of(index: int) -> tuple[int, int, int]:
    """A distinct, exactly decodable RGB colour per image index (index < 216)."""
    return (40 + 40 * (index % 6), 40 + 40 * (index // 6 % 6), 40 + 40 * (index // 36 % 6))


def make_images(folder, n_training: int, n_test: int, size=(96, 64)) -> dict:
    """Write ``folder/training/train_XX.png`` and ``folder/test/test_XX.png``.

    Each image is one solid colour (:func:`colour_of`); returns
    ``{(r, g, b): (phase, name)}`` to tell from a pixel which image is shown.
    """
    from PIL import Image

    folder = Path(folder)
    colours = {}
    index = 0
    for phase, n in (("training", n_training), ("test", n_test)):
        (folder / phase).mkdir(parents=True, exist_ok=True)
        prefix = "train" if phase == "training" else "test"
        for i in range(n):
            name = f"{prefix}_{i:02d}.png"
            colour = colour_of(index)
            Image.new("RGB", size, colour).save(folder / phase / name)
            colours[colour] = (phase, name)
            index += 1
    return colours


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``holo2d acr serve`` in a subprocess on 127.0.0.1:``port``."""

    def __init__(self, data_dir, password: str, port: int | None = None, db: str | None = None,
                 log_path=None):
        self.data_dir = Path(data_dir)
        self.password = password
        self.port = port or free_port()
        self.db = db
        self.log_path = Path(log_path) if log_path else self.data_dir.parent / "server.log"
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 30.0) -> "ServerProcess":
        cmd = [sys.executable, "-m", "holo2d", "acr", "serve", "--host", "127.0.0.1",
               "--port", str(self.port), "--data-dir", str(self.data_dir)]
        if self.db:
            cmd += ["--db", self.db]
        env = dict(os.environ, HOLO2D_ACR_PASSWORD=self.password)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
        log.close()
        self.wait_ready(timeout)
        return self

    def wait_ready(self, timeout: float) -> None:
        import httpx

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}: "
                                   f"{self.log_path.read_text(errors='replace')[-2000:]}")
            try:
                if httpx.get(self.url + "/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        raise RuntimeError(f"server not ready after {timeout} s")

    def stop(self, sig=signal.SIGTERM, timeout: float = 10.0) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        code, self.proc = self.proc.returncode, None
        return code

    def kill(self) -> int | None:
        return self.stop(signal.SIGKILL)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


class Operator:
    """The operator's side over HTTP (Basic auth + form token), with httpx."""

    def __init__(self, url: str, password: str):
        import httpx

        self.client = httpx.Client(base_url=url, auth=("operator", password), timeout=30.0)
        page = self.client.get("/op/")
        page.raise_for_status()
        self.csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)

    def close(self):
        self.client.close()

    def create_study(self, folder, name: str, *, view_s=10.0, vote_s=10.0, n_subjects=32,
                     **extra) -> int:
        data = dict(csrf=self.csrf, folder=str(folder), name=name, view_s=view_s,
                    vote_s=vote_s, n_subjects=n_subjects, label5="Excellent", label4="Good",
                    label3="Fair", label2="Poor", label1="Bad", snellen_lines=11,
                    snellen_pass=8, ishihara_plates=17, ishihara_pass=17)
        data.update(extra)
        r = self.client.post("/op/studies", data=data)
        if r.status_code != 303:
            raise RuntimeError(f"study not created ({r.status_code}): {r.text[:500]}")
        return int(r.headers["location"].rsplit("/", 1)[1])

    def register(self, study_id: int, code: str, *, snellen_both=9, ishihara_read=17,
                 snellen_left="", snellen_right="") -> str:
        """Register a subject; returns the subject's session path ``/s/TOKEN``."""
        r = self.client.post(f"/op/studies/{study_id}/subjects", data=dict(
            csrf=self.csrf, code=code, snellen_both=snellen_both, ishihara_read=ishihara_read,
            snellen_left=snellen_left, snellen_right=snellen_right))
        if r.status_code != 303:
            raise RuntimeError(f"subject not registered ({r.status_code}): {r.text[:500]}")
        page = self.client.get(f"/op/studies/{study_id}")
        match = re.search(r'data-code="%s">.*?href="(/s/[^"]+)"' % re.escape(code), page.text,
                          re.S)
        return match.group(1)

    def votes_csv(self, study_id: int) -> str:
        r = self.client.get(f"/op/studies/{study_id}/votes.csv")
        r.raise_for_status()
        return r.text

    def mos_csv(self, study_id: int) -> str:
        r = self.client.get(f"/op/studies/{study_id}/mos.csv")
        r.raise_for_status()
        return r.text
