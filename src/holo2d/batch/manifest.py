"""``OUT/batch.json``: a record per input, and the resume keys.

The key of an input is a SHA-256 of its content, the settings, its camera
file's content and the holo2d version (:func:`input_key`); a rerun skips an
input whose recorded key is unchanged and whose outputs exist.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

from holo2d import __version__
from holo2d.errors import InputError
from holo2d.io import atomic_write

#: the manifest of a batch, in OUT
MANIFEST = "batch.json"
#: seconds between two writes of the manifest while a batch runs
FLUSH_EVERY = 2.0
#: statuses of a record whose outputs are complete
COMPLETE = ("done", "skipped")


def input_key(content_sha256: str, settings_json: dict, camera_sha256: str | None) -> str:
    """The resume key of an input: its content, the settings, its camera file, holo2d's version."""
    text = json.dumps({"holo2d": __version__, "input": content_sha256,
                       "settings": settings_json, "camera": camera_sha256}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _stat(path) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns

def _outputs_exist(record: dict, out: Path) -> bool:
    return bool(record.get("outputs")) and all((out / p).exists() for p in record["outputs"])


def settings_id(settings_json: dict) -> str:
    """A short name for a set of settings: the manifest lists them once, records by this name."""
    return hashlib.sha256(json.dumps(settings_json, sort_keys=True).encode()).hexdigest()[:16]


class Manifest:
    """``OUT/batch.json``: a record per input (by output path), the settings by name.

    Written atomically, and while a batch runs at most every :data:`FLUSH_EVERY`
    seconds or ten times as long as the last write took (a manifest of 100k
    records takes about a second to write), so that a stopped batch keeps most
    of its records; a record lost that way is redone, not corrupted.
    """

    def __init__(self, out: Path, cluster: str | None = None):
        self.path = Path(out) / MANIFEST
        self.records, self.settings = {}, {}
        self.started, self.cluster = time.time(), cluster
        self._last, self._cost = 0.0, 0.0

    @classmethod
    def load(cls, out: Path) -> "Manifest":
        m = cls(out)
        if not m.path.exists():
            return m
        try:
            data = json.loads(m.path.read_text())
            m.records = {r["output"]: r for r in data["inputs"]}
            m.settings = dict(data["settings"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            raise InputError(f"'{m.path}' is damaged; remove it to extract everything "
                             "again") from None
        return m

    def flush(self, force: bool = True) -> None:
        now = time.monotonic()
        if not force and now - self._last < max(FLUSH_EVERY, 10 * self._cost):
            return
        rows = [self.records[k] for k in sorted(self.records)]
        used = {r.get("settings") for r in rows}
        summary = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "error")}
        data = {"holo2d": __version__, "cluster": self.cluster, "started": _iso(self.started),
                "updated": _iso(time.time()), "summary": summary,
                "settings": {k: v for k, v in self.settings.items() if k in used},
                "inputs": rows}
        atomic_write(self.path, json.dumps(data, indent=1).encode())
        self._last = time.monotonic()
        self._cost = self._last - now


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))
