"""``make study NAME=...``: train what a study lacks, evaluate it, keep its records, write its
page.

For each (protocol, variant, seed) asked for, in seed order (a drift of the host's speed over
the hours then touches every variant alike):

1. a finished **record** (``<results>/<study>/<protocol>/<variant>-seed<k>/``, made with the
   same options: checked before anything trains) is read back — nothing trains;
2. else the **run** in ``<runs>/<study>/<protocol>/<variant>-seed<k>/`` is trained (or resumed
   where it was cut off), driven on each of the study's evaluations, its kept in-run weights
   scored for the curve variants, and its record written;

Each run records the host's speed measured before it trains; a minute-budgeted slot on a host
far from the speed of its protocol's records is refused before anything trains
(:mod:`pipeline.studies.speed`).

Then the page ``<results>/<study>.md`` and its figures are written from every record of the
study (:mod:`pipeline.studies.page`), whatever this call ran. Ctrl-C or SIGTERM stops the
current run (it resumes next time) and writes the page of what is done.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from pipeline.config.errors import ConfigError
from pipeline.runs import stop
from pipeline.studies import making, records
from pipeline.studies.spec import StudySpec, parse_list, run_config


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
    ``runs``, ``layouts``, ``host_check``, ``curve``) out of ``overrides``; what is left are training options for every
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
    for key, meaning in (("host_check", "refuse a host far from the records' speed for a "
                                        "minute budget"),
                         ("curve", "score the curve variants' kept weights: the success-vs-"
                                   "minutes curve")):
        if key in overrides:
            value = str(overrides.pop(key)).lower()
            if value not in ("true", "false"):
                raise ConfigError(f"{key}={value!r}: give true ({meaning}) or false")
            out[key] = value == "true"
    if "layouts" in overrides:
        value = str(overrides.pop("layouts"))
        if not value.isdigit():
            raise ConfigError(f"layouts={value!r}: give a count of each evaluation's first "
                              "layouts (0 = all of them)")
        out["layouts"] = int(value)
    return out


_FIX = ("delete that folder to make it again with these options, or give the options it was "
        "made with")


def run_study(spec: StudySpec, protocols=None, variants=None, seeds=None, extra=None,
              results: Path = Path("docs/results"), runs: Path = Path("runs/studies"),
              layouts: int = 0, command: str = "", readme: Path | None = None,
              host_check: bool = True, curve: bool = True) -> Path:
    """Train, evaluate and record what ``spec`` lacks among the (protocol, variant, seed)
    asked for (default: all), then write its page (and, with ``readme``, the study's row of
    that README's results table); returns the page's path. ``curve=False``: no variant scores
    its kept weights (its records hold no ``curve.json``, the page no minutes curve), for a
    set of records where minutes are not the question (a slower host's)."""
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
                    making.check_earlier(where, config, _FIX)
                todo.append((s, config))
    check_curve(spec, Path(results), curve)
    if not curve:
        spec = dataclasses.replace(spec, curve=())
    if host_check:
        check_host(spec, todo, Path(results))
    if not curve:  # once everything is checked
        mark_no_curve(spec, Path(results))
    try:
        for s, config in todo:
            run_slot(spec, s, config, layouts)
            stop.raise_if_asked()
    finally:
        page = write_page(spec, Path(results), command=command)
        if readme is not None and spec.headline:
            update_readme(readme, spec.headline, page)
    return page


def check_host(spec: StudySpec, todo, results: Path) -> None:
    """Refuse a host far from the speed of a protocol's records (:mod:`pipeline.studies.speed`,
    measured once) for the minute-budgeted slots of ``todo`` that are to train."""
    from pipeline.studies import speed as host

    protocols = sorted({s.protocol for s, config in todo if config.budget.minutes > 0
                        and not records.is_complete(s.record, spec.record_files(s.variant))
                        and making.needs_training(s.run, spec.evaluations)})
    if not protocols:
        return
    value = host.host_speed()
    print(f"study: this host runs the learner's step at {value:.1f} updates/s", flush=True)
    for protocol in protocols:
        folder = results / spec.name / protocol
        hosts = [records.read_host(r) for r in sorted(folder.glob("*")) if r.is_dir()]
        floor = spec.unrecorded_speed if host.unrecorded(hosts) else 0.0
        host.check_speed(value, host.recorded_speeds(hosts), f"{spec.name}'s {protocol}", floor)


#: The file that marks a study's records as made with ``curve=false``.
NO_CURVE = "no-curve"


def check_curve(spec: StudySpec, results: Path, curve: bool) -> None:
    """Check ``curve`` against the study's records in ``results``: records made without a
    curve are complete without it, so every later call there must say ``curve=false`` (else
    it would train them again), and records with curves take no call without one."""
    folder = results / spec.name
    if curve and (folder / NO_CURVE).exists():
        raise ConfigError(f"the records in {folder} were made with curve=false (no minutes "
                          "curve): give curve=false, or another results=DIR for records with "
                          "curves")
    if not curve and next(folder.glob("*/*/curve.json"), None) is not None:
        raise ConfigError(f"the records in {folder} hold minutes curves: drop curve=false, "
                          "or give another results=DIR for records without them")


def mark_no_curve(spec: StudySpec, results: Path) -> None:
    """Mark the study's records in ``results`` as made with ``curve=false``."""
    folder = results / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / NO_CURVE).write_text("made with curve=false: no variant's kept weights are "
                                   "scored (pipeline/studies/runner.py)\n")


def run_slot(spec: StudySpec, s: Slot, config, layouts: int = 0) -> None:
    """Make the record of one slot, reusing whatever an earlier call left."""
    if records.is_complete(s.record, spec.record_files(s.variant)):
        print(f"study: {s.label} is done already ({s.record}), reused", flush=True)
        return
    if not making.make_run(s.run, config, spec.evaluations, layouts):
        return  # stopped when asked: it resumes next time
    if s.variant in spec.curve:
        making.score_curve(s.run, spec.evaluations[0], layouts)
    records.keep(s.run, s.record)
    print(f"study: {s.label} recorded in {s.record}", flush=True)


def main_study(name: str, overrides: dict, command: str = "") -> Path:
    """The CLI's ``study NAME key=value ...``."""
    from pipeline.studies.catalogue import study_spec

    spec = study_spec(name)
    options = study_options(overrides)
    readme = Path("README.md")  # the repository's, when the page goes to its docs/results
    if "results" not in options and readme.exists():
        options["readme"] = readme
    return run_study(spec, extra=overrides, command=command, **options)
