"""Making one run of a study or comparison: check that an earlier run in its folder was made
with the same options, train it (or resume it where it was cut off), drive it on each held-out
evaluation and, for a curve, score the weights it kept at its in-run evaluations.

``make study`` (:mod:`pipeline.studies.runner`) and ``make compare``
(:mod:`pipeline.studies.compare`) make their runs with these functions alone; each call reuses
whatever an earlier one left (a finished evaluation is read back, a trained run is not trained
again), so a study of many runs can be made in parts over several sessions.
"""

from __future__ import annotations

import json
import math
from contextlib import nullcontext
from pathlib import Path

from pipeline.config.errors import ConfigError
from pipeline.eval.session import json_metrics
from pipeline.runs import stop
from pipeline.runs.files import read_metrics, replace_rows
from pipeline.runs.rundir import RunDir
from pipeline.studies import records


def leaves(config) -> dict:
    """``{"section.key": value}`` of a config (top-level options under their own name)."""
    out = {}
    for section, value in config.to_dict().items():
        if isinstance(value, dict):
            out.update({f"{section}.{k}": v for k, v in value.items()})
        else:
            out[section] = value
    return out


def check_earlier(path: Path, config, fix: str) -> None:
    """A run (or record) an earlier call left in ``path`` must have been made with ``config``
    (its ``log`` options aside): otherwise the figures would mix two set-ups. ``fix`` says how
    to go on (e.g. "give the comparison another log.run_name")."""
    if not (path / "config.json").exists():
        return
    from pipeline.config.resolve import reopen_config
    from pipeline.runs.rundir import read_config

    saved = leaves(reopen_config(read_config(path), source=str(path / "config.json")))
    differ = [f"{key}: {saved.get(key)!r} there, {value!r} now"
              for key, value in leaves(config).items()
              if not key.startswith("log.") and saved.get(key) != value]
    if differ:
        raise ConfigError(f"{path} holds a run made with other options ({'; '.join(differ)}); "
                          f"{fix}")


def trained(path: Path) -> bool:
    """Whether the run's training spent its budget (its last checkpoint's counters say so)."""
    from pipeline.loops.harness import budget_fraction

    if not (path / "config.json").exists():
        return False
    run = RunDir.read(path)
    state = run.load_checkpoint()
    return state is not None and budget_fraction(
        run.config, state["counters"], state["counters"]["wall_seconds"]) >= 1.0


def train(path: Path, config, tag: str) -> None:
    """Train the run in ``path`` (``config`` places it there), resuming a cut-off one; its
    wall and CPU minutes, and the host's speed measured just before
    (:mod:`pipeline.studies.speed`), are appended to its ``host.json``."""
    from pipeline.loops.train import train as train_run
    from pipeline.studies import speed

    resume = (path / "config.json").exists()
    print(f"{tag}: {'resuming' if resume else 'training'} {path}", flush=True)
    with records.measured(path, "train", **{speed.KEY: speed.host_speed()}):
        train_run(RunDir.resume(path) if resume else RunDir.create(config))


def evaluate(path: Path, evaluation, layouts: int = 0, weights_file=None,
             tag: str = "study") -> dict:
    """The run's metrics on ``evaluation`` (read back when an earlier call wrote them; with
    ``weights_file``, those weights are scored and nothing is written). An optional evaluation
    the run's network cannot drive is recorded as ``{"skipped": why}``."""
    from pipeline.eval.trained import evaluate_run

    out = path / evaluation.file
    if weights_file is None and out.exists():
        return json.loads(out.read_text())
    options = {"world.test_suite": evaluation.suite, "eval.episodes": evaluation.episodes,
               "eval.layouts": layouts, "eval.video": False, **evaluation.options}
    recs = []
    try:
        with records.measured(path, "evaluate") if weights_file is None else nullcontext():
            metrics = json_metrics(evaluate_run(RunDir.read(path, options), records=recs,
                                                weights_file=weights_file))
    except ConfigError as err:
        if not evaluation.optional or weights_file is not None:
            raise
        print(f"{tag}: {path.name} not driven on {evaluation.suite}: {err}", flush=True)
        metrics = {"skipped": str(err)}
    if weights_file is None:
        if recs:  # course by course, for paired reading across runs
            replace_rows(path / out.name.replace("final-eval", "final-episodes")
                         .replace(".json", ".csv"), recs)
        out.write_text(json.dumps(metrics, indent=1, allow_nan=False) + "\n")
    return metrics


def run_state(path: Path, evaluations) -> str:
    """What :func:`make_run` finds in ``path``: ``"done"`` (driven on every one of
    ``evaluations``), ``"trained"`` (an evaluation left) or ``"to train"`` (new or stopped)."""
    if all((path / e.file).exists() for e in evaluations):
        return "done"
    return "trained" if trained(path) else "to train"


def needs_training(path: Path, evaluations) -> bool:
    """Whether :func:`make_run` would train (or resume) the run in ``path``."""
    return run_state(path, evaluations) == "to train"


def make_run(path: Path, config, evaluations, layouts: int = 0, tag: str = "study") -> dict:
    """Train the run in ``path`` unless it is trained, then drive it on each of
    ``evaluations`` not yet driven; ``{evaluation name: metrics}``, or ``{}`` when a stop was
    asked for during training (the run resumes next time)."""
    state = run_state(path, evaluations)
    if state == "done":
        print(f"{tag}: {path.name} is done already ({path}), reused", flush=True)
    elif state == "trained":
        print(f"{tag}: {path.name} is trained already, evaluating it", flush=True)
    else:
        train(path, config, tag)
        if stop.asked():
            return {}
    return {e.name: evaluate(path, e, layouts, tag=tag) for e in evaluations}


def score_curve(path: Path, evaluation, layouts: int = 0, workers: int = 2) -> dict:
    """``curve.json``: each kept in-run weights file of the run scored on ``evaluation``
    (``workers`` files at a time, each in a process of its own: training is over, the cores are
    free), with the minutes, learner updates and states of its moment (``metrics.csv``'s row of
    that evaluation). The last kept weights are the final policy: its score is the
    evaluation's."""
    from pipeline.runs.processes import in_processes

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
    moments = {}
    for index, file in kept.items():
        at = [i for i, e in enumerate(rows.get("evaluation", ())) if int(e) == index]
        if at:  # (none: weights kept, but the run stopped before its row was written)
            moments[index] = ({k: float(v[at[0]]) for k, v in rows.items()
                               if k in _CURVE_COLUMNS}, file)
    scored = {i: evaluate(path, evaluation, layouts) for i, (_, f) in moments.items()
              if f.read_bytes() == final}
    others = [i for i in moments if i not in scored]
    with records.measured(path, "curve"):
        jobs = [(str(path), evaluation, layouts, str(moments[i][1])) for i in others]
        scored.update(zip(others, in_processes(_score, jobs, workers) if workers > 1
                          else map(_score, jobs)))
    points = []
    for index, (row, _) in moments.items():
        minutes = row.get("wall_seconds", float("nan")) / 60  # none in the reproducible mode
        points.append({"evaluation": index,
                       "minutes": round(minutes, 3) if math.isfinite(minutes) else None,
                       "learner_updates": row.get("learner_updates"),
                       "states": row.get("dataset_size"),
                       "successes": int(round(scored[index]["successes"])),
                       "episodes": int(scored[index]["episodes"])})
    curve = {"suite": evaluation.suite, "evaluation": evaluation.name, "points": points}
    out.write_text(json.dumps(curve, indent=1, allow_nan=False) + "\n")
    return curve


def _score(job) -> dict:
    """One kept weights file of a run scored on an evaluation (a curve's point)."""
    path, evaluation, layouts, file = job
    return evaluate(Path(path), evaluation, layouts, Path(file))


_CURVE_COLUMNS = ("wall_seconds", "learner_updates", "dataset_size")


def last(metrics: dict, column: str) -> float:
    """The last value of a ``metrics.csv`` column; NaN where the run has none."""
    values = metrics.get(column)
    return float(values[-1]) if values is not None and len(values) else math.nan
