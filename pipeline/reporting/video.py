"""MP4 of one evaluation episode: the egocentric view beside the top-down map.

Each frame shows, left, the agent's egocentric view scaled up (nearest neighbour) to the map's
height and, right, :func:`envs.show.draw_map`'s schematic of the layout (demonstration in
yellow) with the path driven so far (magenta) and the agent's position and heading (white
disc and arrow). A caption strip on top gives the step, the action taken and its probability.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from envs.actions import ACTION_NAMES
from envs.layout import Layout
from envs.show import draw_map
from envs.world import CELL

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
    frame = np.concatenate([top, body], axis=0)
    pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
    return np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), constant_values=255)


class EpisodeVideo:
    """Write one episode to ``path`` as MP4 ('mp4v'); use as a context manager.

    Args:
        path: the .mp4 file to write (its folder is created).
        layout: the layout being driven (for the map).
        fps: frames per second of the file (default 10: the env's control rate, real time).
        px: map pixels per layout cell (the view is scaled to the map's height; at least
            ``min_height`` rows).
        min_height: smallest height of the view/map strip, pixels.

    Call :meth:`add` with each observation (before the action it led to, or alone for the
    final view); :meth:`close` finishes the file. ``frames`` counts the frames written.
    """

    def __init__(self, path, layout: Layout, *, fps: float = 10.0, px: int = 32,
                 min_height: int = 160):
        self.path, self.layout, self.fps = Path(path), layout, float(fps)
        rows = layout.shape[0]
        self.px = max(int(px), math.ceil(min_height / rows))
        self.map = draw_map(layout, self.px)
        self.points: list[tuple[float, float]] = []
        self.writer, self.size, self.frames = None, None, 0
        self.last_frame: np.ndarray | None = None
        """The last frame written (RGB), for inspection."""

    def add(self, obs: dict, action: int | None = None, prob: float | None = None) -> None:
        """Append the frame for ``obs`` (needs 'pixels', 'position', 'heading')."""
        self.points.append(world_to_map(obs["position"], self.layout.shape[0], self.px))
        image = self.map.copy()
        draw_agent(image, self.points, float(np.asarray(obs["heading"]).reshape(-1)[0]),
                   self.px)
        caption = f"{self.layout.name}  step {len(self.points) - 1}"
        if action is not None:
            caption += f"  {ACTION_NAMES[action]}"
            caption += f" (p={prob:.2f})" if prob is not None else ""
        self._write(compose(obs["pixels"], image, caption))

    def _write(self, frame: np.ndarray) -> None:
        if self.writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.size = (frame.shape[1], frame.shape[0])
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"),
                                          self.fps, self.size)
            if not self.writer.isOpened():
                raise RuntimeError(f"OpenCV cannot write MP4 ('mp4v') to {self.path}; check "
                                   "the folder is writable and opencv has FFmpeg support")
        self.writer.write(np.ascontiguousarray(frame[..., ::-1]))
        self.last_frame = frame
        self.frames += 1

    def close(self) -> Path:
        """Finish the file; returns its path."""
        if self.writer is not None:
            self.writer.release()
            self.writer = None
        return self.path

    def __enter__(self) -> "EpisodeVideo":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
