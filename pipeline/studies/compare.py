"""``make compare``: the variants of a study trained on several seeds under one budget, each
seed's policy driven on a large held-out suite, summarised with 95 % intervals.

A study (:data:`STUDIES`: ``imitation``, ``rl``, ``target``) is a group of variants to compare
(``make compare STUDY=rl``, ``study=rl``; ``FAMILY=``/``family=`` are its old name, taken with
a notice until 0.3.0). ``compare(overrides, study=..., algos=..., seeds=...)`` trains every
(variant, seed) in ``<runs_dir>/compare-<time>/<variant>-seed<k>/`` with the same options,
then evaluates each run's ``policy.pt`` on the study's final suite (imitation:
``course-test-100``, one episode a course; RL: ``labmaze-test-20``, two seeded spawns a layout; target: ``target-train``, then
``target-heldout-targets`` and ``target-heldout-scenes``, five starts a pair) and writes beside
them:

* ``comparison.md``: per variant, the mean final success over seeds with its t-interval, the
  pooled episodes with their Wilson interval, states collected (imitation) or frames (RL) with
  their t-interval, the x at which in-training success first reached ``level`` and, for
  imitation, each variant's states as a ratio of DAgger's (geometric means, with interval);
  below it, the runs whose learner updates ended below ``SLOW_SHARE`` (70 %) of their
  variant's median (:func:`pipeline.reporting.seeds.slow_runs`: the host gave them fewer
  updates in the budget);
* ``comparison.json``: every seed's figures, its learner ``updates`` among them (``null``
  where a seed never reached ``level``);
* ``comparison.png``: in-training success vs states (imitation) or frames (RL), the mean of the
  seeds with its 95 % band;
* per run, ``final-episodes.csv`` (and ``final-episodes-<suite>.csv``): one row per episode of
  its final evaluation (:func:`pipeline.eval.session.episode_record`), for reading runs course by
  course;
* the study's own report where it has one (target: seed 001's Table 1 and Figure 4,
  :mod:`pipeline.studies.compare_target`).

``compare`` is a thin form of ``make study`` (:mod:`pipeline.studies.runner`): the study is
a :class:`~pipeline.studies.spec.StudySpec` of one protocol, ``compare``, holding the study's
options (:func:`study_spec`); each run's options are assembled and its run made (checked,
trained or resumed, evaluated) by the same functions (:func:`~pipeline.studies.spec.run_config`,
:mod:`pipeline.studies.making`); what is its own is the folder it writes into and the summary
above. The same command with the same ``log.run_name`` carries on: a run that has its
``final-eval.json`` is read back, a trained one not yet evaluated is evaluated, one cut off
during training is resumed, and a run made with other options is refused before anything trains
(a comparison of many runs can outlive a session).
"""

from __future__ import annotations

import importlib
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pipeline.config.algorithms import AC, MAZE_IMITATION, TARGET
from pipeline.config.errors import ConfigError
from pipeline.eval.session import json_metrics
from pipeline.reporting import seeds as stats
from pipeline.reporting.figures import X_LABELS, draw_bands
from pipeline.runs.files import read_metrics
from pipeline.runs import stop
from pipeline.studies import making
from pipeline.studies.spec import (Evaluation, Protocol, StudySpec, Variant,  # noqa: F401
                                   parse_list, run_config)  # (Variant: re-exported)


@dataclass(frozen=True)
class Study:
    variants: tuple
    """Every variant the study can compare (``algos=`` picks among their names)."""
    final_suite: str
    final_episodes: int
    x: str
    """The x of the success curves and of the 'first reached' column: a metrics.csv column."""
    overrides: dict = field(default_factory=dict)
    """Options every run of the study gets (before the user's)."""
    extra_suites: tuple = ()
    """Suites each run is also driven on (``final-eval-<suite>.json``); a suite the run's
    network cannot drive (a per-scene head on strange scenes) is recorded as skipped."""
    report: str = ""
    """``module:function`` writing the study's own tables and figures beside the comparison:
    ``function(folder, study, variants, seeds, runs)``."""


STUDIES = {
    "imitation": Study(tuple(Variant(a, a) for a in MAZE_IMITATION), "course-test-100", 1,
                        "dataset_size"),
    # Seed 003's question is how fast PPO learns to navigate with and without the depth
    # losses: the runs train and are evaluated on the same 20 larger layouts, random spawns.
    "rl": Study((Variant("ppo", "ppo"), Variant("ppo-no-depth", "ppo", {"loss.depth_coef": 0}),
                  Variant("a3c", "a3c"), Variant("a3c-no-depth", "a3c", {"loss.depth_coef": 0})),
                 "labmaze-test-20", 2, "frames",
                 {"world.train_suite": "labmaze-test-20", "world.test_suite": "labmaze-test-20",
                  "eval.episodes": 1}),
    # Seed 001's Table 1 and Figure 4: every preset and baseline of the target task, each
    # collision mode, on trained targets, held-out targets and (shared head only) held-out
    # scenes; the random walk trains nothing: its budget is 2,048 frames of collection.
    "target": Study((Variant("target-dagger", "target-dagger"),
                      Variant("target-dagger-ignore", "target-dagger",
                              {"world.collisions": "ignore"}),
                      Variant("target-mindagger", "target-mindagger"),
                      Variant("target-mindagger-ignore", "target-mindagger",
                              {"world.collisions": "ignore"}),
                      Variant("target-a3c", "target-a3c"),
                      Variant("target-random", "target-random",
                              {"budget.minutes": 0, "budget.frames": 2048})),
                     "target-train", 5, "dataset_size",
                     extra_suites=("target-heldout-targets", "target-heldout-scenes"),
                     report="pipeline.studies.compare_target:write_target_report"),
}
DEFAULT_ALGOS = {"imitation": MAZE_IMITATION, "rl": ("ppo", "ppo-no-depth"),
                 "target": tuple(v.name for v in STUDIES["target"].variants)}
assert all(v.algo in MAZE_IMITATION + AC + TARGET for f in STUDIES.values() for v in f.variants)


def compare_options(overrides: dict) -> dict:
    """Take the comparison's own keys (``study``, ``algos``, ``seeds``, ``level``,
    ``final_layouts``) out of
    ``overrides``; what is left are training options for every run. ``family=`` is ``study=``'s
    old name (a notice; it goes in 0.3.0)."""
    if "family" in overrides:
        from pipeline.config.resolve import note_renamed

        note_renamed("family", "study")
        overrides.setdefault("study", overrides.pop("family"))
    out = {"study": overrides.pop("study", "imitation") or "imitation"}
    if algos := overrides.pop("algos", ""):
        out["algos"] = parse_list(algos, "algos")
    out["seeds"] = parse_list(overrides.pop("seeds", "0") or "0", "seeds", int)
    if "final_layouts" in overrides:
        value = str(overrides.pop("final_layouts"))
        if not value.isdigit():
            raise ConfigError(f"final_layouts={value!r}: give a count (0 = every layout)")
        out["final_layouts"] = int(value)
    if "level" in overrides:
        try:
            out["level"] = float(overrides.pop("level"))
        except ValueError:
            raise ConfigError("level must be a success rate between 0 and 1, e.g. level=0.5") \
                from None
        if not 0 < out["level"] <= 1:
            raise ConfigError(f"level={out['level']} must be in (0, 1], e.g. level=0.5")
    return out


def plan(study: str = "imitation", algos=None, seeds=(0,)) -> tuple[Study, list[Variant]]:
    """The study and the variants ``algos`` names (default: the study's usual ones)."""
    if study not in STUDIES:
        raise ConfigError(f"study={study!r} is unknown; use one of {', '.join(STUDIES)}")
    name, study = study, STUDIES[study]
    known = {v.name: v for v in study.variants}
    names = tuple(algos) if algos else DEFAULT_ALGOS[name]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(f"algos: {', '.join(unknown)} not in study {name!r}; use some of "
                          f"{', '.join(known)}")
    if not seeds:
        raise ConfigError("seeds is empty; give one or more, e.g. seeds=0,1,2")
    return study, [known[n] for n in names]


def compare(overrides: dict, study: str = "imitation", algos=None, seeds=(0,),
            level: float = 0.5, final_layouts: int = 0, family: str | None = None) -> Path:
    """Train and evaluate every (variant, seed) of ``study``; return the comparison folder.
    ``final_layouts`` > 0 drives only that many layouts of the final suite (quick checks);
    ``family=`` is ``study=``'s old name (a DeprecationWarning; it goes in 0.3.0)."""
    if family is not None:
        import warnings

        warnings.warn("compare(family=) is now compare(study=); the old name goes in 0.3.0",
                      DeprecationWarning, stacklevel=2)
        study = family
    name = study
    study, variants = plan(study, algos, seeds)
    spec = study_spec(name, study, variants)
    configs = {(v.name, s): run_config(spec, "compare", v.name, s, overrides)
               for s in seeds for v in variants}  # every option checked before any training;
    # seed by seed, so a drift of the machine's speed over the hours touches every variant
    first = next(iter(configs.values()))
    folder = Path(first.log.runs_dir) / (first.log.run_name
                                         or f"compare-{time.strftime('%Y%m%d-%H%M%S')}")
    for (variant, seed), config in configs.items():
        config.log.runs_dir, config.log.run_name = str(folder), f"{variant}-seed{seed}"
        making.check_earlier(folder / config.log.run_name, config,  # before any training
                             "give the comparison another log.run_name, or the options of the "
                             "runs already in it")
    runs = {}
    for (variant, seed), config in configs.items():
        path = folder / config.log.run_name
        suites = making.make_run(path, config, spec.evaluations, final_layouts, tag="compare")
        stop.raise_if_asked()  # a run stopped when asked: no final evaluation, no next run
        suites = {e.suite: suites[e.name] for e in spec.evaluations}
        runs[(variant, seed)] = {"path": str(path), "final": suites[study.final_suite],
                              "suites": suites}
    return write_summary(folder, study, variants, seeds, runs, level)


def study_spec(name: str, study: Study, variants) -> StudySpec:
    """The comparison as a study of one protocol, ``compare`` (the study's own options): its
    runs are made as ``make study`` makes them (:mod:`pipeline.studies.making`). Evaluations:
    the final suite (``final-eval.json``) and each extra suite (``final-eval-<suite>.json``;
    a network that cannot drive one is recorded as skipped)."""
    evaluations = (Evaluation(study.final_suite, study.final_suite, study.final_episodes,
                              filename="final-eval.json"),
                   *(Evaluation(s, s, study.final_episodes, optional=True)
                     for s in study.extra_suites))
    return StudySpec(f"compare-{name}", f"make compare STUDY={name}", "", tuple(variants),
                     (Protocol("compare", f"the {name} study's options", study.overrides),),
                     evaluations)


def write_summary(folder: Path, study: Study, variants, seeds, runs: dict,
                  level: float = 0.5) -> Path:
    """Write comparison.md, comparison.json and comparison.png from finished ``runs``
    (``{(variant, seed): {"path": run dir, "final": its final-suite metrics}}``)."""
    summaries, curves = {}, {}
    for v in variants:
        summary, curves[v.name] = stats.VariantSummary(v.name), []
        for seed in seeds:
            run = runs[(v.name, seed)]
            metrics = read_metrics(Path(run["path"]) / "metrics.csv")
            x, y = metrics.get(study.x), metrics.get("success")
            final = run["final"]
            summary.results.append(stats.SeedResult(
                seed=seed, successes=int(round(final["successes"])),
                episodes=int(final["episodes"]), states=making.last(metrics, study.x),
                to_level=stats.first_reaching(x, y, level) if x is not None else math.nan,
                updates=making.last(metrics, "learner_updates")))
            if x is not None and y is not None:
                curves[v.name].append((x, y))
        summaries[v.name] = summary
    table = comparison_table(summaries, study, level, len(seeds))
    (folder / "comparison.md").write_text(table)
    (folder / "comparison.json").write_text(json.dumps(
        {"family_x": study.x, "final_suite": study.final_suite, "level": level,
         "variants": {n: [json_metrics(asdict(r)) for r in s.results]
                      for n, s in summaries.items()}}, indent=1, allow_nan=False) + "\n")
    draw_bands(curves, folder / "comparison.png", X_LABELS[study.x],
               f"in-training success vs {X_LABELS[study.x]} (log): mean of {len(seeds)} "
               "seed(s), 95 % band", log=True)
    print(table)
    if study.report:
        module, function = study.report.split(":")
        getattr(importlib.import_module(module), function)(folder, study, variants, seeds, runs)
    return folder


def comparison_table(summaries: dict, study: Study, level: float, n_seeds: int) -> str:
    unit = "states" if study.x == "dataset_size" else "frames"
    head = (f"Final success on `{study.final_suite}` ({study.final_episodes} episode(s) per layout),"
            f" {n_seeds} seed(s) per variant: mean over seeds with its t-interval, pooled episodes"
            f" with their Wilson interval; {unit} at the end and where in-training success first"
            f" reached {level:.0%} (seeds that reached it).\n\n")
    ratio = "dagger" in summaries and unit == "states"
    lines = [f"| variant | final success (seeds) | pooled episodes | {unit} collected | "
             f"{unit} to {level:.0%} | reached |" + (" states ÷ DAgger's |" if ratio else ""),
             "|---|---:|---:|---:|---:|---:|" + ("---:|" if ratio else "")]
    for name, s in summaries.items():
        k, n, lo, hi = s.pooled()
        reached = s.reached()
        mean, low, high = s.success()  # a rate's t-interval is cut at 0 and 1
        cells = [stats.fmt_interval(mean, max(low, 0.0), min(high, 1.0), scale=100) + " %",
                 f"{k}/{n} ({100 * lo:.0f}–{100 * hi:.0f} %)" if n else "n/a",
                 stats.fmt_interval(*s.states()),
                 stats.fmt_interval(*stats.mean_interval(reached)),
                 f"{len(reached)}/{len(s.results)}"]
        if ratio and name == "dagger":
            cells.append("—")
        elif ratio:
            share = stats.ratio_interval([r.states for r in s.results],
                                         [r.states for r in summaries["dagger"].results])
            cells.append(stats.fmt_interval(*share, scale=100, digits=1) + " %")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n" + _verdict(summaries) + _slow_notice(summaries) + "\n"


def _slow_notice(summaries: dict) -> str:
    """Names the runs the host ran slower than their siblings: a budget in minutes bought them
    fewer updates, so their figures mix the method with the machine's speed."""
    slow = stats.slow_runs(summaries)
    if not slow:
        return ""
    runs = "; ".join(f"{name} seed {seed}: {updates:,.0f} learner updates, "
                     f"{100 * updates / median:.0f} % of its variant's median ({median:,.0f})"
                     for name, seed, updates, median in slow)
    return (f"\nSlow runs (below {100 * stats.SLOW_SHARE:.0f} % of their variant's median learner "
            f"updates): {runs}. Their budget bought fewer updates than their siblings' (a slow "
            "spell of the host, another process); to run one again, delete its folder and give "
            "the same command (the other runs are read back).\n")


def _verdict(summaries: dict) -> str:
    """Whether MinDagger's pooled success interval overlaps DAgger's (equal success measured)."""
    if not {"mindagger", "dagger"} <= set(summaries):
        return ""
    (_, _, alo, ahi), (_, _, blo, bhi) = summaries["mindagger"].pooled(), summaries["dagger"].pooled()
    if not all(map(math.isfinite, (alo, ahi, blo, bhi))):
        return ""
    if alo > bhi:
        return "\nMinDagger's success interval lies above DAgger's.\n"
    if ahi < blo:
        return "\nMinDagger's success interval lies below DAgger's.\n"
    return "\nMinDagger's and DAgger's success intervals overlap: no difference measured.\n"


def __getattr__(name):
    """``FAMILIES`` and ``Family`` are :data:`STUDIES` and :class:`Study` now; the old names
    still resolve, with a DeprecationWarning, until 0.3.0."""
    new = {"FAMILIES": "STUDIES", "Family": "Study"}.get(name)
    if new is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import warnings

    warnings.warn(f"pipeline.studies.compare.{name} is now {new}; the old name goes in 0.3.0",
                  DeprecationWarning, stacklevel=2)
    return globals()[new]
