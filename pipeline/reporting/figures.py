"""A run's ``metrics.csv`` and the figures drawn from it (seed 000 Figures 5, 6 and 8).

``metrics.csv`` is a wide CSV, one row per evaluation, written only through
:func:`pipeline.runs.files.write_metrics_row` (and read with its :func:`~pipeline.runs.files.read_metrics`). Columns used here: ``agent_runs``, ``dataset_size``,
``learner_updates``, ``success``, ``distance``, ``accuracy``,
``episode_length``, ``spl``; others are kept and ignored. A further evaluation of the same
metric (e.g. random textures) goes in columns named ``<metric>_<suffix>`` (``success_random``,
``distance_random``, ...): each becomes its own curve, with a legend.

Reinforcement-learning runs (:func:`draw_rl_figures`) plot held-out and training success,
return and episode length against env ``frames``, and the training episode-reward curve
(``episodes.csv``: one row per finished training episode) with its standard deviation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pipeline.reporting.plot import Series, canvas, draw_panel, save_png, text
from pipeline.runs.files import read_metrics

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


def draw_bands(curves: dict, out_png, xlabel: str, title: str, log: bool = False) -> Path:
    """Success against ``xlabel`` for several variants, each the mean of its seeds' curves
    (``{name: [(x, success), ...]}``) with its 95 % band (clipped to 0..1), x on a log axis
    with ``log``."""
    from pipeline.reporting.seeds import banded

    series = []
    for name, runs in curves.items():
        grid, mean, lo, hi = banded(runs, log=log)
        series.append(Series(name, grid, mean, lo.clip(0, 1), hi.clip(0, 1)))
    image = canvas(WIDTH, 420)
    draw_panel(image, (0, 0, WIDTH, 420), series, xlabel=xlabel, ylabel="success",
               ylim=(0.0, 1.0), xlog=log, title=title)
    return save_png(out_png, image)
