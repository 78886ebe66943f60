"""Seed 002's robustness tables for a trained buzz-wire run (Tables 4.3-4.6).

Each condition re-evaluates the run's ``policy.pt`` (:func:`pipeline.eval.trained.evaluate_run`) on
both evaluation suites (``wire-sine-50``, ``wire-multisine-50``), one episode a wire:

=================  ===================================================================
``estimated``      FENet's features of the clean image (seed 002's "environment with
                   estimated features": Tables 4.3 / 4.4, first column)
``noisy``          the same plus the feature-noise profile (their "Noisy" column)
``gauss 21|31|41`` Gaussian blur of the image before FENet (Table 4.5)
``motion 5|10|20`` motion blur along the loop's heading before FENet (Table 4.6)
=================  ===================================================================

A run on ground-truth features (``wire-dqn-gt``) is evaluated through a FENet: its own
``buzzwire.fenet`` or the one given (``fenet=runs/<a wire-dqn-ef run>/fenet.pt``). A pixel run
(``wire-dqn-pixels``) has no features: it gets the clean and the blurred conditions.
The conditions run in ``workers`` processes; ``robustness.json`` and ``robustness.md`` are
written into the run directory. Command line::

    python -m pipeline robustness RUN=runs/<dir> [fenet=PATH] [layouts=N] [workers=2]
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.runs.processes import in_processes

SUITES = ("wire-sine-50", "wire-multisine-50")
#: condition -> the evaluation options it sets.
CONDITIONS = {
    "estimated": {}, "noisy": {"noise.features": "profile"},
    **{f"gauss {k}": {"noise.gaussian_blur": str(k)} for k in (21, 31, 41)},
    **{f"motion {k}": {"noise.motion_blur": str(k)} for k in (5, 10, 20)},
}
#: Seed 002's figures (wires completed of 50): Tables 4.3 / 4.4 (pi_GT, pi_EF), 4.5, 4.6 (pi_EF).
SEED = {
    "wire-dqn-gt": {("wire-sine-50", "estimated"): 7, ("wire-sine-50", "noisy"): 0,
                    ("wire-multisine-50", "estimated"): 0, ("wire-multisine-50", "noisy"): 0},
    "wire-dqn-ef": {("wire-sine-50", "estimated"): 45, ("wire-sine-50", "noisy"): 38,
                    ("wire-multisine-50", "estimated"): 30, ("wire-multisine-50", "noisy"): 20,
                    ("wire-sine-50", "gauss 21"): 32, ("wire-sine-50", "gauss 31"): 36,
                    ("wire-sine-50", "gauss 41"): 22, ("wire-multisine-50", "gauss 21"): 12,
                    ("wire-multisine-50", "gauss 31"): 15, ("wire-multisine-50", "gauss 41"): 4,
                    ("wire-sine-50", "motion 5"): 34, ("wire-sine-50", "motion 10"): 17,
                    ("wire-sine-50", "motion 20"): 31, ("wire-multisine-50", "motion 5"): 10,
                    ("wire-multisine-50", "motion 10"): 3, ("wire-multisine-50", "motion 20"): 10},
}
TABLES = (("4.3 / 4.4: estimated features, with and without feature noise", ("estimated", "noisy")),
          ("4.5: Gaussian blur of the camera image", ("gauss 21", "gauss 31", "gauss 41")),
          ("4.6: motion blur of the camera image", ("motion 5", "motion 10", "motion 20")))


def evaluations(run_dir, fenet: str = "", layouts: int = 0) -> list[tuple[str, str, dict]]:
    """(suite, condition, evaluation options) of every evaluation the run gets."""
    from pipeline.runs.rundir import RunDir

    config = RunDir.read(run_dir).config
    pixels = config.buzzwire.features == "none"
    base = {"eval.video": "false", "noise.features": "off"}
    if layouts:
        base["eval.layouts"] = str(layouts)
    if not pixels:
        base["buzzwire.features"] = "estimated"
        if fenet:
            base["buzzwire.fenet"] = fenet
    out = []
    for suite in SUITES:
        for name, options in CONDITIONS.items():
            if pixels and name in ("estimated", "noisy"):
                name, options = ("clean", {}) if name == "estimated" else (None, None)
            if name is not None:
                out.append((suite, name, {**base, "world.test_suite": suite, **options}))
    return out


def _evaluate(job) -> dict:
    from pipeline.runs.rundir import RunDir
    from pipeline.eval.trained import evaluate_run

    run_dir, options = job
    return evaluate_run(RunDir.read(run_dir, options))


def robustness(run_dir, fenet: str = "", layouts: int = 0, workers: int = 2) -> dict:
    """Evaluate every condition; write and return ``{"algo", "results": [...]}``."""
    from pipeline.runs.files import write_atomic
    from pipeline.runs.rundir import RunDir
    from pipeline.worlds import hooks

    run = RunDir.read(run_dir)  # a bad run, or a missing FENet, fails here before any work
    jobs = evaluations(run_dir, fenet, layouts)
    for _, _, options in jobs[:1]:
        config = RunDir.read(run_dir, options).config
        hooks(config).check_trained(config)
    metrics = in_processes(_evaluate, [(str(run_dir), o) for _, _, o in jobs], workers)
    results = [{"suite": s, "condition": c, "successes": int(m["successes"]),
                "episodes": int(m["episodes"]), "success_lo": m["success_lo"],
                "success_hi": m["success_hi"], "death_rate": m["death_rate"]}
               for (s, c, _), m in zip(jobs, metrics)]
    report = {"algo": run.config.algo, "run": str(run_dir), "results": results}
    write_atomic(Path(run_dir) / "robustness.json", json.dumps(report, indent=2).encode())
    write_atomic(Path(run_dir) / "robustness.md", markdown(report).encode())
    return report


def markdown(report: dict) -> str:
    """Tables 4.3-4.6: wires completed (of N) with the 95 % interval, seed 002's beside."""
    seed = SEED.get(report["algo"], {})
    cell = {(r["suite"], r["condition"]): r for r in report["results"]}
    out = [f"Robustness of `{report['run']}` ({report['algo']}): wires completed, 95 % "
           "interval in brackets; seed 002's figure after the slash where it reports one."]
    for title, conditions in TABLES:
        if report["algo"] == "wire-dqn-pixels" and conditions[0] == "estimated":
            title, conditions = "clean camera image (no features)", ("clean",)
        out += ["", f"Table {title}", "",
                "| suite | " + " | ".join(conditions) + " |", "|---|" + "---|" * len(conditions)]
        for suite in SUITES:
            cells = []
            for c in conditions:
                r = cell.get((suite, c))
                if r is None:
                    cells.append("-")
                    continue
                n = r["episodes"]
                text = (f"{r['successes']}/{n} [{round(n * r['success_lo'])}-"
                        f"{round(n * r['success_hi'])}]")
                cells.append(text + (f" / {seed[(suite, c)]}" if (suite, c) in seed else ""))
            out.append(f"| `{suite}` | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"
