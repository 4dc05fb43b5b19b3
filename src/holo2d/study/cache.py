"""The cache of a study: one JSON per image, keyed by everything its scores depend on.

A rerun skips an image whose key (its files, the settings, the code of
:data:`CODE_PARTS`, holo2d's version) is unchanged and whose files exist.
"""
from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import asdict
from pathlib import Path

#: bump when the cache content or the scoring changes: old caches are then redone
CACHE_FORMAT = 2


def _file_digest(path, h):
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)


#: the parts of holo2d whose code makes the scores (a change there redoes the study)
CODE_PARTS = ("camera.py", "io.py", "output.py", "preprocess.py", "api.py", "methods.py",
              "render", "patches", "metrics", "synth", "study/pipeline.py", "study/planes.py",
              "study/datasets.py")


@functools.lru_cache(maxsize=1)
def _code_digest():
    """Hash of the source of :data:`CODE_PARTS` (extraction, metrics, synthesis)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for part in CODE_PARTS:
        path = root / part
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        for f in files:
            if f.is_file():
                h.update(f.relative_to(root).as_posix().encode())
                h.update(f.read_bytes())
    return h.hexdigest()


def _fingerprint(item, settings):
    """Hash of everything an image's scores depend on: its files, the settings, the code."""
    import holo2d

    h = hashlib.sha256()
    h.update(json.dumps({"format": CACHE_FORMAT, "version": holo2d.__version__,
                         "code": _code_digest(),
                         "item": {k: v for k, v in asdict(item).items()
                                  if k in ("id", "kind", "options")}
                         | ({"source": item.source} if item.kind == "synth" else {}),
                         "settings": settings}, sort_keys=True, default=str).encode())
    for key in ("source", "camera", "gt", "patch_map", "scene_json"):
        path = getattr(item, key)
        if item.kind == "file" and path:
            h.update(key.encode())
            _file_digest(path, h)
    return h.hexdigest()


def _cache_path(out, item):
    return out / "cache" / f"{item.id}.json"


def _cached(out, item, key):
    """The cached result of ``item`` if it is complete and up to date, else None."""
    path = _cache_path(out, item)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("key") != key:
        return None
    files = [data.get("gt_file")] + [r.get("file") for r in data.get("records", [])]
    if not all((out / f).is_file() for f in files if f):
        return None
    return data
