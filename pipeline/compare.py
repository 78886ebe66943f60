"""``make compare``: the five imitation presets under one budget and seed, one table, one figure.

Each preset trains in ``<runs_dir>/compare-<time>/<algo>/`` with the same options; then
``comparison.md`` (final success, distance, accuracy, states collected per preset) and
``comparison.png`` (success vs states collected) are written beside them -- the project's own
version of seed 000's comparison.
"""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.algorithms import IMITATION
from pipeline.config import make_config
from pipeline.reporting import figures
from pipeline.rundir import RunDir
from pipeline.families import train


def compare(overrides: dict, algos=IMITATION) -> Path:
    """Train every preset of ``algos`` with ``overrides``; return the comparison folder."""
    configs = {algo: make_config(algo, overrides) for algo in algos}  # all checked up front
    first = configs[algos[0]]
    folder = Path(first.log.runs_dir) / (first.log.run_name
                                         or f"compare-{time.strftime('%Y%m%d-%H%M%S')}")
    runs = {}
    for algo, config in configs.items():
        config.log.runs_dir, config.log.run_name = str(folder), algo
        run = RunDir.create(config)
        train(run)
        runs[algo] = run.metrics_csv
    table = figures.comparison_table(runs)
    (folder / "comparison.md").write_text(table + "\n")
    figures.draw_comparison(runs, folder / "comparison.png", x="dataset_size",
                            title="success vs states collected")
    print(table)
    return folder
