"""H.264 MP4 files: write frames through ffmpeg, read them back with OpenCV.

OpenCV's wheel has no H.264 encoder, so frames are piped as raw RGB to the static ffmpeg (with
libx264) that the ``imageio-ffmpeg`` package ships (:class:`H264Writer`): yuv420p, even size,
``+faststart``, which browsers play. :func:`read_clip` decodes a file (evenly sampled).
"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import cv2
import numpy as np

FIX = "pip install imageio-ffmpeg"


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary shipped by ``imageio-ffmpeg`` (or ``IMAGEIO_FFMPEG_EXE``).

    Raises:
        RuntimeError: imageio-ffmpeg is not installed or has no binary for this platform.
    """
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RuntimeError(f"H.264 video needs the package imageio-ffmpeg (its ffmpeg has "
                           f"libx264), which is not installed: {FIX}") from None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as err:
        raise RuntimeError(f"imageio-ffmpeg found no ffmpeg binary ({err}); reinstall it: "
                           f"{FIX}, or set IMAGEIO_FFMPEG_EXE to an ffmpeg with libx264"
                           ) from None


def even(frame: np.ndarray) -> np.ndarray:
    """``frame`` (H, W, 3) padded with white to an even height and width (yuv420p needs it)."""
    pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
    if pad_h or pad_w:
        frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), constant_values=255)
    return frame


class H264Writer:
    """Pipe RGB frames (H, W, 3) uint8 to ffmpeg/libx264: an H.264 MP4 (yuv420p, +faststart).

    The size is taken from the first frame (padded to even); later frames must match it. Any
    failure (no encoder, ffmpeg exits, a frame of another size) raises RuntimeError, kills
    ffmpeg (no zombie) and removes the unfinished file; the writer is then closed.
    """

    def __init__(self, path, fps: float = 10.0, *, crf: int = 20, preset: str = "veryfast"):
        self.path, self.fps, self.crf, self.preset = Path(path), float(fps), crf, preset
        self.size: tuple[int, int] | None = None
        self.frames = 0
        self.process: subprocess.Popen | None = None
        self._done = False  # closed or failed
        self._log = None  # ffmpeg's stderr, in a file so that a full pipe cannot block it

    def _start(self, width: int, height: int) -> None:
        exe = ffmpeg_exe()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        command = [exe, "-hide_banner", "-loglevel", "error", "-y",
                   "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
                   "-r", f"{self.fps:g}", "-i", "-", "-an", "-c:v", "libx264",
                   "-preset", self.preset, "-crf", str(self.crf), "-pix_fmt", "yuv420p",
                   "-movflags", "+faststart", "-f", "mp4", str(self.path)]
        self._log = tempfile.TemporaryFile()
        try:
            self.process = subprocess.Popen(command, stdin=subprocess.PIPE,
                                            stdout=subprocess.DEVNULL, stderr=self._log)
        except OSError as err:
            self._log.close()
            self._log = None
            raise RuntimeError(f"cannot run ffmpeg ({exe}): {err}; {FIX}") from None
        self.size = (width, height)

    def write(self, frame: np.ndarray) -> None:
        """Append one RGB frame (H, W, 3) uint8."""
        if self._done:
            raise RuntimeError(f"H.264 writer for {self.path} is closed")
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            self._fail(f"frame of shape {frame.shape} {frame.dtype}; expected (H, W, 3) uint8",
                       hint=False)
        frame = even(frame)
        if self.process is None:
            self._start(frame.shape[1], frame.shape[0])
        if (frame.shape[1], frame.shape[0]) != self.size:
            self._fail(f"frame {frame.shape[1]}x{frame.shape[0]} differs from the video's "
                       f"{self.size[0]}x{self.size[1]}", hint=False)
        try:
            self.process.stdin.write(np.ascontiguousarray(frame).tobytes())
        except (BrokenPipeError, OSError, ValueError):
            self._fail("ffmpeg stopped while frames were written", wait=True)
        self.frames += 1

    def close(self) -> Path:
        """Finish the file (waits for ffmpeg); returns its path."""
        self._done = True
        if self.process is None:
            return self.path
        try:
            self.process.stdin.close()
        except OSError:
            pass
        try:
            code = self.process.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self._fail("ffmpeg did not finish within 120 s")
        if code != 0:
            self._fail(f"ffmpeg exited with status {code}")
        self._cleanup()
        return self.path

    def abort(self) -> None:
        """Stop ffmpeg and remove the unfinished file, quietly (for errors and __del__)."""
        self._done = True
        if self.process is not None:
            self._cleanup(kill=True)
            self.path.unlink(missing_ok=True)

    def _fail(self, what: str, wait: bool = False, hint: bool = True):
        message = self._stderr(wait)
        self.abort()
        raise RuntimeError(f"H.264 encoding of {self.path} failed: {what}"
                           + (f"; ffmpeg said: {message}" if message else "")
                           + (f"; check that the folder is writable and that ffmpeg has "
                              f"libx264 (the one imageio-ffmpeg ships does: {FIX})"
                              if hint else ""))

    def _stderr(self, wait: bool) -> str:
        if self._log is None:
            return ""
        if wait and self.process is not None and self.process.poll() is None:
            try:
                self.process.wait(timeout=2)  # let it finish writing its complaint
            except subprocess.TimeoutExpired:
                pass
        self._log.seek(0)
        lines = self._log.read().decode(errors="replace").strip().splitlines()
        return " | ".join(lines[:3])  # the first lines name the cause

    def _cleanup(self, kill: bool = False) -> None:
        process, self.process = self.process, None
        if kill and process.poll() is None:
            process.kill()
        try:
            process.stdin.close()
        except OSError:
            pass
        process.wait()  # reap: no zombie
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> "H264Writer":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __del__(self):
        if getattr(self, "process", None) is not None:
            self.abort()


def write_mp4(frames, path, fps: float = 10.0) -> Path:
    """Write ``frames`` (T, H, W, 3) uint8 RGB to ``path`` as H.264 MP4; returns the path."""
    with H264Writer(path, fps) as writer:
        for frame in frames:
            writer.write(frame)
    return Path(path)


class _Sample:
    """At most ``limit`` of a stream of frames, evenly spaced: when full, every other one is
    dropped and the stride doubles (so the clip spans the whole episode)."""

    def __init__(self, limit: int):
        self.limit, self.stride, self.seen, self.kept = int(limit), 1, 0, []

    def add(self, frame: np.ndarray) -> None:
        if self.limit > 0 and self.seen % self.stride == 0:
            self.kept.append(frame)
            if len(self.kept) > self.limit:
                self.kept, self.stride = self.kept[::2], self.stride * 2
        self.seen += 1

    def array(self) -> np.ndarray:
        if not self.kept:
            return np.zeros((0, 0, 0, 3), np.uint8)
        return np.stack(self.kept).astype(np.uint8, copy=False)



def read_video(path) -> tuple[int, tuple[int, int], np.ndarray | None]:
    """Decode ``path``: (frames read, (width, height), first frame RGB or None)."""
    capture = cv2.VideoCapture(str(path))
    count, size, first = 0, (0, 0), None
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            if first is None:
                first, size = frame[..., ::-1].copy(), (frame.shape[1], frame.shape[0])
            count += 1
    finally:
        capture.release()
    return count, size, first


def read_frames(path, max_frames: int | None = None) -> np.ndarray:
    """Decode ``path`` to uint8 RGB (T, H, W, 3); with ``max_frames``, at most that many,
    evenly spaced (every 2**k-th frame). Raises FileNotFoundError / RuntimeError."""
    return read_clip(path, max_frames)[0]


def read_clip(path, max_frames: int | None = None) -> tuple[np.ndarray, float]:
    """:func:`read_frames` and the rate they play at in real time: the file's frames per
    second divided by the sampling stride."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no video at {path}")
    capture = cv2.VideoCapture(str(path))
    sample = _Sample(max_frames if max_frames is not None else 2**62)
    try:
        if not capture.isOpened():
            raise RuntimeError(f"OpenCV cannot open the video {path}")
        fps = float(capture.get(cv2.CAP_PROP_FPS)) or 10.0
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            sample.add(frame[..., ::-1].copy())
    finally:
        capture.release()
    if not sample.kept:
        raise RuntimeError(f"no frame could be decoded from {path}")
    return sample.array(), fps / sample.stride
