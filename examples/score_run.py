"""Score one of our runs as the outside learners are scored (``pipeline.evaluate`` of the run
directory on its held-out world, without and with the turn-reversal rule) and write its JSON
next to theirs, so the table of docs/results/outside-learners.md has our learner in it.

Our agents apply the rule themselves (``nodes.no_reversal``, on in every preset): for a run
both scorings drive the same agent, the second also wrapped in ``envs.outside.NoReversal``.
The minutes and the states are the run's own: the wall-clock seconds and the states seen of
its last ``metrics.csv`` row.

    python examples/score_run.py /work/runs43/dagger-s0 --results docs/results/outside
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import _common as common


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("run", help="a run directory (runs/<name>)")
    p.add_argument("--name", default=None, help="the learner's name (default: ours-<run>)")
    p.add_argument("--eval-suite", default="course-test-100", help="held-out suite scored")
    p.add_argument("--eval-layouts", type=int, default=None,
                   help="score the first N layouts of the suite only (default: all)")
    p.add_argument("--results", default=None, metavar="DIR",
                   help="write DIR/<name>.json and DIR/../outside-learners.md")
    p.add_argument("--threads", type=int, default=1, help="torch threads (see _common.parser)")
    return p.parse_args(argv)


def run_facts(run: Path) -> dict:
    """The run's algorithm, budget, minutes and states (its last metrics row)."""
    from pipeline.runs.rundir import RunDir

    cfg = RunDir.read(run).config
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{run / 'metrics.csv'} has no row: the run has not been evaluated")
    last = rows[-1]
    return {"algo": cfg.algo, "minutes": cfg.budget.minutes,
            "wall_minutes": round(float(last["wall_seconds"]) / 60.0, 2),
            "states": int(float(last["states_seen"])), "agent_no_reversal": cfg.nodes.no_reversal,
            "view": "x".join(str(n // (2 if cfg.world.crop_bottom and i == 0 else 1))
                             for i, n in enumerate(cfg.world.image_size))}


def main(argv=None) -> int:
    import torch

    from pipeline.runs import stop

    args = parse(argv)
    torch.set_num_threads(args.threads)
    run = Path(args.run)
    facts = run_facts(run)
    name = args.name or f"ours-{run.name}"
    with stop.handling():
        try:
            scores = common.score(run, args, algo=None)
        except KeyboardInterrupt:
            return stop.exit_code()
    record = {"learner": name, "about": f"our {facts['algo']} run {run.name} (pipeline.evaluate "
              "of the run directory)", "command": common.command(argv), **common.provenance(),
              **facts, "eval_suite": args.eval_suite, "eval_layouts": args.eval_layouts,
              "scores": scores}
    if args.results:
        path = common.write_results(Path(args.results), name, record)
        print(f"results: {path}")
    return 0


if __name__ == "__main__":
    from pipeline.runs import stop

    stop.exit_with(main())
