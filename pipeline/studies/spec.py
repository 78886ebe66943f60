"""What a study is, as data: variants, protocols, seeds, budget, evaluations and the paper's
figures to print beside ours (``make study NAME=...``, :mod:`pipeline.studies.runner`).

A **protocol** is a named set of options applied to every variant alike (``options``) with
the per-algorithm options that make the same setting mean the same thing for each algorithm
(``per_algo``: DAgger's mixture written in its own schedule's options, say). A study's run of
(protocol, variant, seed) is the variant's preset, then the study's ``options``, then the
protocol's, then the options given on the command line, then the variant's own (what makes
the variant itself wins: ``minutes=30`` does not give the random walk a training budget); an
option of a protocol that does not apply to an algorithm is left out for it (a protocol names
options of every algorithm it covers).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.config.errors import ConfigError
from pipeline.config.options import options as option_table
from pipeline.config.resolve import make_config


@dataclass(frozen=True)
class Variant:
    """One line of a study or comparison: an algorithm and the options that make it this
    variant."""

    name: str
    algo: str
    overrides: dict = field(default_factory=dict)


def parse_list(text: str, what: str, convert=str) -> tuple:
    """``"a,b"`` -> ``("a", "b")`` (``convert`` each); a clear error for a bad or empty list."""
    items = [item.strip() for item in str(text).split(",") if item.strip()]
    try:
        values = tuple(convert(item) for item in items)
    except ValueError:
        raise ConfigError(f"{what}={text!r}: give a comma-separated list, e.g. "
                          f"{what}={'0,1,2' if convert is int else 'mindagger,dagger'}") from None
    if not values or len(set(values)) != len(values):
        raise ConfigError(f"{what}={text!r}: give one or more distinct values, comma-separated")
    return values


@dataclass(frozen=True)
class Protocol:
    name: str
    summary: str
    options: dict = field(default_factory=dict)
    per_algo: dict = field(default_factory=dict)
    """``{algo: {option: value}}``: what this protocol means for one algorithm."""
    choices: dict = field(default_factory=dict)
    """``{option: why}``: values the paper leaves open and this protocol chose (printed)."""


@dataclass(frozen=True)
class Evaluation:
    """A held-out evaluation every run of the study gets after training."""

    name: str
    """Its column in the page, e.g. 'held-out textures'."""
    suite: str
    episodes: int = 1
    options: dict = field(default_factory=dict)
    """Evaluation options (``pipeline.config.reopening.EVAL_OVERRIDES``), e.g. the textures."""
    optional: bool = False
    """A run whose network cannot drive this suite (a per-scene head on strange scenes) is
    recorded as ``{"skipped": why}`` instead of stopping the study."""
    filename: str = ""
    """The run's file of its metrics; '' = ``final-eval-<name>.json``."""

    @property
    def file(self) -> str:
        """The run's file of this evaluation's metrics."""
        return self.filename or f"final-eval-{self.name.replace(' ', '-')}.json"


@dataclass(frozen=True)
class PaperClaim:
    """One figure or sentence of the paper, with where it says it."""

    text: str
    where: str
    variants: tuple = ()
    """The variants the claim is about (none: the study as a whole)."""


@dataclass(frozen=True)
class StudySpec:
    name: str
    title: str
    seed_system: str
    """'000'... : the seed paper the study reproduces."""
    variants: tuple
    protocols: tuple
    evaluations: tuple
    seeds: tuple = (0, 1, 2)
    options: dict = field(default_factory=dict)
    """Options every run of the study gets, under every protocol."""
    curve: tuple = ()
    """Variants whose kept in-run weights are scored on the first evaluation (success against
    wall-clock minutes, times to ``levels``)."""
    levels: tuple = (0.8, 0.9)
    paper: tuple = ()
    """:class:`PaperClaim` s printed beside our figures."""
    headline: str = ""
    """The README row's seed system label; '' = the study has no README row."""
    differences: tuple = ()
    """What in our worlds differs from the paper's and could explain a difference in the
    results (printed under the paper's claims)."""
    unrecorded_speed: float = 0.0
    """The least host speed (:mod:`pipeline.studies.speed`) of the study's records made before
    speeds were recorded: while a protocol has only such records, a host more than the
    tolerance below it is refused (0: any host sets the protocol's figure)."""

    def record_files(self, variant: str) -> list[str]:
        """The files a finished record of ``variant`` holds besides its config."""
        files = ["metrics.csv", "host.json"] + [e.file for e in self.evaluations]
        return files + (["curve.json"] if variant in self.curve else [])

    def protocol(self, name: str) -> Protocol:
        return _named(self.protocols, name, "protocol", self.name)

    def variant(self, name: str) -> Variant:
        return _named(self.variants, name, "variant", self.name)


def _named(items, name: str, what: str, study: str):
    for item in items:
        if item.name == name:
            return item
    raise ConfigError(f"{what} {name!r} is not in study {study!r}; use one of "
                      f"{', '.join(i.name for i in items)}")


def applies(key: str, algo: str) -> bool:
    """Whether option ``key`` (a full ``group.leaf`` key) is one of ``algo``'s."""
    return algo in option_table()[key][2]


def protocol_options(spec: StudySpec, protocol: Protocol, variant: Variant) -> dict:
    """The options ``protocol`` gives ``variant``: those of its ``options`` and ``per_algo``
    that apply to the variant's algorithm (full ``group.leaf`` keys)."""
    table = option_table()
    out = {}
    for key, value in {**protocol.options, **protocol.per_algo.get(variant.algo, {})}.items():
        if key not in table:
            raise ConfigError(f"study {spec.name!r}, protocol {protocol.name!r}: {key!r} is not "
                              "an option key; write the full group.leaf key")
        if applies(key, variant.algo):
            out[key] = value
    return out


def run_options(spec: StudySpec, protocol: Protocol, variant: Variant, seed: int,
                extra: dict | None = None) -> dict:
    """Every option of one run, in the order they apply (see the module's docstring)."""
    return {**spec.options, **protocol_options(spec, protocol, variant), **(extra or {}),
            **variant.overrides, "seed": seed}


def run_config(spec: StudySpec, protocol: str, variant: str, seed: int,
               extra: dict | None = None):
    """The checked config of one run of the study."""
    p, v = spec.protocol(protocol), spec.variant(variant)
    return make_config(v.algo, run_options(spec, p, v, seed, extra))
