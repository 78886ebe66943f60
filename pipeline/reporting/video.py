"""MP4 of one evaluation episode: the egocentric view beside the top-down map.

Each frame shows, left, the agent's egocentric view scaled up (nearest neighbour) to the map's
height and, right, :func:`envs.show.draw_map`'s schematic of the layout (demonstration in
yellow) with the path driven so far (magenta) and the agent's position and heading (white
disc and arrow). A caption strip on top gives the step, the action taken and its probability.
Without a layout (the buzz wire) a frame is the view under its caption.

The files are H.264 MP4 (:mod:`pipeline.reporting.mp4`, whose writer and readers this module
re-exports).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from tensordict import TensorDictBase

from envs.actions import ACTION_NAMES
from envs.layout import Layout
from envs.show import draw_map
from envs.world import CELL
from pipeline.reporting.mp4 import (FIX, H264Writer, _Sample, even, ffmpeg_exe, read_clip,
                                    read_frames, read_video, write_mp4)

__all__ = ["EpisodeVideo", "H264Writer", "compose", "draw_agent", "even", "ffmpeg_exe",
           "read_clip", "read_frames", "read_video", "scale_view", "world_to_map", "write_mp4",
           "write_video", "FIX"]

PATH_COLOUR = (255, 0, 255)
CAPTION_HEIGHT = 24
GAP = 4


def world_to_map(position, rows: int, px: int) -> tuple[float, float]:
    """Pixel (x, y) on a ``draw_map`` image of ``px`` pixels per cell for a world position.

    Cell (r, c) is centred at x = c + 0.5, y = rows - r - 0.5 cells (``envs.layout``).
    """
    x, y = float(position[0]) / CELL, float(position[1]) / CELL
    return x * px, (rows - y) * px


def draw_agent(image: np.ndarray, points: list, heading: float, px: int) -> None:
    """Draw the path ``points`` (map pixels) and the agent at the last point, in place."""
    if len(points) > 1:
        line = np.round(np.asarray(points) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(image, [line], False, PATH_COLOUR, 2, cv2.LINE_AA, shift=4)
    x, y = points[-1]
    radius = max(3, px // 5)
    tip = (x + 0.45 * px * math.cos(heading), y - 0.45 * px * math.sin(heading))
    centre = (int(round(x)), int(round(y)))
    cv2.circle(image, centre, radius + 1, (0, 0, 0), -1, cv2.LINE_AA)
    cv2.circle(image, centre, radius, (255, 255, 255), -1, cv2.LINE_AA)
    cv2.arrowedLine(image, centre, (int(round(tip[0])), int(round(tip[1]))), (0, 0, 0), 2,
                    cv2.LINE_AA, tipLength=0.35)


def scale_view(pixels: np.ndarray, height: int) -> np.ndarray:
    """The egocentric view scaled (nearest neighbour) to ``height`` rows, aspect kept."""
    h, w = pixels.shape[:2]
    width = max(1, round(w * height / h))
    return cv2.resize(np.ascontiguousarray(pixels), (width, height),
                      interpolation=cv2.INTER_NEAREST)


def compose(view: np.ndarray, map_image: np.ndarray, caption: str) -> np.ndarray:
    """One RGB frame: caption strip over [scaled view | gap | map]; even width and height."""
    height = map_image.shape[0]
    left = scale_view(view, height)
    body = np.concatenate([left, np.full((height, GAP, 3), 255, np.uint8), map_image], axis=1)
    top = np.full((CAPTION_HEIGHT, body.shape[1], 3), 255, np.uint8)
    cv2.putText(top, caption, (6, CAPTION_HEIGHT - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)
    return even(np.concatenate([top, body], axis=0))


class EpisodeVideo:
    """Write one episode to ``path`` as H.264 MP4; use as a context manager.

    Args:
        path: the .mp4 file to write (its folder is created).
        layout: the layout being driven (for the map); None: no map (the buzz wire), the view
            alone at ``min_height`` rows.
        fps: frames per second of the file (default 10: the env's control rate, real time).
        px: map pixels per layout cell (the view is scaled to the map's height; at least
            ``min_height`` rows).
        min_height: smallest height of the view/map strip, pixels.
        keep: keep at most this many frames in memory, evenly spaced over the episode, for a
            logger (:meth:`clip`); 0 (default) keeps none.

    Call :meth:`add` with each observation (before the action it led to, or alone for the
    final view); :meth:`close` finishes the file. ``frames`` counts the frames written.
    Encoding errors raise RuntimeError (from :meth:`add` or :meth:`close`); the unfinished
    file is removed and ffmpeg stopped, so a caller may catch it and carry on. Leaving the
    ``with`` block on an exception discards the file without raising another.
    """

    def __init__(self, path, layout: Layout | None, *, fps: float = 10.0, px: int = 32,
                 min_height: int = 160, keep: int = 0):
        self.path, self.layout, self.fps = Path(path), layout, float(fps)
        rows = layout.shape[0] if layout is not None else 1
        self.px = max(int(px), math.ceil(min_height / rows))
        self.map = draw_map(layout, self.px) if layout is not None else None
        self.points: list[tuple[float, float]] = []
        self.writer, self.size, self.frames = None, None, 0
        self.error: RuntimeError | None = None
        """The encoding error, once one happened (later :meth:`add` calls raise it again)."""
        self.last_frame: np.ndarray | None = None
        """The last frame written (RGB), for inspection."""
        self._sample = _Sample(keep)

    def add(self, obs: dict, action: int | None = None, prob: float | None = None) -> None:
        """Append the frame for ``obs`` (needs 'pixels', 'position', 'heading')."""
        if self.layout is None:
            self.points.append((0.0, 0.0))
            caption = f"step {len(self.points) - 1}"
        else:
            self.points.append(world_to_map(obs["position"], self.layout.shape[0], self.px))
            image = self.map.copy()
            draw_agent(image, self.points, float(np.asarray(obs["heading"]).reshape(-1)[0]),
                       self.px)
            caption = f"{self.layout.name}  step {len(self.points) - 1}"
        if action is not None:
            names = dict(enumerate(ACTION_NAMES)) if self.layout is not None else {}
            caption += f"  {names[action] if action in names else f'action {action}'}"
            caption += f" (p={prob:.2f})" if prob is not None else ""
        if self.layout is None:
            view = scale_view(obs["pixels"], self.px)
            top = np.full((CAPTION_HEIGHT, view.shape[1], 3), 255, np.uint8)
            cv2.putText(top, caption, (6, CAPTION_HEIGHT - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (0, 0, 0), 1, cv2.LINE_AA)
            self._write(even(np.concatenate([top, view], axis=0)))
            return
        self._write(compose(obs["pixels"], image, caption))

    def _write(self, frame: np.ndarray) -> None:
        if self.error is not None:
            raise self.error
        if self.writer is None:
            self.writer = H264Writer(self.path, self.fps)
        try:
            self.writer.write(frame)
        except RuntimeError as err:
            self.error = err
            raise
        self.size = self.writer.size
        self.last_frame = frame
        self._sample.add(frame)
        self.frames += 1

    def clip(self) -> np.ndarray:
        """The kept frames (``keep`` at most) as uint8 (T, H, W, 3); (0, 0, 0, 3) if none.

        Their rate is :attr:`clip_fps` (``fps`` divided by the sampling stride).
        """
        return self._sample.array()

    @property
    def clip_fps(self) -> float:
        return self.fps / self._sample.stride

    def close(self) -> Path:
        """Finish the file; returns its path. Raises RuntimeError if ffmpeg fails."""
        writer, self.writer = self.writer, None
        if writer is not None and self.error is None:
            try:
                writer.close()
            except RuntimeError as err:
                self.error = err
                raise
        return self.path

    def __enter__(self) -> "EpisodeVideo":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        elif self.writer is not None:
            self.writer.abort()  # the episode failed: no half file, no second error
            self.writer = None


def _action_prob(rollout: TensorDictBase, t: int, action: int) -> float | None:
    if "probs" in rollout.keys():
        return float(rollout.get("probs")[t].reshape(-1)[action])
    if "logits" in rollout.keys():
        return float(rollout.get("logits")[t].float().softmax(-1).reshape(-1)[action])
    return None


def write_video(path, layout, rollout: TensorDictBase, **options) -> EpisodeVideo:
    """The MP4 of one rollout: every decision with its action (and probability), then the
    final view; ``options`` go to :class:`EpisodeVideo` (``px``, ``min_height``, ...).
    Returns the finished video (``frames``, ``last_frame``)."""
    view = lambda td, t: {key: td.get(key)[t].numpy() for key in ("pixels", "position", "heading")}
    actions = rollout.get("action").reshape(-1).tolist()
    with EpisodeVideo(path, layout, **options) as video:
        for t, action in enumerate(actions):
            video.add(view(rollout, t), int(action), _action_prob(rollout, t, int(action)))
        video.add(view(rollout.get("next"), len(actions) - 1))
    return video
