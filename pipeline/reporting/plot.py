"""Line charts drawn with OpenCV and numpy (no matplotlib): panels with axes, ticks, legend.

:func:`draw_panel` draws one chart into a box of an RGB canvas; :mod:`pipeline.reporting.figures`
stacks panels into the run's figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

#: Curve colours (RGB), in order of the series.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127))
FONT = cv2.FONT_HERSHEY_SIMPLEX
BLACK, GRID = (0, 0, 0), (225, 225, 225)
MARGIN_LEFT, MARGIN_BOTTOM, MARGIN_TOP, MARGIN_RIGHT = 78, 50, 30, 16


@dataclass
class Series:
    """One curve: ``x`` and ``y`` (NaN points are skipped), a legend ``label``; with ``lo``
    and ``hi`` (same length as ``x``) a translucent band is drawn between them."""

    label: str
    x: np.ndarray
    y: np.ndarray
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None


def canvas(width: int, height: int) -> np.ndarray:
    """A white RGB canvas."""
    return np.full((height, width, 3), 255, np.uint8)


def save_png(path, image: np.ndarray) -> Path:
    """Write an RGB image as PNG (folder created) through a temporary file, so a full disk
    raises its OSError here (no libpng message) and leaves the previous figure whole."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    from pipeline.runs.files import write_atomic

    write_atomic(path, encoded.tobytes())
    return path


def text(image, string: str, origin, scale=0.45, colour=BLACK, thickness=1, anchor="left"):
    """Put ``string`` with its baseline at ``origin``; ``anchor`` left, centre or right."""
    (w, _), _ = cv2.getTextSize(string, FONT, scale, thickness)
    x = origin[0] - {"left": 0, "centre": w // 2, "right": w}[anchor]
    cv2.putText(image, string, (int(x), int(origin[1])), FONT, scale, colour, thickness,
                cv2.LINE_AA)


def vertical_text(image, string: str, centre, scale=0.45) -> None:
    """Put ``string`` rotated 90 degrees (reading upwards) centred on ``centre``."""
    (w, h), base = cv2.getTextSize(string, FONT, scale, 1)
    strip = np.full((h + base + 4, w + 4, 3), 255, np.uint8)
    text(strip, string, (2, h + 2), scale)
    strip = np.rot90(strip)
    top, left = int(centre[1] - strip.shape[0] / 2), int(centre[0] - strip.shape[1] / 2)
    top, left = max(top, 0), max(left, 0)
    region = image[top:top + strip.shape[0], left:left + strip.shape[1]]
    np.minimum(region, strip[:region.shape[0], :region.shape[1]], out=region)


def nice_ticks(lo: float, hi: float, target: int = 5) -> list[float]:
    """Round tick values (1, 2, 2.5, 5 x 10^k steps) covering [lo, hi], about ``target``."""
    if not hi > lo:
        lo, hi = lo - 1.0, hi + 1.0
    raw = (hi - lo) / max(1, target)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 2.5, 5, 10) if m * power >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    return [round(first + i * step, 12) for i in range(int((hi - first) / step + 1e-9) + 1)]


def tick_label(value: float) -> str:
    """Short tick text: 0.25, 40, 12k, 1.5M."""
    for threshold, size, suffix in ((1e6, 1e6, "M"), (1e4, 1e3, "k")):
        if abs(value) >= threshold:
            return f"{value / size:g}{suffix}"
    return f"{value:g}"


def _limits(values: list[np.ndarray], given) -> tuple[float, float]:
    if given is not None:
        return float(given[0]), float(given[1])
    finite = np.concatenate([v[np.isfinite(v)] for v in values] or [np.zeros(0)])
    if finite.size == 0:
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    return (lo - 1.0, hi + 1.0) if hi == lo else (lo, hi)


def legend_width(series: list[Series], scale=0.45) -> int:
    """Pixels a legend column needs (0 for a single curve: no legend)."""
    if len(series) < 2:
        return 0
    return 44 + max(cv2.getTextSize(s.label, FONT, scale, 1)[0][0] for s in series)


def log_ticks(lo: float, hi: float) -> list[float]:
    """1, 2, 5 x 10^k ticks within [lo, hi] (lo > 0); only the decades when there are many."""
    ticks = [m * 10.0 ** k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
             for m in (1, 2, 5)]
    inside = [t for t in ticks if lo <= t <= hi]
    return inside if len(inside) <= 8 else [t for t in inside if math.log10(t) % 1 == 0]


def draw_panel(image, box, series: list[Series], *, title: str, xlabel: str, ylabel: str,
               ylim=None, xlim=None, xlog: bool = False) -> None:
    """Draw a line chart into ``box`` = (left, top, width, height) of ``image``.

    Args:
        series: the curves; with more than one, a legend is drawn to the right of the plot.
        title, xlabel, ylabel: texts above, below and left of the plot area.
        ylim, xlim: fixed (low, high) axis limits; default: the data's range.
        xlog: logarithmic x axis (points at x <= 0 are left out).
    """
    left, top, width, height = box
    x0, y0 = left + MARGIN_LEFT, top + MARGIN_TOP
    x1 = left + width - MARGIN_RIGHT - legend_width(series)
    y1 = top + height - MARGIN_BOTTOM
    if xlog:
        series = [Series(s.label, *_positive(s)) for s in series]
    xlo, xhi = _limits([s.x for s in series], xlim)
    ylo, yhi = _limits([s.y for s in series], ylim)
    if xlog:
        xlo, xhi = (max(xlo, 1e-9), max(xhi, 1e-9) * 1.05) if xhi > xlo else (xlo / 2, xlo * 2)
        fx = lambda v: (np.log10(v) - math.log10(xlo)) / (math.log10(xhi) - math.log10(xlo))
        xticks = log_ticks(xlo, xhi)
    else:
        fx = lambda v: (v - xlo) / (xhi - xlo)
        xticks = [t for t in nice_ticks(xlo, xhi) if xlo <= t <= xhi]
    px = lambda v: x0 + fx(v) * (x1 - x0)
    py = lambda v: y1 - (v - ylo) / (yhi - ylo) * (y1 - y0)
    for v in xticks:
        cv2.line(image, (int(px(v)), y0), (int(px(v)), y1), GRID, 1)
        text(image, tick_label(v), (px(v), y1 + 18), anchor="centre")
    for v in (t for t in nice_ticks(ylo, yhi) if ylo <= t <= yhi):
        cv2.line(image, (x0, int(py(v))), (x1, int(py(v))), GRID, 1)
        text(image, tick_label(v), (x0 - 6, py(v) + 5), anchor="right")
    cv2.rectangle(image, (x0, y0), (x1, y1), BLACK, 1)
    text(image, title, ((x0 + x1) / 2, top + 20), scale=0.55, anchor="centre")
    text(image, xlabel, ((x0 + x1) / 2, y1 + 40), anchor="centre")
    vertical_text(image, ylabel, (left + 14, (y0 + y1) / 2))
    for i, s in enumerate(series):
        if s.lo is not None and s.hi is not None:
            _band(image, s, PALETTE[i % len(PALETTE)], px, py)
    for i, s in enumerate(series):
        _curve(image, s, PALETTE[i % len(PALETTE)], px, py)
    if len(series) > 1:
        _legend(image, series, (x1 + 12, y0 + 6))


def _curve(image, s: Series, colour, px, py) -> None:
    x, y = np.asarray(s.x, float), np.asarray(s.y, float)
    keep = np.isfinite(x) & np.isfinite(y)
    points = np.stack([px(x[keep]), py(y[keep])], axis=1) if keep.any() else np.zeros((0, 2))
    if len(points) > 1:
        line = np.round(points * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(image, [line], False, colour, 2, cv2.LINE_AA, shift=4)
    for p in points if len(points) <= 40 else ():  # dense curves (a grid) go without markers
        cv2.circle(image, (int(round(p[0])), int(round(p[1]))), 3, colour, -1, cv2.LINE_AA)


def _positive(s: Series):
    """The series' arrays with the points at x <= 0 replaced by NaN (a log axis skips them)."""
    x = np.asarray(s.x, float)
    x = np.where(x > 0, x, np.nan)
    return x, s.y, s.lo, s.hi


def _band(image, s: Series, colour, px, py, alpha: float = 0.25) -> None:
    x, lo, hi = (np.asarray(v, float) for v in (s.x, s.lo, s.hi))
    keep = np.isfinite(x) & np.isfinite(lo) & np.isfinite(hi)
    if keep.sum() < 2:
        return
    upper = np.stack([px(x[keep]), py(hi[keep])], axis=1)
    lower = np.stack([px(x[keep]), py(lo[keep])], axis=1)[::-1]
    polygon = np.round(np.concatenate([upper, lower]) * 16).astype(np.int32).reshape(-1, 1, 2)
    layer = image.copy()
    cv2.fillPoly(layer, [polygon], colour, cv2.LINE_AA, shift=4)
    cv2.addWeighted(layer, alpha, image, 1 - alpha, 0, dst=image)


def _legend(image, series: list[Series], origin) -> None:
    x, y = origin
    for i, s in enumerate(series):
        colour = PALETTE[i % len(PALETTE)]
        cv2.line(image, (x, y + 20 * i), (x + 24, y + 20 * i), colour, 2, cv2.LINE_AA)
        text(image, s.label, (x + 30, y + 20 * i + 5))
