"""Reading and writing holoscopic and 2D video files (thesis §7.2.1, video).

Video files go through PyAV (FFmpeg's libraries).  In memory a frame is what
:mod:`holo2d.io` gives for an image: ``float32`` RGB in [0, 1], shaped
``(H, W, 3)``.  A damaged or truncated file is reported as one
:class:`~holo2d.errors.InputError` naming the frame where decoding stopped;
writing is atomic (a temporary file in the target folder, then a rename).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

import numpy as np

from holo2d.errors import InputError
from holo2d.io import atomic_path, check_output_path
from holo2d.levels import quantise as _quantise

#: video file suffix -> FFmpeg container
_CONTAINERS = {".mp4": "mp4", ".mov": "mov", ".m4v": "mp4", ".mkv": "matroska", ".avi": "avi",
               ".webm": "webm"}
VIDEO_SUFFIXES = tuple(_CONTAINERS)

__all__ = ["VIDEO_SUFFIXES", "VideoInfo", "encode_video", "is_video", "read_video", "video_info",
           "write_video"]


def is_video(path) -> bool:
    """Whether ``path`` names a video file (by its suffix)."""
    return Path(str(path)).suffix.lower() in VIDEO_SUFFIXES


def _open(path: Path):
    import av

    if not path.exists():
        raise InputError(f"cannot read '{path}': file not found; check the path")
    if path.stat().st_size == 0:
        raise InputError(f"cannot read '{path}': the file is empty")
    try:
        container = av.open(str(path))
    except av.FFmpegError:
        raise InputError(f"cannot read '{path}': not a valid or complete video file "
                         "(truncated or damaged?); re-export or re-download it") from None
    if not container.streams.video:
        container.close()
        raise InputError(f"cannot read '{path}': the file holds no video stream")
    return container


class VideoInfo(NamedTuple):
    """What a video file holds: frames, rate and size."""

    frames: int
    fps: float
    width: int
    height: int


def _damaged(path, index) -> InputError:
    return InputError(f"cannot read '{path}': the video is damaged or truncated after frame "
                      f"{index}; re-export it, or extract its good frames to images first")


def _expected_frames(container, stream, fps: float) -> int:
    """The frame count the container announces, or its duration x rate (0 if neither)."""
    if stream.frames:
        return int(stream.frames)
    if stream.duration is not None and stream.time_base is not None:
        return int(round(float(stream.duration * stream.time_base) * fps))
    if container.duration:
        return int(round(container.duration / 1e6 * fps))
    return 0


def video_info(path) -> VideoInfo:
    """Frames, rate and size of a video; the frames are counted, and checked.

    The frames are counted by reading the packets (no decoding: about a
    millisecond per 10 frames) and compared with what the container
    announces (its frame count, or its duration times the rate): a file
    holding fewer frames than that, by more than one, is truncated.

    Raises
    ------
    InputError
        When the file is missing, not a video, damaged or truncated.
    """
    import av

    path = Path(path)
    with _open(path) as container:
        stream = container.streams.video[0]
        fps = float(stream.average_rate or stream.guessed_rate or 25)
        expected = _expected_frames(container, stream, fps)
        count = 0
        try:
            for packet in container.demux(stream):
                count += packet.size > 0
        except av.FFmpegError:
            raise _damaged(path, count) from None
        if count == 0:
            raise InputError(f"cannot read '{path}': the video holds no frames")
        if expected and count < expected - 1:
            raise InputError(f"cannot read '{path}': the video ends after {count} of its "
                             f"{expected} frames (truncated?); re-export or re-download it")
        return VideoInfo(count, fps, int(stream.width), int(stream.height))


def read_video(path, start: int = 0) -> Iterator[np.ndarray]:
    """Iterate over the frames of a video file, one in memory at a time.

    Parameters
    ----------
    path : str or Path
        An MP4, MOV, MKV, AVI or WebM file.
    start : int
        Index of the first frame to yield (earlier frames are decoded and
        dropped: exact for every codec, unlike a seek).

    Yields
    ------
    frame : (H, W, 3) float32 array
        RGB in [0, 1]; 8-bit video is divided by 255, deeper video by 65535.

    Raises
    ------
    InputError
        When the file is missing, not a video, or decoding fails (damaged
        or truncated data); :func:`video_info` checks the frame count first.
    """
    import av

    path = Path(path)
    with _open(path) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        deep = (stream.format is not None and stream.format.components
                and max(c.bits for c in stream.format.components) > 8)
        fmt, top = ("rgb48le", 65535.0) if deep else ("rgb24", 255.0)
        index = 0
        try:
            for frame in container.decode(stream):
                if index >= start:
                    yield frame.to_ndarray(format=fmt).astype(np.float32) / np.float32(top)
                index += 1
        except av.FFmpegError:
            raise _damaged(path, index) from None


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad a frame to even width and height (4:2:0 video) by repeating its last row/column."""
    h, w = frame.shape[:2]
    pad = ((0, h % 2), (0, w % 2)) + ((0, 0),) * (frame.ndim - 2)
    return np.pad(frame, pad, mode="edge") if h % 2 or w % 2 else frame


def write_video(path, frames: Iterable[np.ndarray], fps: float = 25.0, *, crf: int = 18,
                lossless: bool = False, inputs=()) -> int:
    """Encode 2D frames as a video file, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; ``.mp4``, ``.mov``, ``.m4v`` and ``.mkv`` get H.264
        (libx264, 4:2:0, constant quality ``crf``), falling back to MPEG-4
        part 2 where libx264 is missing; ``.avi`` gets MPEG-4 part 2 and
        ``.webm`` VP9.
    frames : iterable of (H, W[, 3]) arrays
        Float in [0, 1] or uint8, all the same size.  Odd sizes are padded
        by one repeated row/column (4:2:0 needs even sizes).
    fps : float
        Frame rate.
    crf : int
        Quality for H.264 / VP9 (0 .. 51; 18 is visually lossless, but 4:2:0
        halves the colour resolution at any ``crf``).
    lossless : bool
        FFV1 in full-resolution RGB (``.mkv`` or ``.avi`` only): every 8-bit
        value survives, e.g. for holoscopic frames, whose micro-image edges
        4:2:0 colour would blur.
    inputs : sequence of paths
        Files that must not be overwritten.

    Returns
    -------
    int
        The number of frames written.
    """
    path = check_output_path(path, inputs, suffixes=VIDEO_SUFFIXES)
    if lossless and path.suffix.lower() not in (".mkv", ".avi"):
        raise InputError(f"cannot write '{path}' losslessly: FFV1 needs a .mkv or .avi file")
    with atomic_path(path, suffix=f".part{path.suffix}") as tmp:
        return encode_video(tmp, frames, fps, crf=crf, lossless=lossless, suffix=path.suffix)


def _codec(suffix: str, lossless: bool) -> str:
    import av

    if lossless:
        return "ffv1"
    if suffix == ".webm":
        return "libvpx-vp9"
    if suffix == ".avi" or "libx264" not in av.codecs_available:
        return "mpeg4"
    return "libx264"


def encode_video(path, frames: Iterable[np.ndarray], fps: float, *, crf: int = 18,
                 lossless: bool = False, suffix: str | None = None) -> int:
    """Encode frames into the file ``path`` as it is (no checks, not atomic).

    The encoder of :func:`write_video`, which validates the output and
    writes through a temporary file; ``suffix`` picks the container and
    codec when ``path`` (such a temporary file) has another one.
    """
    import av
    from fractions import Fraction

    suffix = (suffix or Path(path).suffix).lower()
    codec = _codec(suffix, lossless)
    count = 0
    with av.open(str(path), "w", format=_CONTAINERS[suffix]) as container:
        stream = None
        for frame in frames:
            q = _as_rgb8(frame) if lossless else _even(_as_rgb8(frame))
            if stream is None:
                stream = container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
                stream.width, stream.height = q.shape[1], q.shape[0]
                stream.pix_fmt = "bgr0" if lossless else "yuv420p"
                if codec == "mpeg4":   # fixed quantiser 2 (= 2 x FF_QP2LAMBDA)
                    stream.codec_context.flags |= av.codec.context.Flags.qscale
                    stream.codec_context.global_quality = 2 * 118
                elif codec != "ffv1":
                    stream.options = {"crf": str(int(crf))}
            elif (q.shape[1], q.shape[0]) != (stream.width, stream.height):
                raise InputError(f"frame {count} is {q.shape[1]}x{q.shape[0]}, the video "
                                 f"{stream.width}x{stream.height}; give frames of one size")
            for packet in stream.encode(av.VideoFrame.from_ndarray(q, format="rgb24")):
                container.mux(packet)
            count += 1
        if stream is None:
            raise InputError("no frames to write")
        for packet in stream.encode():
            container.mux(packet)
    return count


def _as_rgb8(frame) -> np.ndarray:
    q = _quantise(np.asarray(frame), 8)
    if q.ndim == 2:
        q = np.repeat(q[..., None], 3, axis=2)
    return np.ascontiguousarray(q)
