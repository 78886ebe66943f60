"""A study's results page, ``<results>/<study>.md``, and its figures, written from the study's
records alone (:mod:`pipeline.studies.records`): every number on the page is read from a run's
own files, so a page can be checked against them and rewritten at any time.

Per protocol: each variant's held-out success per evaluation (pooled episodes with their Wilson
interval, and per seed), the states its dataset kept and its nodes saw, the share of DAgger's,
learner updates, minutes and CPU-minutes; whether MinDagger's interval lies above, overlaps or
lies below DAgger's and each next variant's; the curves. Then the paper's claims beside them,
the runs (date, commit, host; the slow ones named) and what is not run yet.
"""

from __future__ import annotations

import math
import os
import platform
import time
from pathlib import Path

from envs.evaluation import wilson_interval
from pipeline.reporting import seeds as stats
from pipeline.runs.files import write_atomic
from pipeline.studies import records
from pipeline.studies.loaded import DISTURBED_SHARE, load_records
from pipeline.studies.spec import StudySpec, protocol_options


def pooled(recs, evaluation: str) -> tuple[int, int, float, float]:
    k = sum(int(round(r.evals[evaluation]["successes"])) for r in recs)
    n = sum(int(r.evals[evaluation]["episodes"]) for r in recs)
    lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
    return k, n, lo, hi


def fmt_pooled(k: int, n: int, lo: float, hi: float) -> str:
    return f"{k}/{n}, {100 * k / n:.1f} % ({100 * lo:.1f}–{100 * hi:.1f} %)" if n else "n/a"


def compare_intervals(a: tuple, b: tuple) -> str:
    """'above', 'below' or 'overlaps' for pooled intervals ``a`` against ``b``."""
    (_, _, alo, ahi), (_, _, blo, bhi) = a, b
    return "above" if alo > bhi else "below" if ahi < blo else "overlaps"


def by_variant(spec: StudySpec, recs: dict, protocol: str) -> dict:
    """``{variant: [Record, ...]}`` (seed order) of one protocol; variants with none left out."""
    out = {}
    for v in spec.variants:
        mine = [recs[k] for k in sorted(recs) if k[0] == protocol and k[1] == v.name]
        if mine:
            out[v.name] = mine
    return out


def _interval(values, scale: float = 1.0, digits: int = 0, top: float = math.inf) -> str:
    """Mean and t-interval of counts, minutes or shares: cut at 0 (and at ``top``)."""
    mean, lo, hi = stats.mean_interval(values)
    return stats.fmt_interval(mean, max(lo, 0.0), min(hi, top), scale=scale, digits=digits)


def variant_table(spec: StudySpec, groups: dict) -> str:
    evals = [e.name for e in spec.evaluations]
    head = ["variant", "seeds"] + [f"{e}: pooled (95 % Wilson)" for e in evals] + [
        f"per seed ({evals[0]})", "states kept", "states seen", "kept ÷ seen",
        "states ÷ DAgger's", "learner updates", "agent runs", "train minutes",
        "CPU-minutes (all seeds)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 2 + "---:|" * (len(head) - 2)]
    dagger = [r.last("dataset_size") for r in groups.get("dagger", [])]
    for name, recs in groups.items():
        kept = [r.last("dataset_size") for r in recs]
        seen = [r.last("states_seen") for r in recs]
        share = "—" if name == "dagger" else "n/a" if not dagger else stats.fmt_interval(
            *stats.ratio_interval(kept, dagger), scale=100, digits=1) + " %"
        cells = [name, ", ".join(str(r.seed) for r in recs)]
        cells += [fmt_pooled(*pooled(recs, e)) for e in evals]
        cells += [", ".join(f"{int(round(r.evals[evals[0]]['successes']))}/"
                            f"{int(r.evals[evals[0]]['episodes'])}" for r in recs),
                  _interval(kept), _interval(seen),
                  _interval([k / s for k, s in zip(kept, seen) if s], 100, 1, 1.0) + " %",
                  share,
                  _interval([r.last("learner_updates") for r in recs]),
                  _interval([r.last("agent_runs") for r in recs]),
                  _interval([r.minutes() for r in recs], digits=1),
                  f"{sum(r.cpu_minutes() for r in recs):,.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def ordering(spec: StudySpec, groups: dict) -> str:
    """Each variant's pooled interval (first evaluation) against the next one's, in the
    study's order of variants."""
    e = spec.evaluations[0].name
    names = [v.name for v in spec.variants if v.name in groups]
    if len(names) < 2:
        return ""
    parts = [f"`{a}` {compare_intervals(pooled(groups[a], e), pooled(groups[b], e))} `{b}`"
             for a, b in zip(names, names[1:])]
    return (f"Pooled intervals on {e}, each variant against the next: " + "; ".join(parts) +
            " ('overlaps' = no difference measured).\n")


def time_to_levels(spec: StudySpec, groups: dict) -> str:
    """Minutes until the curve (kept weights scored on the first evaluation) first reached each
    level: per seed, and the mean of the seeds that reached it with its t-interval."""
    names = [n for n in spec.curve if n in groups and all(r.curve for r in groups[n])]
    if not names:
        return ""
    e = spec.evaluations[0]
    head = ["variant", "seeds"] + [f"minutes to {level:.0%} (mean of those that reached it)"
                                   for level in spec.levels] + ["per seed"]
    lines = [f"Success on {e.name} (`{e.suite}`) of the weights kept at each in-run evaluation, "
             "scored after the run; minutes to a level are those of the first kept evaluation "
             "at or above it (one every `eval.every_minutes`):\n", "| " + " | ".join(head) + " |",
             "|---|---|" + "---:|" * len(spec.levels) + "---|"]
    for name in names:
        recs, cells = groups[name], [name, ", ".join(str(r.seed) for r in groups[name])]
        firsts = {level: [first_minute(r.curve, level) for r in recs] for level in spec.levels}
        for level in spec.levels:
            reached = [m for m in firsts[level] if math.isfinite(m)]
            cells.append(f"{_interval(reached, digits=1)} "
                         f"({len(reached)}/{len(recs)} reached)")
        cells.append("; ".join(f"seed {r.seed}: " + ", ".join(
            f"{p['successes']}/{p['episodes']} at {_when(p)}" for p in r.curve["points"])
            for r in recs))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _minutes(point: dict) -> float:
    """A curve point's minutes (NaN in the reproducible mode, which keeps no clock)."""
    return math.nan if point["minutes"] is None else float(point["minutes"])


def _when(point: dict) -> str:
    """'2.5 min', or the learner update where the reproducible mode kept no clock."""
    minutes = _minutes(point)
    return f"{minutes:.1f} min" if math.isfinite(minutes) else \
        f"update {point['learner_updates']:,.0f}"


def first_minute(curve: dict, level: float) -> float:
    points = curve.get("points", [])
    return stats.first_reaching([_minutes(p) for p in points],
                                [p["successes"] / p["episodes"] for p in points], level)


def draw_figures(spec: StudySpec, groups: dict, protocol: str, folder: Path) -> list[Path]:
    from pipeline.reporting.figures import X_LABELS, draw_bands

    seeds = max(len(r) for r in groups.values())
    out = [draw_bands({n: [(r.metrics["dataset_size"], r.metrics["success"]) for r in recs
                           if "success" in r.metrics] for n, recs in groups.items()},
                      folder / f"{protocol}-states.png", X_LABELS["dataset_size"],
                      f"in-training success vs {X_LABELS['dataset_size']} (log): mean of "
                      f"{seeds} seed(s), 95 % band", log=True)]
    curves = {n: [([_minutes(p) for p in r.curve["points"]],
                   [p["successes"] / p["episodes"] for p in r.curve["points"]])
                  for r in groups[n] if r.curve] for n in spec.curve if n in groups}
    if any(math.isfinite(m) for runs in curves.values() for x, _ in runs for m in x):
        out.append(draw_bands({n: c for n, c in curves.items() if c},
                              folder / f"{protocol}-minutes.png", "wall-clock minutes of the run",
                              f"success on {spec.evaluations[0].suite} vs minutes: mean of the "
                              "seeds, 95 % band"))
    return out


def protocol_table(spec: StudySpec) -> str:
    """Each option a protocol names, with the value every protocol's runs have for it (per
    variant where they differ): what makes the protocols differ, read from the configs."""
    from pipeline.studies.making import leaves as config_leaves
    from pipeline.studies.spec import run_config

    leaves = {(p.name, v.name): config_leaves(run_config(spec, p.name, v.name, spec.seeds[0]))
              for p in spec.protocols for v in spec.variants}
    named = {}
    for p in spec.protocols:
        for v in spec.variants:
            for key in protocol_options(spec, p, v):
                named.setdefault(key, set()).add(v.name)
    rows = ["| option | " + " | ".join(f"`{p.name}`" for p in spec.protocols) + " |",
            "|---|" + "---|" * len(spec.protocols)]
    for key, names in named.items():
        cells = [_values({n: leaves[(p.name, n)][key] for n in sorted(names)})
                 for p in spec.protocols]
        if len(set(cells)) == 1:
            cells[-1] += " (the same)"
        rows.append(f"| `{key}` | " + " | ".join(cells) + " |")
    chosen = [f"- `{key}`: {why}" for p in spec.protocols for key, why in p.choices.items()]
    every = ", ".join(f"`{k}={v}`" for k, v in spec.options.items())
    return ("\n".join(rows) + "\n\n" + (f"Every run of both: {every}.\n\n" if every else "") +
            ("Where the paper leaves a value open:\n\n" + "\n".join(chosen) + "\n"
             if chosen else ""))


def _values(per_variant: dict) -> str:
    """One value when every variant has it, else 'variant: value' for each."""
    shown = {n: (f"{v:.6g}" if isinstance(v, float) else str(v)) for n, v in per_variant.items()}
    if len(set(shown.values())) == 1:
        return next(iter(shown.values()))
    return "; ".join(f"{n}: {v}" for n, v in shown.items())


def headline(spec: StudySpec, recs: dict) -> str:
    """The README's row for this study: MinDagger against DAgger under ``ours``, first
    evaluation ('' when either has no record yet)."""
    groups = by_variant(spec, recs, "ours")
    if not spec.headline or not {"mindagger", "dagger"} <= set(groups):
        return ""
    e, (m, d) = spec.evaluations[0], (groups["mindagger"], groups["dagger"])
    a, b = pooled(m, e.name), pooled(d, e.name)
    share = stats.ratio_interval([r.last("dataset_size") for r in m],
                                 [r.last("dataset_size") for r in d])[0]
    verdict = {"above": "MinDagger above", "below": "MinDagger below",
               "overlaps": "no difference measured"}[compare_intervals(a, b)]
    flagged = [f"{n} seed {s} slow" for n, s, _, _ in slow_runs(spec, recs, "ours")
               if n in ("mindagger", "dagger")]
    flagged += [f"{r.variant} seed {r.seed} disturbed" for r in m + d if r.disturbed()]
    return (f"our protocol, {len(m)} and {len(d)} seed(s): `mindagger` {fmt_pooled(*a)} on "
            f"`{e.suite}` with {100 * share:.1f} % of DAgger's states, `dagger` "
            f"{fmt_pooled(*b)}: {verdict}"
            + (f" (among them {', '.join(flagged)}: see the page)" if flagged else ""))


def slow_runs(spec: StudySpec, recs: dict, protocol: str) -> list:
    """(variant, seed, updates, median) of each of ``protocol``'s runs that ended below 70 %
    of its variant's median learner updates (:func:`pipeline.reporting.seeds.slow_runs`)."""
    summaries = {name: stats.VariantSummary(name, [stats.SeedResult(
        r.seed, 0, 0, updates=r.last("learner_updates")) for r in group])
        for name, group in by_variant(spec, recs, protocol).items()}
    return stats.slow_runs(summaries)


def claims_table(spec: StudySpec, recs: dict) -> str:
    """Each claim of the paper, with what each protocol measured for the variant it names."""
    e = spec.evaluations[0].name
    lines = ["| the paper says | where | " + " | ".join(f"`{p.name}` measured"
                                                     for p in spec.protocols) + " |",
             "|---|---|" + "---|" * len(spec.protocols)]
    for c in spec.paper:
        cells = [c.text, c.where]
        for p in spec.protocols:
            groups = by_variant(spec, recs, p.name)
            cells.append("; ".join(_measured(v, groups[v], e) for v in c.variants
                                   if v in groups) or "—")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def differences(spec: StudySpec) -> str:
    """The study's list of what in our worlds differs from the paper's ('' if none)."""
    if not spec.differences:
        return ""
    return ("What in our worlds differs from the paper's, and could explain a result that "
            "contradicts it:\n\n" + "\n".join(f"- {d}" for d in spec.differences) + "\n")


def _measured(variant: str, group: list, evaluation: str) -> str:
    states = _interval([r.last("dataset_size") for r in group])
    seen = _interval([r.last("states_seen") for r in group])
    return f"`{variant}` {fmt_pooled(*pooled(group, evaluation))}, {states} states kept of {seen} seen"


def runs_table(spec: StudySpec, recs: dict) -> str:
    lines = ["| run | trained | commit | host | learner updates | train minutes | CPU-minutes | "
             "other processes' CPU-minutes while it trained | CPU | learner's step, updates/s |",
             "|---|---|---|---|---:|---:|---:|---:|---|---:|"]
    for key in sorted(recs):
        r = recs[key]
        started = next((p["started"] for p in r.host.get("parts", []) if p["what"] == "train"),
                       "?")
        other = r.other_cpu_minutes()
        lines.append(f"| {r.protocol}/{r.variant}-seed{r.seed} | {started} | "
                     f"{r.host.get('commit', '?')} | {r.host.get('host', '?')} | "
                     f"{r.last('learner_updates'):,.0f} | {r.minutes():.1f} | "
                     f"{r.cpu_minutes():.1f} | "
                     f"{f'{other:.1f}' if math.isfinite(other) else 'not measured'} | "
                     f"{r.cpus()} | {r.speed()} |")
    return "\n".join(lines) + "\n"


def slow_notice(spec: StudySpec, recs: dict) -> str:
    out = []
    for p in spec.protocols:
        out += [f"{p.name}/{n} seed {s}: {u:,.0f} learner updates, {100 * u / m:.0f} % of its "
                f"variant's median" for n, s, u, m in slow_runs(spec, recs, p.name)]
    text = ("No run ended below 70 % of its variant's median learner updates (none is named "
            "slow).\n") if not out else (
        "Slow runs (the host gave them fewer learner updates than their siblings: delete the "
        "record and the run and give the command again to redo one): " + "; ".join(out) + ".\n")
    cpus = sorted({r.cpus() for r in recs.values()} - {"not recorded"})
    if len(cpus) > 1:
        text += (f"\nThese runs trained on {len(cpus)} kinds of CPU ({'; '.join(cpus)}): a "
                 "minute budget buys a different number of learner updates on each, so "
                 "compare runs of one CPU (the table above names each run's).\n")
    disturbed = [f"{r.protocol}/{r.variant}-seed{r.seed} ({r.other_cpu_minutes():.1f} "
                 f"CPU-minutes)" for _, r in sorted(recs.items()) if r.disturbed()]
    if disturbed:
        text += (f"\nDisturbed runs (other processes took more than "
                 f"{100 * DISTURBED_SHARE:.0f} % of the host's CPU while they trained): "
                 + "; ".join(disturbed) + ".\n")
    return text


def missing(spec: StudySpec, recs: dict) -> str:
    todo = [f"{p.name}/{v.name}-seed{s}" for s in spec.seeds for p in spec.protocols
            for v in spec.variants if (p.name, v.name, s) not in recs]
    return ("Not run yet: " + ", ".join(todo) + ".\n") if todo else "Every run is recorded.\n"


def _caption(spec: StudySpec) -> str:
    """What the figures show; the minutes curve only where the study scores kept weights."""
    minutes = "; success against minutes from the kept weights" if spec.curve else ""
    return ("In-training success (the in-run evaluations on `course-test`'s courses) against "
            f"the states in the dataset{minutes}.\n")


def write_page(spec: StudySpec, results: Path, command: str = "") -> Path:
    """Write ``<results>/<spec.name>.md`` and its figures from the study's records."""
    results = Path(results)
    recs = load_records(spec, results)
    folder = results / spec.name
    line = headline(spec, recs)
    parts = [f"# {spec.title}\n",
             f"Written by `{command or 'make study NAME=' + spec.name}` on "
             f"{time.strftime('%Y-%m-%d %H:%M %Z')}, commit {records.commit() or '?'}, host "
             f"{platform.node()} ({os.cpu_count()} cores), from the records in "
             f"[{spec.name}/]({spec.name}/) (each run's config.json, metrics.csv, final "
             "evaluations, episodes, curve and host.json). Success counts are pooled episodes "
             "with their 95 % Wilson interval; other figures are the mean over seeds with the "
             "95 % t-interval of the mean. Minutes are wall-clock; CPU-minutes are the host's "
             "busy CPU time while a run trained, was evaluated"
             f"{' and its curve scored' if spec.curve else ''}.\n",
             (f"**Headline:** {line}\n" if line else ""),
             "## The protocols\n", protocol_table(spec)]
    for p in spec.protocols:
        groups = by_variant(spec, recs, p.name)
        parts.append(f"## Protocol `{p.name}`: {p.summary}\n")
        if not groups:
            parts.append("No run recorded yet.\n")
            continue
        parts += [variant_table(spec, groups), ordering(spec, groups),
                  time_to_levels(spec, groups)]
        figures = draw_figures(spec, groups, p.name, folder)
        parts += [f"![{f.stem}]({spec.name}/{f.name})\n" for f in figures]
        if figures:
            parts.append(_caption(spec))
    parts += ["## What the paper says beside it\n", claims_table(spec, recs),
              differences(spec),
              "## The runs\n", runs_table(spec, recs), slow_notice(spec, recs),
              missing(spec, recs)]
    page = results / f"{spec.name}.md"
    results.mkdir(parents=True, exist_ok=True)
    write_atomic(page, "\n".join(x for x in parts if x).encode())
    return page
