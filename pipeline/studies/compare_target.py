"""``make compare STUDY=target``'s own report: seed 001's Table 1 (trajectory length by
algorithm) and Figure 4 (success on trained vs untrained targets, each collision mode), for our
presets and baselines beside the seed's figures.

Every figure pools a variant's seeds over their episodes: success with its Wilson interval;
trajectory length (steps, over the successful episodes, seed 001's measure), metres per metre
of the shortest path (over the successes) and collision rate are episode-weighted means.
Episodes follow the seed's test protocol (a contact is a failure, 500 steps at most), so a
variant that never succeeds has no trajectory length ('n/a'), and the mean length of all its
episodes is given beside it (capped, so not the seed's random-walk 2744 steps).

Writes ``table1.md``, ``figure4.png`` and ``target-report.json`` into the comparison folder
and appends Table 1 to ``comparison.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pipeline.eval.session import json_metrics
from pipeline.reporting.seeds import wilson_interval

#: Seed 001's Table 1 (average trajectory length, steps), for the variant that plays its row.
SEED_TABLE1 = {"target-random": ("Random Walk", 2744.3),
               "target-a3c": ("Target-driven RL", 210.7),
               "target-dagger": ("Deep DAgger Collision-Avoiding", 233.4),
               "target-dagger-ignore": ("Deep DAgger Collision-Indifferent", 148.9)}
SUITE_TITLES = {"target-train": "trained targets", "target-heldout-targets": "held-out targets",
                "target-heldout-scenes": "held-out scenes"}


def pool(results: list[dict]) -> dict:
    """One variant's seeds (metrics dicts of one suite) pooled over their episodes; empty
    when every seed skipped the suite."""
    runs = [r for r in results if "skipped" not in r and r.get("episodes")]
    if not runs:
        return {}
    k, n = sum(r["successes"] for r in runs), sum(r["episodes"] for r in runs)
    lo, hi = wilson_interval(int(round(k)), int(n))

    def weighted(key: str, weight: str) -> float:
        pairs = [(r[key], r[weight]) for r in runs
                 if r.get(key) is not None and math.isfinite(r[key]) and r[weight] > 0]
        total = sum(w for _, w in pairs)
        return sum(v * w for v, w in pairs) / total if total else math.nan

    return {"successes": k, "episodes": n, "success": k / n, "success_lo": lo,
            "success_hi": hi, "success_length": weighted("success_length", "successes"),
            "path_ratio": weighted("path_ratio", "successes"),
            "episode_length": weighted("episode_length", "episodes"),
            "collision_rate": weighted("collision_rate", "episodes")}


def _run_facts(path: Path) -> dict:
    """Minutes trained, collision mode and data collected of one run (config and metrics)."""
    from pipeline.runs.files import read_metrics

    config = json.loads((path / "config.json").read_text())
    metrics = read_metrics(path / "metrics.csv") if (path / "metrics.csv").exists() else {}
    unit = "states" if "dataset_size" in metrics else "frames"
    column = metrics.get("dataset_size" if unit == "states" else "frames")
    seconds = metrics.get("wall_seconds")
    return {"minutes": float(seconds[-1]) / 60 if seconds is not None and len(seconds)
            else math.nan,
            "collisions": config.get("world", {}).get("collisions", "end"),
            "unit": unit, "data": float(column[-1]) if column is not None and len(column)
            else math.nan}


def gather(study, variants, seeds, runs: dict) -> dict:
    """``{variant: {"facts": [per seed], "suites": {suite: pooled}}}``."""
    suites = (study.final_suite, *study.extra_suites)
    out = {}
    for v in variants:
        per_seed = [runs[(v.name, s)] for s in seeds]
        out[v.name] = {"facts": [_run_facts(Path(r["path"])) for r in per_seed],
                       "suites": {suite: pool([r.get("suites", {}).get(suite, {"skipped": ""})
                                               if suite != study.final_suite else r["final"]
                                               for r in per_seed])
                                  for suite in suites}}
    return out


def _rate(p: dict) -> str:
    if not p:
        return "n/a"
    return (f"{int(p['successes'])}/{int(p['episodes'])} "
            f"({100 * p['success_lo']:.0f}–{100 * p['success_hi']:.0f} %)")


def _num(value: float, digits: int = 1) -> str:
    return f"{value:,.{digits}f}" if value is not None and math.isfinite(value) else "n/a"


def table1(report: dict, study, n_seeds: int) -> str:
    suites = (study.final_suite, *study.extra_suites)
    trained = study.final_suite
    head = (f"Seed 001's Table 1 and Figure 4 as measured here: {n_seeds} seed(s) per variant, "
            f"{study.final_episodes} episode(s) per start/target pair of each suite, seed 001's test "
            "protocol (a contact is a failure, at most 500 steps). Trajectory length: steps of "
            f"the successful episodes on {SUITE_TITLES.get(trained, trained)} (seed 001's "
            "measure); all episodes: the mean steps of every episode, failures included.\n\n")
    cols = ["variant", "training collisions", "minutes", "data collected", "trajectory length",
            "seed 001's", "all episodes", "path ÷ shortest", "collisions"]
    cols += [f"success, {SUITE_TITLES.get(s, s)}" for s in suites]
    lines = ["| " + " | ".join(cols) + " |", "|---|---|" + "---:|" * (len(cols) - 2)]
    for name, entry in report.items():
        facts, pooled = entry["facts"], entry["suites"]
        t = pooled[trained]
        data = [f["data"] for f in facts if math.isfinite(f["data"])]
        seed_row = SEED_TABLE1.get(name)
        cells = [name, "/".join(sorted({f["collisions"] for f in facts})),
                 _num(sum(f["minutes"] for f in facts) / len(facts), 0),
                 f"{_num(sum(data) / len(data), 0)} {facts[0]['unit']}" if data else "n/a",
                 _num(t.get("success_length", math.nan)),
                 f"{seed_row[1]} ({seed_row[0]})" if seed_row else "—",
                 _num(t.get("episode_length", math.nan)), _num(t.get("path_ratio", math.nan), 2),
                 f"{100 * t['collision_rate']:.1f} %" if t else "n/a"]
        cells += [_rate(pooled[s]) for s in suites]
        lines.append("| " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def draw_figure4(report: dict, study, out_png: Path, n_seeds: int) -> Path:
    from pipeline.reporting.bars import Bar, draw_bars

    suites = (study.final_suite, *study.extra_suites)
    groups = {name: [Bar(p["success"], p["success_lo"], p["success_hi"]) if p else Bar(math.nan)
                     for p in (entry["suites"][s] for s in suites)]
              for name, entry in report.items()}
    return draw_bars(out_png, groups, [SUITE_TITLES.get(s, s) for s in suites],
                     title=f"success on trained vs untrained targets ({n_seeds} seed(s), "
                           "95 % Wilson intervals)", ylabel="success")


def write_target_report(folder: Path, study, variants, seeds, runs: dict) -> None:
    report = gather(study, variants, seeds, runs)
    table = table1(report, study, len(seeds))
    (folder / "table1.md").write_text(table)
    with open(folder / "comparison.md", "a") as out:
        out.write("\n" + table)
    (folder / "target-report.json").write_text(json.dumps(
        {name: {"facts": [json_metrics(f) for f in e["facts"]],
                "suites": {s: json_metrics(p) for s, p in e["suites"].items()}}
         for name, e in report.items()}, indent=1, allow_nan=False) + "\n")
    draw_figure4(report, study, folder / "figure4.png", len(seeds))
    print(table)
