"""The records of a study read back (:class:`Record`, :func:`load_records`): each finished run's
config, metrics, final evaluations, curve and ``host.json``, and what they tell of the run —
its minutes, CPU-minutes, the CPU it trained on, whether other processes disturbed it."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.runs.files import read_metrics
from pipeline.studies import records
from pipeline.studies.spec import StudySpec


#: A run is named disturbed when other processes took more than this share of the host's CPU
#: while it trained (a test suite beside it, say): a budget in minutes then buys it less.
DISTURBED_SHARE = 0.05


@dataclass
class Record:
    """What one finished (protocol, variant, seed) left: its files, read."""

    protocol: str
    variant: str
    seed: int
    path: Path
    metrics: dict
    evals: dict
    host: dict
    curve: dict = field(default_factory=dict)

    def last(self, column: str) -> float:
        from pipeline.studies.making import last

        return last(self.metrics, column)

    def minutes(self, what: str = "train") -> float:
        return sum(p["wall_minutes"] for p in self.host.get("parts", []) if p["what"] == what)

    def cpu_minutes(self) -> float:
        return sum(p["cpu_minutes"] for p in self.host.get("parts", []))

    def other_cpu_minutes(self, what: str = "train") -> float:
        """CPU minutes other processes took of the host during ``what``; NaN where the record
        predates the measure of the run's own (``own_cpu_minutes``)."""
        parts = [p for p in self.host.get("parts", []) if p["what"] == what]
        if not parts or any("own_cpu_minutes" not in p for p in parts):
            return math.nan
        return max(0.0, sum(p["cpu_minutes"] - p["own_cpu_minutes"] for p in parts))

    def cpus(self, what: str = "train") -> str:
        """The CPU model(s) ``what`` ran on ('not recorded' for records made before
        ``host.json`` kept it)."""
        names = sorted({p.get("cpu", "not recorded") for p in self.host.get("parts", [])
                        if p["what"] == what})
        return " + ".join(names) or "not recorded"

    def speed(self) -> str:
        """The host's speed measured before it trained (:mod:`pipeline.studies.speed`), per
        training part ('not recorded' for records made before it was)."""
        from pipeline.studies.speed import KEY

        found = [f"{p[KEY]:.1f}" for p in self.host.get("parts", [])
                 if p["what"] == "train" and p.get(KEY)]
        return " + ".join(found) or "not recorded"

    def disturbed(self) -> bool:
        """Other processes took more than :data:`DISTURBED_SHARE` of the host's cores while
        the run trained (not known for records without ``own_cpu_minutes``: False)."""
        host = self.minutes() * (self.host.get("cores") or 1)
        return host > 0 and self.other_cpu_minutes() > DISTURBED_SHARE * host


def load_records(spec: StudySpec, results: Path) -> dict:
    """``{(protocol, variant, seed): Record}`` of every complete record of the study."""
    out = {}
    for p in spec.protocols:
        for v in spec.variants:
            for path in sorted((Path(results) / spec.name / p.name).glob(f"{v.name}-seed*")):
                seed = path.name.rpartition("-seed")[2]
                if not seed.isdigit() or not records.is_complete(path, spec.record_files(v.name)):
                    continue
                curve = path / "curve.json"
                out[(p.name, v.name, int(seed))] = Record(
                    p.name, v.name, int(seed), path, read_metrics(path / "metrics.csv"),
                    {e.name: json.loads((path / e.file).read_text()) for e in spec.evaluations},
                    records.read_host(path),
                    json.loads(curve.read_text()) if curve.exists() else {})
    return out
