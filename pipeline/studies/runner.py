"""``make study NAME=...``: train what a study lacks, evaluate it, keep its records, write its
page.

For each (protocol, variant, seed) asked for, in seed order (a drift of the host's speed over
the hours then touches every variant alike):

1. a finished **record** (``<results>/<study>/<protocol>/<variant>-seed<k>/``, made with the
   same options: checked before anything trains) is read back — nothing trains;
2. else the **run** in ``<runs>/<study>/<protocol>/<variant>-seed<k>/`` is trained (or resumed
   where it was cut off), driven on each of the study's evaluations, its kept in-run weights
   scored for the curve variants, and its record written;

then the page ``<results>/<study>.md`` and its figures are written from every record of the
study (:mod:`pipeline.studies.page`), whatever this call ran. Ctrl-C or SIGTERM stops the
current run (it resumes next time) and writes the page of what is done.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from pipeline.config.errors import ConfigError
from pipeline.eval.session import json_metrics
from pipeline.runs import stop
from pipeline.runs.files import read_metrics, replace_rows
from pipeline.runs.rundir import RunDir
from pipeline.studies import records
from pipeline.studies.compare import _check_earlier, parse_list
from pipeline.studies.spec import StudySpec, run_config


@dataclass(frozen=True)
class Slot:
    """One (protocol, variant, seed) of a study, with where its run and record live."""

    protocol: str
    variant: str
    seed: int
    run: Path
    record: Path

    @property
    def label(self) -> str:
        return f"{self.protocol}/{self.variant}-seed{self.seed}"


def slot(spec: StudySpec, protocol: str, variant: str, seed: int, results: Path,
         runs: Path) -> Slot:
    name = f"{variant}-seed{seed}"
    return Slot(protocol, variant, seed, Path(runs) / spec.name / protocol / name,
                Path(results) / spec.name / protocol / name)


def study_options(overrides: dict) -> dict:
    """Take ``make study``'s own keys (``protocols``, ``variants``, ``seeds``, ``results``,
    ``runs``, ``layouts``) out of ``overrides``; what is left are training options for every
    run (they are recorded in each run's config, and a record made without them is refused)."""
    out = {}
    for key in ("protocols", "variants"):
        if overrides.get(key):
            out[key] = parse_list(overrides.pop(key), key)
        overrides.pop(key, None)
    if overrides.get("seeds"):
        out["seeds"] = parse_list(overrides.pop("seeds"), "seeds", int)
    overrides.pop("seeds", None)
    for key in ("results", "runs"):
        if key in overrides:
            out[key] = Path(overrides.pop(key))
    if "layouts" in overrides:
        value = str(overrides.pop("layouts"))
        if not value.isdigit():
            raise ConfigError(f"layouts={value!r}: give a count of each evaluation's first "
                              "layouts (0 = all of them)")
        out["layouts"] = int(value)
    return out


def run_study(spec: StudySpec, protocols=None, variants=None, seeds=None, extra=None,
              results: Path = Path("docs/results"), runs: Path = Path("runs/studies"),
              layouts: int = 0, command: str = "", readme: Path | None = None) -> Path:
    """Train, evaluate and record what ``spec`` lacks among the (protocol, variant, seed)
    asked for (default: all), then write its page (and, with ``readme``, the study's row of
    that README's results table); returns the page's path."""
    from pipeline.studies.headline import update_readme
    from pipeline.studies.page import write_page

    protocols = tuple(protocols or (p.name for p in spec.protocols))
    variants = tuple(variants or (v.name for v in spec.variants))
    seeds = tuple(spec.seeds if seeds is None else seeds)
    todo = []
    for seed in seeds:
        for protocol in protocols:
            for variant in variants:
                config = run_config(spec, protocol, variant, seed, extra)  # all checked first
                s = slot(spec, protocol, variant, seed, results, runs)
                config.log.runs_dir, config.log.run_name = str(s.run.parent), s.run.name
                for where in (s.record, s.run):
                    _check_earlier(where, config)
                todo.append((s, config))
    try:
        for s, config in todo:
            run_slot(spec, s, config, layouts)
            stop.raise_if_asked()
    finally:
        page = write_page(spec, Path(results), command=command)
        if readme is not None and spec.headline:
            update_readme(readme, spec.headline, page)
    return page


def run_slot(spec: StudySpec, s: Slot, config, layouts: int = 0) -> None:
    """Make the record of one slot, reusing whatever an earlier call left."""
    if records.is_complete(s.record, spec.record_files(s.variant)):
        print(f"study: {s.label} is done already ({s.record}), reused", flush=True)
        return
    if not _trained(s.run):
        _train(s.run, config)
        if stop.asked():
            return
    for evaluation in spec.evaluations:
        _evaluate(s.run, evaluation, layouts)
    if s.variant in spec.curve:
        score_curve(s.run, spec.evaluations[0], layouts)
    records.keep(s.run, s.record)
    print(f"study: {s.label} recorded in {s.record}", flush=True)


def _trained(path: Path) -> bool:
    """Whether the run's training spent its budget (its last checkpoint's counters say so)."""
    from pipeline.loops.harness import budget_fraction

    if not (path / "config.json").exists():
        return False
    run = RunDir.read(path)
    state = run.load_checkpoint()
    return state is not None and budget_fraction(
        run.config, state["counters"], state["counters"]["wall_seconds"]) >= 1.0


def _train(path: Path, config) -> None:
    from pipeline.loops.train import train

    resume = (path / "config.json").exists()
    print(f"study: {'resuming' if resume else 'training'} {path}", flush=True)
    with records.measured(path, "train"):
        train(RunDir.resume(path) if resume else RunDir.create(config))


def _evaluate(path: Path, evaluation, layouts: int = 0, weights_file=None) -> dict:
    """The run's metrics on ``evaluation`` (read back when an earlier call wrote them)."""
    from pipeline.eval.trained import evaluate_run

    out = path / evaluation.file
    if weights_file is None and out.exists():
        return json.loads(out.read_text())
    options = {"world.test_suite": evaluation.suite, "eval.episodes": evaluation.episodes,
               "eval.layouts": layouts, "eval.video": False, **evaluation.options}
    recs = []
    with records.measured(path, "evaluate" if weights_file is None else "curve"):
        metrics = json_metrics(evaluate_run(RunDir.read(path, options), records=recs,
                                            weights_file=weights_file))
    if weights_file is None:
        replace_rows(path / out.name.replace("final-eval", "final-episodes")
                     .replace(".json", ".csv"), recs)
        out.write_text(json.dumps(metrics, indent=1, allow_nan=False) + "\n")
    return metrics


def score_curve(path: Path, evaluation, layouts: int = 0) -> dict:
    """``curve.json``: each kept in-run weights file of the run scored on ``evaluation``, with
    the minutes, learner updates and states of its moment (``metrics.csv``'s row of that
    evaluation). The last kept weights are the final policy: its score is the evaluation's."""
    out = path / "curve.json"
    if out.exists():
        return json.loads(out.read_text())
    run = RunDir.read(path)
    kept = run.kept_policies()
    if not kept:
        raise ConfigError(f"{path} kept no in-run weights: train it with eval.keep_weights=true "
                          "to score its curve")
    rows = read_metrics(path / "metrics.csv")
    final = run.policy_path.read_bytes()
    points = []
    for index, file in kept.items():
        at = [i for i, e in enumerate(rows.get("evaluation", ())) if int(e) == index]
        if not at:
            continue  # weights kept, but the run stopped before its row was written
        row = {k: float(v[at[0]]) for k, v in rows.items() if k in _CURVE_COLUMNS}
        same = file.read_bytes() == final
        metrics = _evaluate(path, evaluation, layouts, None if same else file)
        minutes = row.get("wall_seconds", float("nan")) / 60  # none in the reproducible mode
        points.append({"evaluation": index,
                       "minutes": round(minutes, 3) if math.isfinite(minutes) else None,
                       "learner_updates": row.get("learner_updates"),
                       "states": row.get("dataset_size"),
                       "successes": int(round(metrics["successes"])),
                       "episodes": int(metrics["episodes"])})
    curve = {"suite": evaluation.suite, "evaluation": evaluation.name, "points": points}
    out.write_text(json.dumps(curve, indent=1, allow_nan=False) + "\n")
    return curve


_CURVE_COLUMNS = ("wall_seconds", "learner_updates", "dataset_size")


def main_study(name: str, overrides: dict, command: str = "") -> Path:
    """The CLI's ``study NAME key=value ...``."""
    from pipeline.studies.catalogue import study_spec

    spec = study_spec(name)
    options = study_options(overrides)
    readme = Path("README.md")  # the repository's, when the page goes to its docs/results
    if "results" not in options and readme.exists():
        options["readme"] = readme
    return run_study(spec, extra=overrides, command=command, **options)
