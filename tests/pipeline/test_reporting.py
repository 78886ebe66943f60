"""H.264 evaluation videos (pipeline.reporting.video) and loggers (pipeline.reporting.loggers)."""

import dataclasses
import glob
import importlib.util
import sys
import warnings

import cv2
import numpy as np
import pytest

from envs import parse_layout
from pipeline.reporting.loggers import (LOGGERS, LoggerUnavailable, flatten, log_hparams,
                                        log_scalars, log_video, logger_available, make_logger,
                                        torchrl_video)
from pipeline.reporting.video import (EpisodeVideo, H264Writer, read_clip, read_frames,
                                      read_video, write_mp4)

LAYOUT = parse_layout("*****\n*S.G*\n*****", name="tiny")


def obs(k: int, size=(9, 13)) -> dict:
    """A fake observation: an odd-sized view, moving east along row 1."""
    return {"pixels": np.full((*size, 3), 20 * k % 256, np.uint8),
            "position": np.array([1.5 + 0.2 * k, 1.5]), "heading": np.array([0.0])}


def fourcc(path) -> str:
    capture = cv2.VideoCapture(str(path))
    try:
        return int(capture.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode().lower()
    finally:
        capture.release()


def test_episode_video_is_h264_browser_ready_with_every_frame(tmp_path):
    path = tmp_path / "sub" / "episode.mp4"
    with EpisodeVideo(path, LAYOUT, px=16, min_height=33, keep=100) as video:
        for k in range(7):
            video.add(obs(k), 0, 0.75)
        video.add(obs(7))
    assert fourcc(path) in ("avc1", "h264")
    data = path.read_bytes()
    assert b"avc1" in data and b"ftyp" in data[:16]
    assert data.find(b"moov") < data.find(b"mdat")  # +faststart: index first, streamable
    count, (width, height), first = read_video(path)
    assert count == video.frames == 8
    assert width % 2 == 0 and height % 2 == 0 and (width, height) == video.size
    assert first.std() > 20
    clip = video.clip()
    assert clip.dtype == np.uint8 and clip.shape == (8, height, width, 3)
    assert np.array_equal(clip[-1], video.last_frame)
    assert read_frames(path).shape == clip.shape


def test_odd_sized_frames_are_padded_to_even(tmp_path):
    frames = np.random.default_rng(0).integers(0, 256, (5, 33, 51, 3), dtype=np.uint8)
    path = write_mp4(frames, tmp_path / "odd.mp4", fps=7.5)
    count, size, first = read_video(path)
    assert (count, size) == (5, (52, 34)) and fourcc(path) in ("avc1", "h264")
    assert np.all(first[33:] > 200) and np.all(first[:, 51:] > 200)  # white padding
    assert read_frames(path, max_frames=2).shape == (2, 34, 52, 3)


def test_clip_is_bounded_and_spans_the_episode(tmp_path):
    with EpisodeVideo(tmp_path / "a.mp4", LAYOUT, px=16, min_height=0, keep=4) as video:
        for k in range(11):
            video.add(obs(k), 0)
    clip = video.clip()  # 0..3 kept; at 4 every other dropped (0, 2, 4, 6), at 8 again
    assert video.frames == 11 and len(clip) == 3 and video.clip_fps == 2.5
    empty = EpisodeVideo(tmp_path / "b.mp4", LAYOUT).clip()
    assert empty.shape == (0, 0, 0, 3)


def test_missing_encoder_names_the_fix(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails
    video = EpisodeVideo(tmp_path / "a.mp4", LAYOUT)
    with pytest.raises(RuntimeError, match="pip install imageio-ffmpeg"):
        video.add(obs(0))
    with pytest.raises(RuntimeError, match="imageio-ffmpeg"):
        video.add(obs(1))  # stays failed, does not retry
    assert video.close() == tmp_path / "a.mp4" and not (tmp_path / "a.mp4").exists()


def spawned(monkeypatch) -> list:
    """The ffmpeg processes pipeline.reporting's writer starts, recorded."""
    import subprocess

    from pipeline.reporting import mp4

    started, real = [], subprocess.Popen

    def popen(*args, **kwargs):
        started.append(real(*args, **kwargs))
        return started[-1]

    monkeypatch.setattr(mp4.subprocess, "Popen", popen)
    return started


def test_ffmpeg_failure_raises_and_leaves_no_process(tmp_path, monkeypatch):
    started = spawned(monkeypatch)
    writer = H264Writer(tmp_path / "a.mp4", preset="no-such-preset")
    with pytest.raises(RuntimeError, match="ffmpeg said: .*preset"):
        for _ in range(3):  # fails at a write (broken pipe) or at close (exit status)
            writer.write(np.zeros((10, 10, 3), np.uint8))
        writer.close()
    assert len(started) == 1 and started[0].returncode is not None  # reaped: no zombie
    assert writer.process is None
    assert not (tmp_path / "a.mp4").exists()
    with pytest.raises(RuntimeError, match="closed"):
        writer.write(np.zeros((10, 10, 3), np.uint8))


def test_size_change_or_bad_frame_fails_cleanly(tmp_path):
    writer = H264Writer(tmp_path / "a.mp4")
    writer.write(np.zeros((10, 10, 3), np.uint8))
    process = writer.process
    with pytest.raises(RuntimeError, match="10x12 differs from the video's 10x10"):
        writer.write(np.zeros((12, 10, 3), np.uint8))
    assert process.returncode is not None and not (tmp_path / "a.mp4").exists()
    with pytest.raises(RuntimeError, match=r"expected \(H, W, 3\) uint8"):
        H264Writer(tmp_path / "b.mp4").write(np.zeros((10, 10), np.float32))


def test_an_error_inside_the_with_block_is_not_masked(tmp_path, monkeypatch):
    started = spawned(monkeypatch)
    with pytest.raises(KeyError, match="boom"):
        with EpisodeVideo(tmp_path / "a.mp4", LAYOUT) as video:
            video.add(obs(0))
            raise KeyError("boom")
    assert started[0].returncode is not None and not (tmp_path / "a.mp4").exists()


# ---------------------------------------------------------------------------------- loggers

def test_csv_logger_writes_scalars_and_hparams(tmp_path):
    logger = make_logger("csv", tmp_path, exp_name="run")
    logged = log_scalars(logger, "eval", {"spl": 0.5, "nan": float("nan"), "n": np.int64(3),
                                          "ok": True, "t": np.array([2.0]), "name": "x",
                                          "none": None, "many": np.zeros(3)}, step=7)
    assert set(logged) == {"eval/spl", "eval/nan", "eval/n", "eval/ok", "eval/t"}
    scalars = tmp_path / "run" / "scalars" / "eval"
    assert (scalars / "spl.csv").read_text() == "7,0.5\n"
    assert (scalars / "nan.csv").read_text() == "7,nan\n"
    assert not (scalars / "name.csv").exists()
    params = log_hparams(logger, {"layouts": (0, 1), "net": {"width": 32, "act": None},
                                  "lr": 1e-3})
    assert params == {"layouts": "(0, 1)", "net.width": 32, "net.act": "None", "lr": 0.001}
    text = (tmp_path / "run" / "texts" / "hparams0.txt").read_text()
    assert "layouts: (0, 1)" in text and "net.width: 32" in text


def test_flatten_takes_dataclasses_and_plain_values():
    @dataclasses.dataclass
    class Inner:
        size: tuple = (24, 24)

    @dataclasses.dataclass
    class Config:
        inner: Inner = dataclasses.field(default_factory=Inner)
        seed: int = 0
        frac: np.float32 = np.float32(0.5)

    assert flatten(Config()) == {"inner.size": "(24, 24)", "seed": 0, "frac": 0.5}
    assert flatten({"a": {}, "b": {"c": {"d": False}}}) == {"a": "{}", "b.c.d": False}


def test_unknown_kind_lists_the_allowed_ones(tmp_path):
    assert LOGGERS == ("csv", "tensorboard", "wandb", "mlflow")
    with pytest.raises(ValueError, match="csv, tensorboard, wandb, mlflow"):
        make_logger("neptune", tmp_path)
    with pytest.raises(ValueError, match="unknown logger 'neptune'"):
        logger_available("neptune")
    assert logger_available("csv")


@pytest.mark.parametrize("kind", ["tensorboard", "wandb", "mlflow"])
def test_missing_package_raises_logger_unavailable_naming_pip(tmp_path, monkeypatch, kind):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == kind else real(name, *a))
    assert not logger_available(kind)
    with pytest.raises(LoggerUnavailable, match=rf"'{kind}'.*\.venv/bin/pip install {kind}") as e:
        make_logger(kind, tmp_path)
    assert isinstance(e.value, ValueError) and "\n" not in str(e.value)
    assert not list(tmp_path.iterdir())  # refused before anything was made


def test_log_video_to_csv_does_nothing_and_never_raises(tmp_path):
    logger = make_logger("csv", tmp_path)
    frames = np.zeros((3, 8, 8, 3), np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert log_video(logger, "eval/video", frames, step=1, fps=10) is False
        assert log_video(logger, "eval/video", "not a video", step=1) is False
    assert not list((tmp_path / "train" / "videos").iterdir())
    assert torchrl_video(frames).shape == (1, 3, 3, 8, 8)


def test_a_failing_video_backend_only_warns():
    class Broken:
        def log_video(self, *args, **kwargs):
            raise OSError("disk full")

    with pytest.warns(RuntimeWarning, match="disk full"):
        assert log_video(Broken(), "v", np.zeros((2, 4, 4, 3), np.uint8), step=0) is False
    with pytest.warns(RuntimeWarning, match=r"uint8 frames \(T, H, W, 3\)"):
        assert log_video(Broken(), "v", np.zeros((2, 4, 4), np.uint8), step=0) is False


def test_tensorboard_gets_scalars_hparams_and_an_animated_video(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logger = make_logger("tensorboard", tmp_path, exp_name="tb")
    log_scalars(logger, "eval", {"spl": 0.25}, step=3)
    log_hparams(logger, {"layouts": (0, 1), "seed": 1})
    frames = np.random.default_rng(1).integers(0, 256, (4, 9, 11, 3), dtype=np.uint8)
    assert log_video(logger, "eval/video", frames, step=3, fps=5) is True
    logger.close()
    events = glob.glob(str(tmp_path / "tb" / "events.out.tfevents.*"))
    assert len(events) == 1
    reader = EventAccumulator(events[0], size_guidance={"images": 0})
    reader.Reload()
    assert reader.Scalars("eval/spl")[0].value == 0.25
    image = reader.Images("eval/video")[0]
    assert (image.step, image.width, image.height) == (3, 11, 9)
    assert image.encoded_image_string[:6] == b"GIF89a"


def test_log_video_takes_a_file_and_survives_a_bad_one(tmp_path):
    import tensorboard  # noqa: F401  (the dev extra installs it: missing fails, not skips)
    frames = np.random.default_rng(2).integers(0, 256, (9, 10, 12, 3), dtype=np.uint8)
    path = write_mp4(frames, tmp_path / "eval.mp4", fps=10)
    clip, fps = read_clip(path, max_frames=4)
    assert clip.shape == (3, 10, 12, 3) and fps == pytest.approx(2.5)  # frames 0, 4, 8
    logger = make_logger("tensorboard", tmp_path / "logs")
    assert log_video(logger, "eval/video", path, step=1, max_frames=4) is True
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    with pytest.warns(RuntimeWarning, match="junk.mp4"):
        assert log_video(logger, "eval/video", tmp_path / "junk.mp4", step=2) is False
    with pytest.warns(RuntimeWarning, match="no video at"):
        assert log_video(logger, "eval/video", tmp_path / "none.mp4", step=2) is False
    logger.close()


WITHOUT_BACKENDS = """
import json, sys, tempfile

BLOCKED = ("tensorboard", "wandb", "mlflow")
# as if none were installed: importing one raises ModuleNotFoundError, find_spec gives None
sys.modules.update(dict.fromkeys(BLOCKED))
from pipeline.reporting import loggers

out = {"imported": sorted(name for name, module in sys.modules.items()
                          if name.split(".")[0] in BLOCKED and module is not None),
       "available": {kind: loggers.logger_available(kind) for kind in loggers.LOGGERS}}
with tempfile.TemporaryDirectory() as folder:
    for kind in BLOCKED:
        try:
            loggers.make_logger(kind, folder)
        except loggers.LoggerUnavailable as err:
            out[kind] = str(err)
    loggers.close_logger(loggers.make_logger("csv", folder))
print(json.dumps(out))
"""


def test_loggers_module_imports_without_optional_backends():
    """With tensorboard, wandb and mlflow unimportable (a fresh interpreter), the module imports,
    csv still logs, and each of the others is refused with the pip command that installs it."""
    import json
    import subprocess

    done = subprocess.run([sys.executable, "-c", WITHOUT_BACKENDS], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["imported"] == []
    assert out["available"] == {"csv": True, "tensorboard": False, "wandb": False,
                                "mlflow": False}
    for kind in ("tensorboard", "wandb", "mlflow"):
        assert f"logger {kind!r} needs {kind}, which is not installed" in out[kind], out
        assert f"pip install {kind}" in out[kind], out
