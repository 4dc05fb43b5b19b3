"""The images of a study dataset: a folder of raws with their cameras, or synthetic scenes.

A raw ``X.png|tif|tiff|jpg|jpeg|bmp`` has a ``X.toml`` beside it or a
``camera.toml`` in its folder; its ground truth and true patch-size map are
optional companions.  ``"synth:NAME,..."`` names scenes of :mod:`holo2d.synth`.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from holo2d.errors import InputError

SYNTH_PREFIX = "synth:"
RAW_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
#: file names that are never raws (ground truth and maps that ``holo2d synth`` writes)
NOT_RAW = ("gt", "patch_map")


@dataclass(frozen=True)
class StudyImage:
    """One holoscopic image of a dataset.

    ``kind`` is ``"synth"`` (``source`` = scene name) or ``"file"``
    (``source`` = the raw's path, ``camera`` its camera file, ``gt`` and
    ``patch_map`` the optional ground truth and true patch-size map).
    """

    id: str
    kind: str
    source: str
    camera: str | None = None
    gt: str | None = None
    patch_map: str | None = None
    scene_json: str | None = None
    options: dict = field(default_factory=dict)


def _safe_id(text):
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "image"


def discover(dataset, out_dir=None, scene_seed=0, synth_options=None):
    """The holoscopic images of a dataset (see the module docstring).

    Parameters
    ----------
    dataset : str, Path or list of str
        A folder, ``"synth:NAME,NAME"`` / ``"synth:all"``, or scene names.
    out_dir : Path, optional
        The report folder; raws inside it are not part of the dataset.
    scene_seed : int
        Seed of the synthetic scenes.
    synth_options : dict, optional
        Options of :func:`holo2d.synth.synthesize` for every synthetic scene.

    Raises
    ------
    InputError
        An empty folder, a raw without a camera file, an unknown scene name.
    """
    if isinstance(dataset, (list, tuple)):
        return _synthetic_items([str(n) for n in dataset], scene_seed, synth_options)
    text = str(dataset)
    path = Path(dataset)
    if text.startswith(SYNTH_PREFIX) and not path.exists():
        names = [n.strip() for n in text[len(SYNTH_PREFIX):].split(",") if n.strip()]
        return _synthetic_items(names, scene_seed, synth_options)
    if not path.exists():
        raise InputError(f"dataset '{text}' does not exist; give a folder of raws with camera "
                         f"files or {SYNTH_PREFIX}NAME,NAME (synthetic scenes)")
    if not path.is_dir():
        raise InputError(f"dataset '{text}' is a file; give a folder of raws with camera files "
                         f"or {SYNTH_PREFIX}NAME,NAME")
    return _folder_items(path, out_dir)


def _synthetic_items(names, seed, options):
    from holo2d.synth import scene_names

    known = scene_names()
    if names == ["all"]:
        names = list(known)
    if not names:
        raise InputError(f"no synthetic scene named; give {SYNTH_PREFIX}NAME,NAME with names "
                         f"from {', '.join(known)} (or {SYNTH_PREFIX}all)")
    for n in names:
        if n.startswith(SYNTH_PREFIX):
            n = n[len(SYNTH_PREFIX):]
        if n not in known:
            raise InputError(f"unknown synthetic scene '{n}'; choose from {', '.join(known)}")
    names = [n[len(SYNTH_PREFIX):] if n.startswith(SYNTH_PREFIX) else n for n in names]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise InputError(f"synthetic scene '{dup}' is named twice; name each scene once")
    opts = dict(options or {})
    opts["seed"] = int(opts.get("seed", seed))
    return [StudyImage(id=_safe_id(n), kind="synth", source=n, options=opts) for n in names]


def _folder_items(root, out_dir):
    skip = Path(out_dir).resolve() if out_dir is not None else None
    raws = []
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if any(part.startswith(".") for part in rel.parts) or not p.is_file():
            continue
        if skip is not None and (p.resolve() == skip or skip in p.resolve().parents):
            continue
        if p.suffix.lower() in RAW_SUFFIXES and not _is_companion(p):
            raws.append(p)
    if not raws:
        raise InputError(f"dataset folder '{root}' holds no raw image "
                         f"({'/'.join(s[1:] for s in RAW_SUFFIXES)}); give a folder of raws "
                         "with camera files (holo2d synth SCENE -o DIR writes one)")
    per_folder = {}
    for p in raws:
        per_folder.setdefault(p.parent, []).append(p)
    items, ids = [], {}
    for p in raws:
        own = p.with_suffix(".toml")
        shared = p.parent / "camera.toml"
        only = len(per_folder[p.parent]) == 1
        prefixes = [p.stem + "_"] + ([""] if only else [])   # X_gt.png, or gt.png if alone
        if own.is_file():
            camera = own
        elif shared.is_file():
            camera = shared
        else:
            raise InputError(f"raw '{p}' has no camera file; put {own.name} beside it or "
                             "camera.toml in its folder (holo2d calibrate RAW --json gives "
                             "the keys)")
        alone = camera == shared and only
        rel = p.parent.relative_to(root) if alone else p.relative_to(root).with_suffix("")
        ident = _safe_id("-".join(rel.parts) if rel.parts else root.resolve().name)
        if ident in ids:
            raise InputError(f"raws '{ids[ident]}' and '{p}' both give the image name "
                             f"'{ident}'; rename one")
        ids[ident] = p
        gt = _companion(p.parent, [q + "gt" for q in prefixes], RAW_SUFFIXES)
        pm = _companion(p.parent, [q + "patch_map" for q in prefixes], (".npy",))
        sj = p.parent / "scene.json" if only and (p.parent / "scene.json").is_file() else None
        items.append(StudyImage(id=ident, kind="file", source=str(p), camera=str(camera),
                                gt=gt, patch_map=pm, scene_json=None if sj is None else str(sj)))
    return items


def _is_companion(p):
    stem = p.stem
    return stem in NOT_RAW or any(stem.endswith("_" + n) for n in NOT_RAW)


def _companion(folder, stems, suffixes):
    for stem in stems:
        for s in suffixes:
            for cand in (folder / (stem + s), folder / (stem + s.upper())):
                if cand.is_file():
                    return str(cand)
    return None
