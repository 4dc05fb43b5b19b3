"""The inputs of a batch: raws, videos and cameras found, one job per input, OUT checked.

Inputs are files, folders (walked recursively for raws and videos) and glob
patterns; an output mirrors its input's path below the folder it was found in
(``DS/plane/raw.png`` -> ``OUT/plane/raw.png``).  A ``<stem>.toml``, or else a
``camera.toml``, beside a raw is its camera (when no ``--camera`` is given).
"""
from __future__ import annotations

import contextlib
import fnmatch
import glob
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from holo2d.errors import InputError
from holo2d.io import READ_SUFFIXES, atomic_write
from holo2d.video import VIDEO_SUFFIXES

#: the file the client writes into OUT for the workers to find (shared filesystem check)
PROBE = ".holo2d-batch-probe"


def _is_input(path: Path) -> bool:
    return (path.suffix.lower() in READ_SUFFIXES + VIDEO_SUFFIXES and not path.name.startswith(".")
            and path.is_file())


def _walk(folder: Path) -> list[Path]:
    """Raws and videos below ``folder``, hidden files and folders left out, sorted."""
    found = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not d.endswith(".partial"))
        found += [Path(root) / f for f in sorted(files) if _is_input(Path(root) / f)]
    return found


def _glob_base(pattern: str) -> Path:
    """The folder of a glob pattern before its first wildcard."""
    parts = Path(pattern).parts
    base = []
    for part in parts:
        if glob.has_magic(part):
            break
        base.append(part)
    return Path(*base) if base else Path(".")


@dataclass(frozen=True)
class Found:
    """A raw named by an INPUT: its absolute path, its path below ``root``, how it was named."""

    path: Path
    rel: Path
    root: Path
    pattern: str | None = None      # the glob it matched; None for a file or folder
    walked: bool = False            # found by walking the folder ``root``


def find_inputs(inputs) -> list[Found]:
    """The raws named by files, folders and glob patterns.

    Returns
    -------
    list of Found
        Each raw's absolute path, its path relative to the folder it was found
        in (a file's: its name) and that folder, in the given order (each
        folder sorted); a raw named twice is kept once.
    """
    out, seen = [], set()
    for item in inputs:
        text = str(item)
        path = Path(text)
        pattern, walked = None, False
        if path.is_dir():
            root, found, walked = path, _walk(path), True
            if not found:
                raise InputError(f"no raws found in the folder '{path}'; give a folder with images "
                                 f"({', '.join(READ_SUFFIXES)}) or videos")
        elif path.is_file():
            if not _is_input(path):
                raise InputError(f"'{path}' is not an image or video file; give a raw "
                                 f"({', '.join(READ_SUFFIXES)}) or a video")
            root, found = path.parent, [path]
        elif glob.has_magic(text):
            root, pattern = _glob_base(text), text
            found = []
            for hit in sorted(glob.glob(text, recursive=True)):
                hit = Path(hit)
                found += _walk(hit) if hit.is_dir() else [hit] if _is_input(hit) else []
            if not found:
                raise InputError(f"no raws match '{text}'; check the pattern (quote it)")
        else:
            raise InputError(f"input '{text}' not found; give raw files, folders or glob patterns")
        root = root.resolve()
        for p in found:
            p = p.resolve()
            if p not in seen:
                seen.add(p)
                out.append(Found(p, p.relative_to(root), root, pattern, walked))
    return out


def _reaches(found: Found, out: Path) -> bool:
    """Whether the INPUT that named ``found`` also names (or would walk) files in ``out``."""
    if out == found.root:
        return True
    if found.root not in out.parents:
        return False
    if found.walked:
        return True
    if found.pattern is None:
        return False
    rest = Path(found.pattern).parts[len(_glob_base(found.pattern).parts):]
    below = out.relative_to(found.root).parts
    return "**" in rest or all(fnmatch.fnmatchcase(o, p) for o, p in zip(below, rest))


def camera_file(raw: Path) -> Path | None:
    """The camera of a raw from its folder: ``<stem>.toml``, else ``camera.toml``, else None."""
    for candidate in (raw.with_suffix(".toml"), raw.with_name("camera.toml")):
        if candidate.is_file():
            return candidate
    return None


def _file_sha256(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class BatchJob:
    """One task: a raw (or video) and where its outputs go.

    Attributes
    ----------
    source : str
        Absolute path of the input.
    output : str
        Absolute path of its (main) output: ``OUT/<relative path>`` with the
        output suffix.
    video : bool
        The input is a video (one task runs every frame).
    camera_file : str or None
        A ``<stem>.toml`` / ``camera.toml`` beside it (when no ``--camera``).
    camera_sha256 : str or None
        That file's content hash (part of the key).
    expect : str or None
        The key of a previous complete run: the worker skips the input when
        the content gives that key again and the outputs exist.
    """

    source: str
    output: str
    video: bool
    camera_file: str | None = None
    camera_sha256: str | None = None
    expect: str | None = None


def plan_jobs(found, out: Path, settings) -> list[BatchJob]:
    """One :class:`BatchJob` per raw; refuses two raws that would write one output."""
    jobs, owner, hashes = [], {}, {}
    out = Path(out).resolve()       # workers elsewhere have another working folder
    given = bool(settings.extract.get("camera"))
    for f in found:
        path, rel = f.path, f.rel
        video = path.suffix.lower() in VIDEO_SUFFIXES
        dest = (out / rel).with_suffix(settings.video_suffix if video else settings.suffix)
        key = str(dest).lower()
        if key in owner:
            raise InputError(f"'{owner[key]}' and '{path}' would both be written to '{dest}'; "
                             "give them distinct names or run them as two batches")
        owner[key] = path
        cam = None if given else camera_file(path)
        if cam is not None and cam not in hashes:      # a folder's camera.toml: hashed once
            hashes[cam] = _file_sha256(cam)
        jobs.append(BatchJob(str(path), str(dest), video, None if cam is None else str(cam),
                             None if cam is None else hashes[cam]))
    return jobs


def check_out(out: Path, found) -> bool:
    """OUT must not be reached by an INPUT and must be writable; made here, before any work.

    Returns whether OUT was made (so that a refusal before any work can remove it again).
    """
    res = out.resolve()
    for f in found:
        if _reaches(f, res):
            raise InputError(f"cannot write into '{out}': it is inside the input folder "
                             f"'{f.root}'; choose an output folder outside the inputs")
    made = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / PROBE, b"holo2d batch\n")
    except OSError as exc:
        raise InputError(f"cannot write into '{out}' ({exc.strerror or exc}); choose a writable "
                         "output folder") from None
    return made


def _undo_out(out: Path, made: bool) -> None:
    """Leave OUT as it was found: the probe removed, and OUT itself if it was made and is empty."""
    (out / PROBE).unlink(missing_ok=True)
    if made:
        with contextlib.suppress(OSError):
            out.rmdir()
