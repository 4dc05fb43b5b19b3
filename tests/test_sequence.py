"""Video and frame-sequence extraction (thesis §7.2.1): correctness, resume, bad input."""
import json

import numpy as np
import pytest

from holo2d import api
from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.io import read_image, write_image
from holo2d.metrics import psnr
from holo2d.sequence import MANIFEST, extract_sequence, frame_source
from holo2d.synth import synthesize
from holo2d.video import read_video, video_info, write_video

CAM = Camera(pitch_x=36.0, inverted=True)
PATCH_SIZES = (7.0, 9.0, 11.0)   # a dolly shot: the plane comes closer frame by frame
HEIGHT = 96


@pytest.fixture(scope="module")
def shot():
    """Three synthetic frames of one camera, the plane moving in depth, with ground truth."""
    return [synthesize("plane", camera=CAM, micro_images=(12, 9), patch_size=m, seed=i,
                       supersample=2)
            for i, m in enumerate(PATCH_SIZES)]


@pytest.fixture
def frames_dir(tmp_path, shot):
    d = tmp_path / "frames"
    d.mkdir()
    for i, s in enumerate(shot):
        write_image(d / f"f{i:03d}.png", s.raw, bits=16)
    return d


def _ctrl_c_after(monkeypatch, frames: int):
    """Make ``api.render`` raise KeyboardInterrupt (a Ctrl-C) once ``frames`` renders are done."""
    real_render = api.render
    calls = []

    def render_then_stop(*args, **kwargs):
        if len(calls) == frames:
            raise KeyboardInterrupt
        calls.append(1)
        return real_render(*args, **kwargs)

    monkeypatch.setattr(api, "render", render_then_stop)
    return lambda: monkeypatch.setattr(api, "render", real_render)


def test_each_frame_is_the_single_image_extraction_and_follows_the_depth(tmp_path, frames_dir, shot):
    res = extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    assert res.written == 3 and res.already_done == 0 and res.outputs == [tmp_path / "out"]
    names = sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith("."))
    assert names == ["f000.png", "f001.png", "f002.png"]
    for i, s in enumerate(shot):
        got = read_image(tmp_path / "out" / f"f{i:03d}.png")
        single = api.extract(read_image(frames_dir / f"f{i:03d}.png"), CAM, height=HEIGHT)
        assert np.abs(got - single).max() <= 0.5 / 255 + 1e-6          # 8-bit rounding only
        gt = s.gt(out_height=HEIGHT)
        # DAPBe finds each frame's own depth: as good as SSPBe focused on it (26.5, 29.1,
        # 32.4 dB), far better than SSPBe focused where another frame's plane was (<= 20.2 dB)
        sspbe = {m: psnr(api.extract(s.raw, CAM, "sspbe", patch=m, height=HEIGHT), gt)
                 for m in PATCH_SIZES}
        true_m = PATCH_SIZES[i]
        assert psnr(got, gt) >= sspbe[true_m] - 0.2
        assert psnr(got, gt) >= max(v for m, v in sspbe.items() if m != true_m) + 5
    assert not (tmp_path / "out.partial").exists()
    manifest = json.loads((tmp_path / "out" / f".{MANIFEST}").read_text())
    assert manifest["camera"] == CAM.to_dict() and manifest["frames"] == 3


def test_interrupted_run_resumes_without_redoing_frames(tmp_path, frames_dir, monkeypatch):
    reference = extract_sequence(frames_dir, tmp_path / "ref", CAM, height=HEIGHT)
    assert reference.written == 3
    restore = _ctrl_c_after(monkeypatch, 2)          # Ctrl-C during the third frame
    with pytest.raises(KeyboardInterrupt):
        extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    assert not (tmp_path / "out").exists()          # no output until every frame is done
    work = tmp_path / "out.partial"
    assert sorted(p.name for p in work.glob("*.png")) == ["f000.png", "f001.png"]
    assert not list(work.glob(".*.part"))          # no half-written frame left
    restore()
    res = extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    assert (res.already_done, res.written) == (2, 1)
    for name in ("f000.png", "f001.png", "f002.png"):
        assert (tmp_path / "out" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()


def test_resume_with_other_settings_is_refused(tmp_path, frames_dir):
    work = tmp_path / "out.partial"
    work.mkdir()
    (work / MANIFEST).write_text(json.dumps({"settings": {"method": "sspbe"}, "frames": 3}))
    with pytest.raises(InputError, match="holds frames of another extraction"):
        extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)


def test_camera_detected_once_on_the_first_frame(tmp_path, monkeypatch):
    import holo2d.calibrate as cal
    frames_dir = tmp_path / "frames"
    frames_dir.mkdir()
    for i in range(3):
        s = synthesize("three_planes", camera=CAM, micro_images=(16, 12), seed=i, supersample=2)
        write_image(frames_dir / f"f{i}.png", s.raw, bits=16)
    calls = []
    real = cal.calibrate
    monkeypatch.setattr(cal, "calibrate", lambda img, *a, **k: calls.append(1) or real(img, *a, **k))
    res = extract_sequence(frames_dir, tmp_path / "out", None, height=HEIGHT)
    assert len(calls) == 1
    assert abs(res.camera.pitch_x - CAM.pitch_x) < 0.05 and res.camera.inverted
    assert res.written == 3



@pytest.fixture
def two_threads():
    """Two kernel threads, so that two frames render at once (frames_in_flight)."""
    from holo2d import threads
    before = threads.num_threads()
    threads.set_num_threads(2)
    yield
    threads.set_num_threads(before)


def test_two_frames_at_once_give_the_bytes_of_one_at_a_time(tmp_path, frames_dir, two_threads,
                                                            monkeypatch):
    import holo2d.sequence as seq
    assert seq.frames_in_flight(read_image(frames_dir / "f000.png").shape, 2) == (2, 1)
    together = extract_sequence(frames_dir, tmp_path / "two", CAM, height=HEIGHT)
    monkeypatch.setattr(seq, "frames_in_flight", lambda shape, n, concurrent=True: (1, n))
    alone = extract_sequence(frames_dir, tmp_path / "one", CAM, height=HEIGHT)
    assert together.written == alone.written == 3
    for name in ("f000.png", "f001.png", "f002.png"):
        assert (tmp_path / "two" / name).read_bytes() == (tmp_path / "one" / name).read_bytes()


def test_a_failing_frame_stops_at_itself_with_the_frames_before_it_written(
        tmp_path, frames_dir, two_threads, monkeypatch):
    """Frame f001 fails while f002 renders beside it: the error names f001, f000 is kept."""
    bad = read_image(frames_dir / "f001.png")
    real = api.prepare

    def prepare(frame, *args, **kwargs):
        if np.array_equal(frame, bad):
            raise InputError("its pixels are wrong")
        return real(frame, *args, **kwargs)

    monkeypatch.setattr(api, "prepare", prepare)
    with pytest.raises(InputError, match="frame 'f001': its pixels are wrong"):
        extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    assert sorted(p.name for p in (tmp_path / "out.partial").glob("*.png")) == ["f000.png"]


def test_a_damaged_source_keeps_every_frame_before_the_damage(tmp_path, frames_dir, two_threads,
                                                              monkeypatch):
    """The source fails after two frames, both rendering at once: both are written."""
    import holo2d.sequence as seq
    real = seq.FrameSource.frames

    def frames(self, start=0):
        yield from list(real(self, start))[:2]
        raise InputError("cannot read 'f002.png': damaged")

    monkeypatch.setattr(seq.FrameSource, "frames", frames)
    with pytest.raises(InputError, match="damaged"):
        extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    assert sorted(p.name for p in (tmp_path / "out.partial").glob("*.png")) == ["f000.png",
                                                                                "f001.png"]


def test_video_in_video_out_stereo(tmp_path, shot, cli):
    src = tmp_path / "shot.mkv"
    assert write_video(src, (s.raw for s in shot), fps=24, lossless=True) == 3
    assert video_info(src).fps == 24.0
    decoded = list(read_video(src))
    for got, s in zip(decoded, shot, strict=True):   # FFV1: the 8-bit frames, exactly
        assert np.array_equal(np.round(got * 255), np.round(np.clip(s.raw, 0, 1) * 255))
    CAM.save(tmp_path / "cam.toml")
    assert cli(["extract", src, "-o", tmp_path / "out.mp4", "--camera", tmp_path / "cam.toml",
                "--height", HEIGHT, "--stereo", 4, "-q"]) == 0
    for tag in ("left", "right"):
        out = tmp_path / f"out_{tag}.mp4"
        frames = list(read_video(out))
        assert len(frames) == 3
        single = api.extract(decoded[2], CAM, height=HEIGHT, pov=(-2 if tag == "left" else 2, 0))
        h, w = single.shape[:2]
        assert psnr(frames[2][:h, :w], single) > 30                  # H.264 at crf 18
    assert not (tmp_path / "out.mp4.partial").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam.toml", "out_left.mp4",
                                                          "out_right.mp4", "shot.mkv"]


def test_truncated_video_is_one_line_and_no_output(tmp_path, shot, cli, capsys):
    src = tmp_path / "shot.mp4"
    write_video(src, (s.raw for s in shot), fps=24)
    data = src.read_bytes()
    bad = tmp_path / "cut.mp4"
    bad.write_bytes(data[: len(data) // 2])
    CAM.save(tmp_path / "cam.toml")
    assert cli(["extract", bad, "-o", tmp_path / "out.mp4", "--camera", tmp_path / "cam.toml",
                "--height", HEIGHT, "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"holo2d: error: cannot read '{bad}'"), err
    assert "truncated" in err[0]
    assert not (tmp_path / "out.mp4").exists()


@pytest.mark.parametrize("case, expected", [
    ("exists", "already exists; holo2d does not overwrite it"),
    ("view_exists", "out_right.mp4' already exists; holo2d does not overwrite it"),
    ("into_input", "it is in the folder of the input frames; choose an output outside it"),
    ("is_input", "it is the input file; choose another output path"),
    ("inside_input", "it is in the folder of the input frames"),
    ("image_name", "it gives many frames; give a folder, or a video file"),
    ("truncated_mkv", "the video ends after 1 of its 3 frames (truncated?)"),
    ("small_frame", "frame 'f001': "),
    ("no_frames", "no image frames found"),
    ("patch_range", "a --patch range gives several images per frame"),
    ("anaglyph", "--side-by-side and --anaglyph work on single images"),
    ("not_video", "not a valid or complete video file"),
])
def test_bad_sequence_input(tmp_path, frames_dir, cli, capsys, case, expected):
    CAM.save(tmp_path / "cam.toml")
    args = ["extract", frames_dir, "-o", tmp_path / "out", "--camera", tmp_path / "cam.toml",
            "--height", HEIGHT, "-q"]
    if case == "exists":
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "keep.txt").write_text("user data")
    elif case == "view_exists":
        (tmp_path / "out_right.mp4").write_bytes(b"user data")
        args[3] = tmp_path / "out.mp4"
        args += ["--stereo", "4"]
    elif case == "into_input":
        args[1], args[3] = f"{frames_dir}/*.png", frames_dir
    elif case == "is_input":
        args[3] = frames_dir
    elif case == "inside_input":
        args[3] = frames_dir / "out"
    elif case == "image_name":
        args[3] = tmp_path / "out.png"
    elif case == "truncated_mkv":
        from holo2d.synth import synthesize as syn
        raws = [syn("plane", camera=CAM, micro_images=(12, 9), seed=i, supersample=1).raw
                for i in range(3)]
        write_video(tmp_path / "v.mkv", raws, fps=25, lossless=True)
        data = (tmp_path / "v.mkv").read_bytes()
        (tmp_path / "cut.mkv").write_bytes(data[: int(len(data) * 0.45)])
        args[1] = tmp_path / "cut.mkv"
    elif case == "small_frame":
        write_image(frames_dir / "f001.png", np.zeros((20, 20), np.float32))
    elif case == "no_frames":
        (tmp_path / "empty").mkdir()
        args[1] = tmp_path / "empty"
    elif case == "patch_range":
        args += ["--method", "sspbe", "--patch", "6:8:1"]
    elif case == "anaglyph":
        args += ["--stereo", "4", "--anaglyph"]
    elif case == "not_video":
        (tmp_path / "x.mp4").write_bytes(b"not a video" * 50)
        args[1] = tmp_path / "x.mp4"
    before = sorted(p.name for p in frames_dir.iterdir())
    assert cli(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert sorted(p.name for p in frames_dir.iterdir()) == before
    if case == "exists":
        assert (tmp_path / "out" / "keep.txt").read_text() == "user data"
    if case == "view_exists":
        assert (tmp_path / "out_right.mp4").read_bytes() == b"user data"
        assert not (tmp_path / "out_left.mp4").exists()
    if case == "small_frame":    # the frame before the bad one is kept for a resume, not published
        assert not (tmp_path / "out").exists()
        assert [p.name for p in (tmp_path / "out.partial").glob("*.png")] == ["f000.png"]
    else:
        assert not (tmp_path / "out.partial").exists()
        assert not (tmp_path / "out.mp4.partial").exists()


def test_frame_names_of_a_video(tmp_path, shot):
    src = tmp_path / "clip.mkv"
    write_video(src, (s.raw for s in shot), fps=25)
    fs = frame_source(src)
    assert fs.names == ["clip_00000", "clip_00001", "clip_00002"] and fs.fps == 25.0


def test_resume_with_other_input_files_is_refused(tmp_path, frames_dir, monkeypatch):
    restore = _ctrl_c_after(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    restore()
    other = tmp_path / "other"
    other.mkdir()
    for p in sorted(frames_dir.iterdir()):      # same names, other content
        write_image(other / p.name, 1.0 - read_image(p), bits=16)
    with pytest.raises(InputError, match="holds frames of another extraction"):
        extract_sequence(other, tmp_path / "out", CAM, height=HEIGHT)
    write_image(frames_dir / "f002.png", read_image(frames_dir / "f001.png"), bits=16)
    with pytest.raises(InputError, match="holds frames of another extraction"):
        extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)   # a frame was edited


def test_stale_temporary_files_are_not_published(tmp_path, frames_dir, monkeypatch):
    restore = _ctrl_c_after(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    (tmp_path / "out.partial" / ".f001.png.x1y2.part").write_bytes(b"half a png")  # a SIGKILL
    restore()
    extract_sequence(frames_dir, tmp_path / "out", CAM, height=HEIGHT)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        f".{MANIFEST}", "f000.png", "f001.png", "f002.png"]


def test_a_failed_view_encode_publishes_no_view(tmp_path, frames_dir, monkeypatch):
    import holo2d.sequence as seq
    real = seq.encode_video
    calls = []

    def full_disk_on_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(*args, **kwargs)

    monkeypatch.setattr(seq, "encode_video", full_disk_on_second)
    views = [("left", (-2.0, 0.0)), ("right", (2.0, 0.0))]
    with pytest.raises(OSError):
        extract_sequence(frames_dir, tmp_path / "pair.mp4", CAM, views=views, height=HEIGHT)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames", "pair.mp4.partial"]
    monkeypatch.setattr(seq, "encode_video", real)
    res = extract_sequence(frames_dir, tmp_path / "pair.mp4", CAM, views=views, height=HEIGHT)
    assert (res.already_done, res.written) == (3, 0)
    assert [len(list(read_video(p))) for p in res.outputs] == [3, 3]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames", "pair_left.mp4", "pair_right.mp4"]


def test_a_video_with_more_frames_than_announced_is_refused(tmp_path, shot, monkeypatch):
    import holo2d.sequence as seq
    src = tmp_path / "shot.mkv"
    write_video(src, (s.raw for s in shot), fps=25, lossless=True)
    monkeypatch.setattr(seq, "video_info", lambda p: video_info(p)._replace(frames=2))
    with pytest.raises(InputError, match="holds more frames than it announces"):
        extract_sequence(src, tmp_path / "out", CAM, height=HEIGHT)
    assert not (tmp_path / "out").exists()


def test_ctrl_c_says_how_to_resume(tmp_path, frames_dir, cli, capsys, monkeypatch):
    _ctrl_c_after(monkeypatch, 2)
    CAM.save(tmp_path / "cam.toml")
    with pytest.raises(SystemExit) as stop:
        from holo2d.cli import main
        main(["extract", str(frames_dir), "-o", str(tmp_path / "out"), "--camera",
              str(tmp_path / "cam.toml"), "--height", str(HEIGHT), "-q"])
    assert stop.value.code == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"holo2d: stopped; 2 extracted frame(s) kept in '{tmp_path / 'out.partial'}': "
                   "give the same command to resume"]


def test_an_image_named_like_a_glob_is_one_image(tmp_path, cli, shot):
    raw = tmp_path / "shot [take 2].png"
    write_image(raw, shot[0].raw, bits=16)
    CAM.save(tmp_path / "cam.toml")
    assert cli(["extract", raw, "-o", tmp_path / "o.png", "--camera", tmp_path / "cam.toml",
                "--height", HEIGHT, "-q"]) == 0
    assert read_image(tmp_path / "o.png").shape[0] == HEIGHT
