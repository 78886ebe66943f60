"""Grouped bar charts with 95 % whiskers, drawn with OpenCV (no matplotlib): one group per
row of a table (a variant), one bar per column of it (a suite), e.g. seed 001's Figure 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2

from pipeline.reporting.plot import (BLACK, GRID, MARGIN_LEFT, MARGIN_TOP, PALETTE, canvas,
                                     nice_ticks, save_png, text, tick_label, vertical_text)


@dataclass
class Bar:
    """One bar: its ``value`` (NaN: no bar, 'n/a' written), whisker ``lo``–``hi`` (NaN: none)."""

    value: float
    lo: float = math.nan
    hi: float = math.nan


def draw_bars(out_png, groups: dict[str, list[Bar]], bar_labels: list[str], *, title: str,
              ylabel: str, ylim=(0.0, 1.0), width: int = 960, height: int = 440):
    """Write a PNG of ``groups`` (``{group label: one Bar per bar label}``), a legend of
    ``bar_labels`` above the plot; values outside ``ylim`` are clipped to it."""
    image = canvas(width, height)
    x0, y0, x1, y1 = MARGIN_LEFT, MARGIN_TOP + 26, width - 16, height - 70
    ylo, yhi = ylim
    py = lambda v: int(round(y1 - (min(max(v, ylo), yhi) - ylo) / (yhi - ylo) * (y1 - y0)))
    for v in (t for t in nice_ticks(ylo, yhi) if ylo <= t <= yhi):
        cv2.line(image, (x0, py(v)), (x1, py(v)), GRID, 1)
        text(image, tick_label(v), (x0 - 6, py(v) + 5), anchor="right")
    cv2.rectangle(image, (x0, y0), (x1, y1), BLACK, 1)
    text(image, title, ((x0 + x1) / 2, 20), scale=0.55, anchor="centre")
    vertical_text(image, ylabel, (14, (y0 + y1) / 2))
    _legend(image, bar_labels, (x0 + 8, MARGIN_TOP + 12))
    slot = (x1 - x0) / max(1, len(groups))
    bar_w = max(4, int(slot * 0.8 / max(1, len(bar_labels))))
    for g, (label, bars) in enumerate(groups.items()):
        left = x0 + g * slot + (slot - bar_w * len(bars)) / 2
        for b, bar in enumerate(bars):
            _bar(image, bar, int(left + b * bar_w), bar_w, PALETTE[b % len(PALETTE)], py, y1)
        text(image, label, (x0 + (g + 0.5) * slot, y1 + 20), scale=0.4, anchor="centre")
    return save_png(out_png, image)


def _bar(image, bar: Bar, left: int, bar_w: int, colour, py, base: int) -> None:
    if not math.isfinite(bar.value):
        text(image, "n/a", (left + bar_w / 2, base - 6), scale=0.35, anchor="centre")
        return
    cv2.rectangle(image, (left + 1, py(bar.value)), (left + bar_w - 2, base), colour, -1)
    if math.isfinite(bar.lo) and math.isfinite(bar.hi):
        mid = left + bar_w // 2
        cv2.line(image, (mid, py(bar.lo)), (mid, py(bar.hi)), BLACK, 1, cv2.LINE_AA)
        for v in (bar.lo, bar.hi):
            cv2.line(image, (mid - 4, py(v)), (mid + 4, py(v)), BLACK, 1, cv2.LINE_AA)


def _legend(image, labels: list[str], origin) -> None:
    x, y = origin
    for i, label in enumerate(labels):
        cv2.rectangle(image, (x, y - 9), (x + 14, y + 3), PALETTE[i % len(PALETTE)], -1)
        text(image, label, (x + 20, y + 2))
        x += 40 + cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0]

