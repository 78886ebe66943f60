"""Pictures of a layout: ``python -m envs.show course-train/003 [--out DIR]``.

Writes ``<name>-map.png`` (top-down map with the demonstration and pi_t's arrow in every cell,
like seed 000's Figure 2), ``<name>-world.png`` (the rendered world seen from above) and
``<name>-frames.png`` (egocentric frames along pi_t's run). LAYOUT is ``SUITE/INDEX`` (e.g.
``course-test/0``) or the path of a text file holding one layout.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from envs.core import NavConfig, NavTask
from envs.experts import compute_fields
from envs.layout import Layout, parse_layout
from envs.suites import load_suite

_COLOURS = {"*": (90, 90, 95), ".": (215, 200, 170), "S": (80, 190, 80), "G": (220, 30, 30),
            "L": (255, 110, 20), "~": (40, 90, 220), "=": (140, 92, 46), "i": (200, 235, 255),
            "m": (95, 70, 45), "a": (120, 220, 120)}


def resolve(spec: str) -> Layout:
    """``SUITE/INDEX`` or a layout file path to a layout."""
    path = Path(spec)
    if path.exists():
        return parse_layout(path.read_text(), name=path.stem)
    suite, _, index = spec.rpartition("/")
    if not suite or not index.isdigit():
        raise ValueError(f"layout {spec!r}: use SUITE/INDEX (e.g. course-train/3) or a file path")
    layouts = load_suite(suite)
    if int(index) >= len(layouts):
        raise ValueError(f"layout {spec!r}: suite {suite!r} has {len(layouts)} layouts")
    return layouts[int(index)]


def _arrow(image, start, end, colour, thickness):
    cv2.arrowedLine(image, tuple(int(v) for v in start), tuple(int(v) for v in end), colour,
                    thickness, cv2.LINE_AA, tipLength=0.35)


def draw_map(layout: Layout, px: int = 32) -> np.ndarray:
    """RGB map: cells coloured by glyph, demonstration (yellow), pi_t's move per cell (black)."""
    rows, cols = layout.shape
    image = np.zeros((rows * px, cols * px, 3), np.uint8)
    for r, row in enumerate(layout.rows):
        for c, glyph in enumerate(row):
            image[r * px:(r + 1) * px, c * px:(c + 1) * px] = _COLOURS[glyph]
    image[::px], image[:, ::px] = 60, 60
    centre = lambda cell: ((cell[1] + 0.5) * px, (cell[0] + 0.5) * px)
    fields = compute_fields(layout)
    walk = layout.walkable()
    for r in range(rows):
        for c in range(cols):
            target = tuple(fields.demo_target[r, c])
            if walk[r, c] and target != (r, c):
                (x0, y0), (x1, y1) = centre((r, c)), centre(target)
                _arrow(image, (x0 - 0.3 * (x1 - x0), y0 - 0.3 * (y1 - y0)),
                       (x0 + 0.3 * (x1 - x0), y0 + 0.3 * (y1 - y0)), (20, 20, 20), 1)
    for a, b in zip(layout.demo, layout.demo[1:]):
        _arrow(image, centre(a), centre(b), (255, 220, 0), 3)
    return image


def egocentric_frames(layout: Layout, count: int = 5, every: int = 12, size=(120, 160)):
    """Frames from pi_t's run on ``layout``, every ``every`` steps."""
    task = NavTask(NavConfig(layouts=(layout,), image_size=size, depth=False), seed=0)
    obs, frames = task.reset(), []
    for step in range(count * every):
        if step % every == 0:
            frames.append(obs["pixels"])
        obs, _, terminated, truncated, _ = task.step(int(obs["expert_action"]))
        if terminated or truncated:
            frames.append(obs["pixels"])
            break
    return frames[:count], task.render_top_down(480)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("layout", help="SUITE/INDEX (e.g. course-train/3) or a layout file")
    parser.add_argument("--out", default="show-out", help="folder for the PNGs")
    args = parser.parse_args(argv)
    layout = resolve(args.layout)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = layout.name.replace("/", "-") or "layout"
    frames, world = egocentric_frames(layout)
    gap = np.full((frames[0].shape[0], 4, 3), 255, np.uint8)
    strip = np.concatenate([x for f in frames for x in (f, gap)][:-1], axis=1)
    for suffix, image in (("map", draw_map(layout)), ("world", world), ("frames", strip)):
        path = out / f"{stem}-{suffix}.png"
        cv2.imwrite(str(path), image[..., ::-1])
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
