"""A run's ``metrics.csv`` and the figures drawn from it (seed 000 Figures 5, 6 and 8).

``metrics.csv`` is a wide CSV, one row per evaluation, written only through
:func:`write_metrics_row`. Columns used here: ``agent_runs``, ``dataset_size``,
``learner_updates``, ``success``, ``distance``, ``accuracy``,
``episode_length``, ``spl``; others are kept and ignored. A further evaluation of the same
metric (e.g. random textures) goes in columns named ``<metric>_<suffix>`` (``success_random``,
``distance_random``, ...): each becomes its own curve, with a legend.

Reinforcement-learning runs (:func:`draw_rl_figures`) plot held-out and training success,
return and episode length against env ``frames``, and the training episode-reward curve
(``episodes.csv``: one row per finished training episode) with its standard deviation.
"""

from __future__ import annotations

import csv
import math
import numbers
import os
from pathlib import Path

import numpy as np

from pipeline.reporting.plot import Series, canvas, draw_panel, save_png, text

#: Columns every training run's metrics.csv holds.
REQUIRED = ("agent_runs", "dataset_size", "learner_updates", "success",
            "distance", "accuracy", "episode_length", "spl")
#: The figure panels, top to bottom: (metric, title, y-axis label, fixed y limits).
PANELS = (("success", "Success rate", "success", (0.0, 1.0)),
          ("distance", "Distance to goal at episode end", "metres", None),
          ("accuracy", "Decision accuracy vs the training policy", "accuracy", (0.0, 1.0)))
#: x-axis columns and their labels.
X_LABELS = {"agent_runs": "agent runs", "dataset_size": "states in the dataset",
            "learner_updates": "learner updates", "wall_seconds": "wall-clock seconds",
            "frames": "environment frames"}
#: File names :func:`draw_run_figures` writes, per x-axis column.
FIGURE_FILES = {"agent_runs": "figure-runs.png", "dataset_size": "figure-states.png"}
WIDTH, PANEL_HEIGHT, HEADER = 760, 250, 34


# -- metrics.csv ---------------------------------------------------------------------------
def _cell(key: str, value) -> str:
    if hasattr(value, "item") and getattr(value, "ndim", 0) == 0:
        value = value.item()  # numpy scalars, 0-d tensors
    if isinstance(value, (bool, numbers.Integral)):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, str) and not any(ch in value for ch in ",\n\r\""):
        return value
    raise TypeError(f"metrics column {key!r}: {value!r} is not a number or a plain string "
                    "(no commas, quotes or newlines); log one scalar per column")


def write_metrics_row(path, row: dict) -> None:
    """Append ``row`` to the CSV at ``path``; the first row writes the header (its key order).

    Every later row must have exactly the header's keys (any order): a row with missing or
    extra keys is refused with ``ValueError`` (write NaN for a metric not measured). Values
    are numbers (Python, numpy or 0-d tensors) or plain strings. One line is appended and
    the file closed per call, so a killed process leaves every finished row readable.
    """
    if not isinstance(row, dict) or not row:
        raise ValueError("a metrics row must be a non-empty dict of column -> value")
    path = Path(path)
    header = _header(path)
    if header is None:
        header = [str(k) for k in row]
    elif set(header) != set(row):
        missing, extra = sorted(set(header) - set(row)), sorted(set(row) - set(header))
        raise ValueError(f"metrics row does not match the header of {path}: missing "
                         f"{missing}, unexpected {extra}; log the same columns on every row "
                         "(NaN for a metric not measured), or start a new file")
    cells = [_cell(k, row[k]) for k in header]
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists() or path.stat().st_size == 0
    with path.open("a", newline="") as f:
        f.write((",".join(header) + "\n" if new else "") + ",".join(cells) + "\n")


def _header(path: Path) -> list[str] | None:
    if not path.exists() or path.stat().st_size == 0:
        return None
    with path.open(newline="") as f:
        return next(csv.reader(f))


def _column(values: list[str]):
    try:
        return np.array([float(v) if v.strip() else math.nan for v in values], dtype=float)
    except ValueError:
        return np.array(values, dtype=object)


def replace_rows(path, rows: list[dict]) -> None:
    """Write ``rows`` (same keys each, :func:`write_metrics_row`'s values) as the CSV at
    ``path``, replacing it whole: a write cut short leaves the old file and a ``.partial``.
    No rows is a ``ValueError`` (a CSV needs a header), and the old file stays."""
    if not rows:
        raise ValueError(f"no rows to write to {path}")
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    partial.unlink(missing_ok=True)
    for row in rows:
        write_metrics_row(partial, row)
    os.replace(partial, path)


def read_metrics(path) -> dict[str, np.ndarray]:
    """Columns of a metrics CSV: float arrays (empty cells are NaN), strings where not numeric.

    A last line cut short (a killed writer) is dropped.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no metrics file at {path}; a run writes runs/<dir>/metrics.csv "
                                "at its first evaluation")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    return {name: _column([r[i] for r in body]) for i, name in enumerate(header)}


def _need(metrics: dict, columns, source) -> None:
    missing = [c for c in columns if c not in metrics]
    if missing:
        raise ValueError(f"{source}: metrics lack the column(s) {missing}; metrics.csv must hold "
                         f"at least {list(REQUIRED)}")


def curves(metrics: dict, metric: str, x: str) -> list[Series]:
    """The curves of ``metric`` against column ``x``: ``metric`` and every ``metric_<suffix>``."""
    names = [metric] + sorted(c for c in metrics if c.startswith(metric + "_"))
    return [Series(name, metrics[x], metrics[name]) for name in names
            if name in metrics and metrics[name].dtype != object]


# -- figures -------------------------------------------------------------------------------
def draw_run_figure(metrics: dict, out_png, x: str = "agent_runs", title: str = "") -> Path:
    """Success / distance / accuracy (three stacked panels) against column ``x``; a PNG.

    ``metrics`` is :func:`read_metrics`'s dict; ``x`` one of :data:`X_LABELS`.
    """
    if x not in X_LABELS:
        raise ValueError(f"x={x!r} is not an x-axis column; use one of {sorted(X_LABELS)}")
    _need(metrics, [x] + [p[0] for p in PANELS], out_png)
    image = canvas(WIDTH, HEADER + PANEL_HEIGHT * len(PANELS))
    text(image, title or f"Held-out evaluation vs {X_LABELS[x]}", (WIDTH / 2, 24), scale=0.6,
         anchor="centre", thickness=2)
    for i, (metric, name, ylabel, ylim) in enumerate(PANELS):
        draw_panel(image, (0, HEADER + i * PANEL_HEIGHT, WIDTH, PANEL_HEIGHT),
                   curves(metrics, metric, x), title=name, xlabel=X_LABELS[x], ylabel=ylabel,
                   ylim=ylim if ylim else _from_zero(metrics, metric))
    return save_png(out_png, image)


def _from_zero(metrics: dict, metric: str) -> tuple[float, float]:
    values = np.concatenate([s.y for s in curves(metrics, metric, metric)] or [np.zeros(0)])
    top = float(np.nanmax(values)) if np.isfinite(values).any() else 1.0
    return 0.0, max(top * 1.05, 1e-6) if top > 0 else 1.0


def draw_run_figures(metrics_csv, out_dir=None, title: str = "") -> list[Path]:
    """Redraw a run's figures from its metrics.csv into ``out_dir`` (default: its folder).

    Writes ``figure-runs.png`` (vs agent runs, seed 000 Figures 5/6), ``figure-states.png``
    (vs states in the dataset, Figure 8) and, when the rows hold the label shares,
    ``figure-dataset.png`` (:func:`draw_dataset_figure`); returns their paths. ``title`` defaults to the
    run folder's name.
    """
    metrics_csv = Path(metrics_csv)
    out = Path(out_dir) if out_dir is not None else metrics_csv.parent
    metrics = read_metrics(metrics_csv)
    _need(metrics, REQUIRED, metrics_csv)
    name = title or metrics_csv.parent.name
    paths = [draw_run_figure(metrics, out / file, x, f"{name}: held-out evaluation vs "
                             f"{X_LABELS[x]}") for x, file in FIGURE_FILES.items()]
    if any(column.startswith("label_") for column in metrics):
        paths.append(draw_dataset_figure(metrics, out / "figure-dataset.png",
                                         title=f"{name}: the dataset vs agent runs"))
    return paths


#: Panels of the dataset figure: (column prefix, title, y-axis label).
DATASET_PANELS = (("label", "Labels of pi_t among the stored states", "share"),
                  ("keep_rate", "States kept per node since the previous evaluation",
                   "kept / seen"))


def draw_dataset_figure(metrics: dict, out_png, x: str = "agent_runs", title: str = "") -> Path:
    """What the dataset holds: the share of each label and each node's keep rate (MinDagger:
    its disagreement rate) against ``x`` — seed 000's claim that MinDagger keeps the hard
    states, made visible."""
    _need(metrics, [x], out_png)
    image = canvas(WIDTH, HEADER + PANEL_HEIGHT * len(DATASET_PANELS))
    text(image, title or f"The dataset vs {X_LABELS[x]}", (WIDTH / 2, 24), scale=0.6,
         anchor="centre", thickness=2)
    for i, (prefix, name, ylabel) in enumerate(DATASET_PANELS):
        draw_panel(image, (0, HEADER + i * PANEL_HEIGHT, WIDTH, PANEL_HEIGHT),
                   curves(metrics, prefix, x), title=name, xlabel=X_LABELS[x], ylabel=ylabel,
                   ylim=(0.0, 1.0))
    return save_png(out_png, image)


# -- reinforcement learning ----------------------------------------------------------------
#: RL panels: (title, y-axis label, fixed y limits, {column: legend label}).
RL_PANELS = (("Success rate", "success", (0.0, 1.0),
              {"success": "held-out", "train_success": "training episodes"}),
             ("Episode return", "return", None,
              {"return": "held-out", "train_return": "training episodes"}),
             ("Episode length", "steps", None,
              {"episode_length": "held-out", "train_episode_length": "training episodes"}))
RL_REQUIRED = ("frames",) + tuple(c for p in RL_PANELS for c in p[3])


def draw_rl_figures(metrics_csv, out_dir=None, episodes_csv=None, title: str = "") -> list[Path]:
    """An RL run's figures: ``figure-frames.png`` (success, return and episode length vs
    frames, held-out and training) and, given ``episodes_csv``, ``figure-episodes.png`` (the
    return of every training episode vs frames and its moving mean; the title gives the
    standard deviation of that curve, seed 003 Table 2)."""
    metrics_csv = Path(metrics_csv)
    out = Path(out_dir) if out_dir is not None else metrics_csv.parent
    metrics = read_metrics(metrics_csv)
    missing = [c for c in RL_REQUIRED if c not in metrics]
    if missing:
        raise ValueError(f"{metrics_csv}: metrics lack the column(s) {missing}")
    name = title or metrics_csv.parent.name
    image = canvas(WIDTH, HEADER + PANEL_HEIGHT * len(RL_PANELS))
    text(image, f"{name}: evaluation and training vs environment frames", (WIDTH / 2, 24),
         scale=0.6, anchor="centre", thickness=2)
    for i, (panel, ylabel, ylim, columns) in enumerate(RL_PANELS):
        series = [Series(label, metrics["frames"], metrics[c]) for c, label in columns.items()]
        draw_panel(image, (0, HEADER + i * PANEL_HEIGHT, WIDTH, PANEL_HEIGHT), series,
                   title=panel, xlabel=X_LABELS["frames"], ylabel=ylabel, ylim=ylim)
    paths = [save_png(out / "figure-frames.png", image)]
    if episodes_csv is not None and Path(episodes_csv).exists():
        paths.append(draw_episode_curve(episodes_csv, out / "figure-episodes.png", name))
    return paths


def draw_episode_curve(episodes_csv, out_png, name: str = "", window: int = 20) -> Path:
    """Training episode return vs frames (columns ``frames``, ``return``) with a moving mean."""
    episodes = read_metrics(episodes_csv)
    frames, returns = episodes.get("frames", np.zeros(0)), episodes.get("return", np.zeros(0))
    kernel = np.ones(min(window, max(len(returns), 1))) / min(window, max(len(returns), 1))
    smooth = np.convolve(returns, kernel, mode="valid") if len(returns) else returns
    std = float(np.std(returns)) if len(returns) else math.nan
    series = [Series("episode return", frames, returns),
              Series(f"mean of {len(kernel)}", frames[len(kernel) - 1:], smooth)]
    height = 420
    image = canvas(WIDTH, height)
    draw_panel(image, (0, 0, WIDTH, height), series, xlabel=X_LABELS["frames"],
               ylabel="return", title=f"{name}: training episode return ({len(returns)} "
               f"episodes, std {std:.3g})")
    return save_png(out_png, image)


def draw_family_figures(run_path, family: str) -> list[Path]:
    """Redraw a run's figures from its files: the imitation figures (vs agent runs and
    dataset states) or the reinforcement-learning ones (vs frames, training episodes)."""
    run_path = Path(run_path)
    if family == "imitation":
        return draw_run_figures(run_path / "metrics.csv", run_path / "figures")
    episodes = run_path / "episodes.csv"
    return draw_rl_figures(run_path / "metrics.csv", run_path / "figures",
                           episodes_csv=episodes if episodes.exists() else None)
