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

import contextlib
import itertools
import logging
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from holo2d import api, threads
from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.methods import DEFAULT, get as get_method
from holo2d.io import (atomic_path, atomic_write, check_output_path, read_image, refuse_existing,
                       sequence_paths, tagged_path, write_image)
from holo2d.progress import progress
from holo2d.video import encode_video, is_video, read_video, video_info

__all__ = ["FrameSource", "SequenceResult", "extract_sequence", "frame_source", "is_sequence"]

log = logging.getLogger("holo2d")

MANIFEST = "holo2d-extract.json"


def is_sequence(source) -> bool:
    """Whether ``source`` names several frames: a video file, a folder or a glob pattern.

    An existing image file is one image, whatever its name holds (``[take 2].png``).
    """
    text = str(source)
    path = Path(text)
    if is_video(text):
        return True
    if path.is_dir():
        return True
    return not path.exists() and any(c in text for c in "*?[")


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
    paths : list of Path or None
        The frame files of an image sequence; None for a video.
    """

    source: str
    names: list
    fps: float
    paths: list | None = None

    def __len__(self) -> int:
        return len(self.names)

    def frames(self, start: int = 0):
        """Iterate over the frames from index ``start`` (float32 arrays)."""
        if self.paths is None:
            yield from read_video(self.source, start=start)
        else:
            for p in self.paths[start:]:
                yield read_image(p)

    def fingerprint(self) -> list:
        """Size and modification time of every input file: what a resumed run must find again."""
        files = [Path(self.source)] if self.paths is None else self.paths
        return [[str(p.resolve()), p.stat().st_size, p.stat().st_mtime_ns] for p in files]


def frame_source(source) -> FrameSource:
    """Open a video file, a folder of frames or a glob pattern as a :class:`FrameSource`."""
    text = str(source)
    if is_video(text):
        info = video_info(text)           # counts the frames, refuses a truncated file
        width = max(5, len(str(info.frames - 1)))
        stem = Path(text).stem
        return FrameSource(text, [f"{stem}_{i:0{width}d}" for i in range(info.frames)], info.fps)
    paths = sequence_paths(text)
    stems = [p.stem for p in paths]
    if len(set(stems)) != len(stems):
        dup = next(s for i, s in enumerate(stems) if s in stems[:i])
        raise InputError(f"frames of '{text}' share the name '{dup}'; give frames with "
                         "distinct names")
    return FrameSource(text, stems, 25.0, paths)


@dataclass
class SequenceResult:
    """What :func:`extract_sequence` did.

    Attributes
    ----------
    outputs : list of Path
        The output folder, or the video file(s): one per view.
    written : int
        Frames extracted by this call.
    already_done : int
        Frames found already extracted in the work folder (a resumed run).
    camera : Camera
        The camera used for every frame (given or detected).
    """

    outputs: list
    written: int
    already_done: int
    camera: Camera


def work_folder(out) -> Path:
    """The folder beside ``out`` where a run keeps its finished frames until all are done."""
    out = Path(out)
    return out.with_name(out.name + ".partial")


def check_output_place(out, source: FrameSource) -> None:
    """Refuse an output that is not a place for a sequence's frames: one line, no work done.

    An image file (it gives many frames), the input itself, or a folder
    that holds input frames.  Checked before anything existing is
    replaced, so that ``--overwrite`` never touches an input.
    """
    from holo2d.io import WRITE_SUFFIXES

    out = Path(out)
    if not is_video(out) and out.suffix.lower() in WRITE_SUFFIXES:
        raise InputError(f"cannot write a video or sequence to '{out}': it gives many frames; "
                         "give a folder, or a video file (.mp4, .mkv, ...)")
    check_output_path(out, [source.source], suffixes=None)
    if source.paths is not None:
        for folder in {p.parent.resolve() for p in source.paths}:
            if folder == out.resolve() or folder in out.resolve().parents:
                raise InputError(f"cannot write into '{out}': it is in the folder of the input "
                                 "frames; choose an output outside it")


def _check_output(out: Path, source: FrameSource) -> None:
    check_output_place(out, source)
    if out.exists() and not (out.is_dir() and not any(out.iterdir())):
        refuse_existing(out)


def _frame_file(work: Path, name: str, tag: str) -> Path:
    return tagged_path(work / f"{name}.png", tag)


def _remove_stale_parts(work: Path) -> None:
    """Temporary files of writes that a killed process could not clean up."""
    for part in work.glob(".*.part"):
        part.unlink(missing_ok=True)


def _resume_state(work: Path, record: dict, camera: Camera | None) -> Camera | None:
    """Check a work folder's manifest against this run; the camera to use."""
    import json

    path = work / MANIFEST
    if not path.exists():
        return camera
    try:
        previous = json.loads(path.read_text())
    except (OSError, ValueError):
        raise InputError(f"the work folder '{work}' has a damaged {MANIFEST}; remove the folder "
                         "to start again") from None
    if any(previous.get(key) != record[key] for key in ("inputs", "settings")):
        raise InputError(f"'{work}' holds frames of another extraction (other input files or "
                         "settings); give the same command to resume it, or remove the folder")
    if camera is not None and camera.to_dict() != previous.get("camera"):
        raise InputError(f"'{work}' holds frames extracted with another camera; give the same "
                         "camera to resume, or remove the folder")
    return Camera.from_dict(previous["camera"])


def extract_sequence(source, output, camera: Camera | None = None, method: str = DEFAULT, *,
                     pov=(0.0, 0.0), views=None, patch=None, height: int | None = 1080,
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
        video file (one per view: ``out.mp4``, or ``out_left.mp4`` and
        ``out_right.mp4`` for a stereo pair).
    camera : Camera, optional
        The micro-lens grid; detected on the first frame when omitted (or
        taken from the work folder's manifest when resuming).
    method : str
        A registered method (default ``'dapbe'``).
    pov : (x, y)
        Point of view in micro-image samples (as :func:`holo2d.api.render`).
    views : sequence of (tag, pov), optional
        Several PoVs per frame instead of ``pov``
        (:func:`holo2d.api.view_povs`: a stereo pair, a multiview grid).
    patch, height, fit, **options
        As for :func:`holo2d.api.render`.
    bits : {8, 16}
        Bits per channel of the frame PNGs (a video file is 8-bit).
    fps : float, optional
        Output video rate; default the input video's (25 for image files).
    crf : int
        Video quality (see :func:`holo2d.video.write_video`).

    Returns
    -------
    SequenceResult

    Examples
    --------
    >>> res = extract_sequence("shot.mp4", "shot_2d.mp4", Camera(pitch_x=28.0))  # doctest: +SKIP
    >>> res.outputs, res.written                                                 # doctest: +SKIP
    ([PosixPath('shot_2d.mp4')], 250)
    """
    import json   # here, as the pools below: not imported by a single image's extraction

    if "patch_map" in options:
        raise InputError("a patch-size map is written for single images only; extract one "
                         "frame to see it")
    views = [("", (float(pov[0]), float(pov[1])))] if views is None else list(views)
    src = frame_source(source)
    out = Path(output)
    to_video = is_video(out)
    if to_video and bits != 8:
        raise InputError("a video file holds 8 bits per channel; write frames to a folder for 16 bits")
    _check_output(out, src)
    tags = [tag for tag, _ in views]
    for dest in (tagged_path(out, tag) for tag in tags) if to_video else ():
        if dest.exists():
            refuse_existing(dest)
    # as the manifest will hold them (JSON types), so that a resumed run compares equal
    settings = json.loads(json.dumps(
        {"method": method, "views": [[t, list(p)] for t, p in views], "patch": patch,
         "height": height, "fit": fit, "bits": 8 if to_video else bits, "options": options}))
    record = {"holo2d": 1, "inputs": src.fingerprint(), "frames": len(src), "settings": settings}
    work = work_folder(out)
    resuming = (work / MANIFEST).exists()
    camera = _resume_state(work, record, camera)
    done = 0
    if resuming:   # frames are written in order; the first missing one is where to go on
        _remove_stale_parts(work)
        while done < len(src) and all(_frame_file(work, src.names[done], t).exists() for t in tags):
            done += 1
        log.info("resuming %s: %d of %d frames already extracted", work, done, len(src))
    frames = src.frames(start=done)
    first = None
    if camera is None:   # detected once, on the first frame
        first = next(frames)
        camera = api.detect_camera(first)
    if not resuming:
        work.mkdir(exist_ok=True)
        atomic_write(work / MANIFEST, json.dumps(dict(record, camera=camera.to_dict()),
                                                 indent=1).encode())
    if first is not None:
        frames = itertools.chain([first], frames)
    written = _render_frames(frames, src, done, work, camera, method, views, settings["bits"],
                             to_video, dict(patch=patch, height=height, fit=fit, **options))
    if done + written != len(src):
        raise InputError(f"'{src.source}' gave {done + written} of its {len(src)} frames; "
                         "check that it is complete")
    outputs = _publish(work, out, src, tags, to_video, fps or src.fps, crf)
    return SequenceResult(outputs, written, done, camera)


#: a frame with more pixels than this is rendered alone (two in flight double the memory)
FRAMES_IN_FLIGHT_MAX_PIXELS = 12_000_000


def frames_in_flight(frame_shape, n_threads: int, concurrent: bool = True) -> tuple[int, int]:
    """How many frames render at once, and on how many kernel threads each.

    Two frames at once, each on half the threads, instead of one frame on
    all of them: a frame's single-threaded steps (the estimator, the
    regularisation, the kernel's set-up) no longer leave cores idle, since
    the other frame keeps them busy, and a kernel on fewer threads spends
    less CPU on the same work (docs/benchmarks.md: 0.92x the time per 1080p
    frame on two cores).  The bytes do not change: no kernel's result depends on its
    thread count.  With one thread, frames of more than
    :data:`FRAMES_IN_FLIGHT_MAX_PIXELS` or a method that is not
    ``concurrent`` (:class:`holo2d.methods.Method`), one frame at a time.

    Examples
    --------
    >>> frames_in_flight((1080, 1920, 3), 2), frames_in_flight((1080, 1920), 1)
    ((2, 1), (1, 1))
    >>> frames_in_flight((5433, 7240), 16), frames_in_flight((1080, 1920), 2, concurrent=False)
    ((1, 16), (1, 2))
    """
    pixels = int(frame_shape[0]) * int(frame_shape[1])
    if n_threads < 2 or pixels > FRAMES_IN_FLIGHT_MAX_PIXELS or not concurrent:
        return 1, max(1, n_threads)
    return 2, n_threads // 2


def _render_frames(frames, src, done, work, camera, method, views, bits, to_video,
                   render_options) -> int:
    """Render and write the frames from index ``done``; the number written.

    The frames are decoded one ahead in a thread (:func:`_prefetch`),
    rendered :func:`frames_in_flight` at a time in others, and written in
    order by one more; a frame that fails stops the run at its own index, with
    every frame before it written.
    """
    from concurrent.futures import ThreadPoolExecutor

    written = 0
    size = None
    bar = progress(total=len(src) - done, desc=f"{method} frames", unit="frame")

    def render(frame, per_frame):
        threads.set_num_threads(per_frame)   # this run's own render thread
        lf = api.prepare(frame, camera, owned=True)  # each frame read afresh
        return [(tag, api.render(lf, method, pov=pov, **render_options).image)
                for tag, pov in views]

    def finish(name, rendered):
        nonlocal size, written
        try:
            images = rendered.result()
            for tag, image in images:
                if to_video and size is not None and image.shape[:2] != size:
                    raise InputError(f"it gives a {image.shape[1]}x{image.shape[0]} image, "
                                     f"the first frame {size[1]}x{size[0]}; a video needs "
                                     "frames of one size")
                size = image.shape[:2]
                pending.append(writer.submit(write_image, _frame_file(work, name, tag), image,
                                             bits=bits))
        except InputError as exc:
            raise InputError(f"frame '{name}': {exc}") from None
        while len(pending) > len(views):     # keep at most one frame's writes queued
            pending.popleft().result()
        written += 1
        bar.update()

    # the PNG encoder, the decoder and the kernels release the GIL; a failed write stops
    # the run at once
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="holo2d-write") as writer, \
            contextlib.ExitStack() as stack:
        pending = deque()
        rendering = deque()   # (name, future), in frame order
        renderer = None
        source = enumerate(_prefetch(frames), start=done)
        try:
            while True:
                try:
                    index, frame = next(source)
                except StopIteration:
                    break
                except Exception:   # a damaged input: the frames before the damage are written
                    while rendering:
                        finish(*rendering.popleft())
                    raise
                if index >= len(src):
                    raise InputError(f"'{src.source}' holds more frames than it announces "
                                     f"({len(src)}); re-mux it (ffmpeg -i IN -c copy OUT)")
                if renderer is None:
                    in_flight, per_frame = frames_in_flight(frame.shape, threads.num_threads(),
                                                            get_method(method).concurrent)
                    renderer = stack.enter_context(ThreadPoolExecutor(
                        max_workers=in_flight, thread_name_prefix="holo2d-render"))
                rendering.append((src.names[index], renderer.submit(render, frame, per_frame)))
                # one more frame queued than rendering: a renderer that is done starts the
                # next frame at once, while this thread hands the last one to the writer
                if len(rendering) > in_flight:
                    finish(*rendering.popleft())
            while rendering:
                finish(*rendering.popleft())
        finally:
            for _, rendered in rendering:   # not started yet: not rendered at all
                rendered.cancel()
            bar.close()
            while pending:    # what is rendered is written, even when the run stops
                pending.popleft().result()
    return written


def _prefetch(frames):
    """Iterate over ``frames`` with the next one decoded in a thread meanwhile."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="holo2d-read") as reader:
        it = iter(frames)
        nxt = reader.submit(next, it, None)
        while True:
            frame = nxt.result()
            if frame is None:
                return
            nxt = reader.submit(next, it, None)
            yield frame


def _publish(work: Path, out: Path, src: FrameSource, tags, to_video: bool, fps: float,
             crf: int) -> list:
    """Turn the finished work folder into the output: rename it, or encode and remove it.

    Several views are encoded to temporary files first and renamed together,
    so a failure (a full disk) publishes none of them.
    """
    _remove_stale_parts(work)
    if not to_video:
        if out.exists():     # an empty folder the user made
            out.rmdir()
        (work / MANIFEST).rename(work / f".{MANIFEST}")
        work.rename(out)
        return [out]
    dests = [tagged_path(out, tag) for tag in tags]
    with contextlib.ExitStack() as stack:
        temps = [stack.enter_context(atomic_path(d, suffix=f".part{d.suffix}")) for d in dests]
        for tag, tmp in zip(tags, temps):
            frames = (read_image(_frame_file(work, n, tag)) for n in src.names)
            encode_video(tmp, progress(frames, total=len(src), desc=f"encoding {tmp.name}",
                                       unit="frame"), fps, crf=crf, suffix=out.suffix)
    import shutil

    shutil.rmtree(work)
    return dests
