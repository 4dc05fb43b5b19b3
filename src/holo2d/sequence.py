"""2D extraction of holoscopic video and frame sequences, resumable (thesis §7.2.1).

The thesis tests its methods on still images and single video frames and names
"generating 2D extracted video sequences" as the next step.  This module runs
any registered method over every frame of a video file (:mod:`holo2d.video`)
or of an image sequence (a folder or a glob, :func:`holo2d.io.sequence_paths`):

* the camera is given, or detected once on the first frame
  (:func:`holo2d.calibrate.calibrate`) and used for every frame (a lens
  grid does not move during a shot);
* DAPBe computes its patch sizes per frame (the scene moves);
* frames are written one by one into a work folder ``OUT.partial`` beside
  the output, each atomically, with a manifest of the settings; a run that is
  stopped (Ctrl-C, power cut, full disk) continues where it stopped when the
  same command is given again, and refuses to mix frames of other settings;
* only when every frame is done does the output appear: the work folder is
  renamed to the output folder, or encoded into the output video file and
  removed.  A damaged or truncated input therefore leaves no output, only the
  work folder with the frames before the damage.
"""
from __future__ import annotations

import json
import logging
import shutil
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.io import atomic_write, read_image, sequence_paths, write_image
from holo2d.video import is_video, read_video, video_info, write_video

__all__ = ["FrameSource", "frame_source", "is_sequence", "extract_sequence", "SequenceResult"]

log = logging.getLogger("holo2d")

MANIFEST = "holo2d-extract.json"


def is_sequence(source) -> bool:
    """Whether ``source`` names several frames: a video file, a folder or a glob pattern."""
    text = str(source)
    return is_video(text) or Path(text).is_dir() or any(c in text for c in "*?[")


@dataclass(frozen=True)
class FrameSource:
    """The frames of a video file or an image sequence, read lazily.

    Attributes
    ----------
    source : str
        What the user gave.
    names : list of str
        One output name (no suffix) per frame: the frame file's stem, or
        ``<video stem>_<index>`` for a video.
    fps : float
        Frame rate (a video's own; 25 for image sequences).
    """

    source: str
    names: list
    fps: float
    paths: list | None = None   # image files; None for a video

    def __len__(self) -> int:
        return len(self.names)

    def frames(self, start: int = 0):
        """Iterate over the frames from index ``start`` (float32 arrays)."""
        if self.paths is None:
            yield from read_video(self.source, start=start)
        else:
            for p in self.paths[start:]:
                yield read_image(p)


def frame_source(source) -> FrameSource:
    """Open a video file, a folder of frames or a glob pattern as a :class:`FrameSource`."""
    text = str(source)
    if is_video(text):
        info = video_info(text)
        if info.frames <= 0:
            # the container does not say: count by decoding once (exact)
            n = sum(1 for _ in read_video(text))
            info = info._replace(frames=n)
        width = len(str(info.frames - 1))
        stem = Path(text).stem
        return FrameSource(text, [f"{stem}_{i:0{max(width, 5)}d}" for i in range(info.frames)],
                           info.fps)
    paths = sequence_paths(text)
    stems = [p.stem for p in paths]
    if len(set(stems)) != len(stems):
        raise InputError(f"frames of '{text}' share names ({_first_duplicate(stems)}); "
                         "give frames with distinct names")
    return FrameSource(text, stems, 25.0, paths)


def _first_duplicate(items):
    seen = set()
    for it in items:
        if it in seen:
            return it
        seen.add(it)
    return None


@dataclass
class SequenceResult:
    """What :func:`extract_sequence` did."""

    output: Path
    written: int
    resumed: int
    camera: Camera
    outputs: list


def _work_folder(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def _check_output(out: Path, source: FrameSource) -> None:
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"cannot write '{out}': folder '{parent}' does not exist; create it first")
    src = Path(source.source)
    if src.exists() and src.resolve() == out.resolve():
        raise InputError(f"cannot write '{out}': it is the input; choose another output path")
    if source.paths is not None and out.resolve() in {p.parent.resolve() for p in source.paths[:1]}:
        raise InputError(f"cannot write into '{out}': it holds the input frames; "
                         "choose another output folder")
    if out.exists() and not (out.is_dir() and not any(out.iterdir())):
        raise InputError(f"'{out}' already exists; holo2d does not overwrite it: "
                         "choose a new output name or remove it")


def _manifest(source: FrameSource, camera: Camera, settings: dict, tags: list) -> dict:
    return {"holo2d": 1, "source": str(Path(source.source).resolve()) if Path(source.source).exists()
            else source.source, "frames": len(source), "camera": camera.to_dict(),
            "settings": settings, "views": tags}


def _load_manifest(work: Path) -> dict | None:
    path = work / MANIFEST
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        raise InputError(f"the work folder '{work}' has a damaged {MANIFEST}; remove the folder "
                         "to start again") from None


def _frame_file(work: Path, name: str, tag: str) -> Path:
    return work / (f"{name}_{tag}.png" if tag else f"{name}.png")


def extract_sequence(source, output, camera: Camera | None = None, method: str = "dapbe", *,
                     views=(("", (0.0, 0.0)),), patch=None, height: int | None = 1080,
                     fit: str = "crop", bits: int = 8, fps: float | None = None, crf: int = 18,
                     **options) -> SequenceResult:
    """Extract every frame of a holoscopic video or image sequence (resumable).

    Parameters
    ----------
    source : str or Path
        A video file (``.mp4``, ``.mov``, ``.mkv``, ``.avi``, ``.webm``), a
        folder of frame images (name order) or a glob such as
        ``'frames/*.png'``.
    output : str or Path
        A folder (one PNG per frame and view, named after the frame) or a
        video file (one video per view: ``out.mp4``, or ``out_left.mp4`` and
        ``out_right.mp4`` for a stereo pair).
    camera : Camera, optional
        The micro-lens grid; detected on the first frame when omitted (or
        taken from the work folder's manifest when resuming).
    method : str
        A registered method (default ``'dapbe'``).
    views : sequence of (tag, pov)
        The PoVs to render per frame (:func:`holo2d.api.view_povs`).
    patch, height, fit, **options
        As for :func:`holo2d.api.render`.
    bits : {8, 16}
        Bits per channel of the frame PNGs (a video file is 8-bit).
    fps : float, optional
        Output video rate; default the input's.
    crf : int
        Video quality (see :func:`holo2d.video.write_video`).

    Returns
    -------
    SequenceResult

    Examples
    --------
    >>> import numpy as np, tempfile, os                        # doctest: +SKIP
    >>> extract_sequence("shot.mp4", "shot_2d.mp4",             # doctest: +SKIP
    ...                  Camera(pitch_x=28.0))
    """
    from holo2d import api
    from holo2d.progress import progress

    src = frame_source(source)
    out = Path(output)
    to_video = is_video(out)
    if to_video and bits != 8:
        raise InputError("a video file holds 8 bits per channel; write frames to a folder for 16 bits")
    _check_output(out, src)
    tags = [tag for tag, _ in views]
    for dest in (_video_name(out, tag) for tag in tags) if to_video else ():
        if dest.exists():
            raise InputError(f"'{dest}' already exists; holo2d does not overwrite it: "
                             "choose a new output name or remove it")
    settings = {"method": method, "views": [[t, list(p)] for t, p in views], "patch": patch,
                "height": height, "fit": fit, "bits": bits if not to_video else 8,
                "options": options}
    work = _work_folder(out)
    previous = _load_manifest(work) if work.is_dir() else None
    if previous is not None:
        if previous.get("settings") != json.loads(json.dumps(settings)) or \
                previous.get("frames") != len(src):
            raise InputError(f"'{work}' holds frames of another extraction (other input or "
                             "settings); give the same command to resume it, or remove it")
        if camera is None:
            camera = Camera.from_dict(previous["camera"])
        elif camera.to_dict() != previous["camera"]:
            raise InputError(f"'{work}' holds frames extracted with another camera; "
                             "give the same camera to resume, or remove the folder")
    done = 0
    if previous is not None:   # frames are written in order, each atomically
        while done < len(src) and all(_frame_file(work, src.names[done], t).exists() for t in tags):
            done += 1
        log.info("resuming %s: %d of %d frames already extracted", work, done, len(src))
    frames = src.frames(start=done)
    first = None
    if camera is None:
        first = next(frames)
        from holo2d.calibrate import calibrate
        cal = calibrate(first)
        camera = cal.camera
        log.info("detected camera on the first frame: %s (confidence %.2f)",
                 camera.to_dict(), cal.confidence)
    if previous is None:
        work.mkdir(exist_ok=True)
        atomic_write(work / MANIFEST,
                     json.dumps(_manifest(src, camera, settings, tags), indent=2).encode())
    if first is not None:
        frames = _chain(first, frames)
    written = 0
    # one thread writes finished frames (in order: a stop leaves a complete prefix) while
    # this one renders the next; the PNG encoder and most of numpy release the GIL
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="holo2d-write") as writer:
        pending = deque()
        for index, frame in progress(enumerate(_prefetch(frames), start=done),
                                     total=len(src) - done, desc=f"{method} frames", unit="frame"):
            lf = api.prepare(frame, camera)
            for tag, pov in views:
                ex = api.render(lf, method, pov=pov, patch=patch, height=height, fit=fit, **options)
                pending.append(writer.submit(write_image, _frame_file(work, src.names[index], tag),
                                             ex.image, bits=settings["bits"]))
            while len(pending) > len(views):     # keep at most one frame's writes queued
                pending.popleft().result()
            written += 1
        while pending:
            pending.popleft().result()
    if done + written != len(src):
        raise InputError(f"'{src.source}' gave {done + written} of its {len(src)} frames; "
                         "check that it is complete")
    outputs = _publish(work, out, src, tags, to_video, fps or src.fps, crf)
    return SequenceResult(out, written, done, camera, outputs)


def _chain(first, rest):
    yield first
    yield from rest


def _prefetch(frames):
    """Iterate over ``frames`` with the next one decoded in a thread meanwhile."""
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="holo2d-read") as reader:
        it = iter(frames)
        nxt = reader.submit(next, it, None)
        while True:
            frame = nxt.result()
            if frame is None:
                return
            nxt = reader.submit(next, it, None)
            yield frame


def _video_name(out: Path, tag: str) -> Path:
    return out if not tag else out.with_name(f"{out.stem}_{tag}{out.suffix}")


def _publish(work: Path, out: Path, src: FrameSource, tags, to_video: bool, fps: float,
             crf: int) -> list:
    """Turn the finished work folder into the output: rename it, or encode and remove it."""
    if not to_video:
        if out.exists():     # an empty folder the user made
            out.rmdir()
        (work / MANIFEST).rename(work / f".{MANIFEST}")
        work.rename(out)
        return [out]
    outputs = []
    for tag in tags:
        dest = _video_name(out, tag)
        write_video(dest, (read_image(_frame_file(work, n, tag)) for n in src.names), fps,
                    crf=crf, inputs=[src.source])
        outputs.append(dest)
    shutil.rmtree(work)
    return outputs
