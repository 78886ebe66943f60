"""Buzz wires: seeded sine / multisine curves in the plane, their geometry and frozen suites.

A wire is ``y = sum_i a_i sin(2 pi f_i x + phi_i)`` for ``x`` in ``[0, LENGTH]`` (metres),
rotated by ``rotation`` about the origin (seed 002's sine wires with random amplitude,
frequency, phase and global orientation; multisine = 10 components). :class:`Wire` holds the
parameters, :class:`Curve` the dense polyline with arc lengths (projection, tangents).

Suite files (``envs/suites/wire-*.txt``): one wire per line,
``<name> seed=<s> rotation=<r> amps=<a,..> freqs=<f,..> phases=<p,..>``; the training file
``wire-train.txt`` instead holds ``key: value`` lines (kind, seed range) of the distribution
each training episode draws from. ``python -m envs.buzzwire.wires`` rewrites the evaluation files.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SUITE_DIR = Path(__file__).resolve().parent.parent / "suites"
LENGTH = 1.0                 # metres of wire along its local x axis
MAX_CURVATURE = 5.0          # 1/m: the loop (5 degree turns per 1 cm step) follows this easily
SINE = {"amp": (0.02, 0.12), "freq": (0.5, 2.0)}
MULTISINE = {"amp": (0.0, 0.03), "freq": (0.3, 3.0), "components": 10}
#: Seeds of the training distribution and of the evaluation suites never overlap.
TRAIN_SEEDS = (0, 999_999)
EVAL_SEEDS = {"wire-sine-50": ("sine", 2_000_000), "wire-multisine-50": ("multisine", 3_000_000)}
SUITES = ("wire-train", *EVAL_SEEDS)


@dataclass(frozen=True)
class Wire:
    """One wire: the sine components and the global rotation (radians)."""

    name: str
    seed: int
    rotation: float
    amps: tuple
    freqs: tuple
    phases: tuple

    def curve(self, spacing: float = 0.002) -> "Curve":
        """The dense polyline of this wire in world coordinates."""
        x = np.linspace(0.0, LENGTH, int(round(LENGTH / spacing)) + 1)
        y = sum(a * np.sin(2 * math.pi * f * x + p)
                for a, f, p in zip(self.amps, self.freqs, self.phases))
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        return Curve(np.column_stack([c * x - s * y, s * x + c * y]))

    def max_curvature(self) -> float:
        """An upper bound of the curvature: ``sum a_i (2 pi f_i)^2``."""
        return float(sum(a * (2 * math.pi * f) ** 2 for a, f in zip(self.amps, self.freqs)))

    def to_line(self) -> str:
        nums = lambda values: ",".join(f"{v:.6f}" for v in values)
        return (f"{self.name} seed={self.seed} rotation={self.rotation:.6f} amps={nums(self.amps)}"
                f" freqs={nums(self.freqs)} phases={nums(self.phases)}")


class Curve:
    """A polyline (N, 2) with cumulative arc length ``s``; queries by arc length."""

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, dtype=np.float64)
        seg = np.diff(self.points, axis=0)
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.s = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length = float(self.s[-1])
        self.tangents = seg / self.seg_len[:, None]

    def point(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length)
        return np.array([np.interp(s, self.s, self.points[:, 0]),
                         np.interp(s, self.s, self.points[:, 1])])

    def angle(self, s: float) -> float:
        """Direction of the wire (radians) at arc length ``s``."""
        i = int(np.clip(np.searchsorted(self.s, s) - 1, 0, len(self.tangents) - 1))
        return math.atan2(self.tangents[i, 1], self.tangents[i, 0])

    def project(self, xy, near: float | None = None, window: float = 0.1) -> float:
        """Arc length of the point of the wire nearest ``xy``; with ``near``, only within
        ``window`` metres of arc length around it (so a wire that turns back stays unambiguous)."""
        lo, hi = 0, len(self.seg_len)
        if near is not None:
            lo = max(0, int(np.searchsorted(self.s, near - window)) - 1)
            hi = min(len(self.seg_len), int(np.searchsorted(self.s, near + window)) + 1)
        a, d = self.points[lo:hi], self.tangents[lo:hi]
        t = np.clip(np.einsum("ij,ij->i", np.asarray(xy) - a, d), 0.0, self.seg_len[lo:hi])
        dist = np.hypot(*(a + d * t[:, None] - np.asarray(xy)).T)
        k = int(np.argmin(dist))
        return float(self.s[lo + k] + t[k])

    def resample(self, spacing: float) -> np.ndarray:
        """Points every ``spacing`` metres of arc length, the last one at the end."""
        count = max(1, int(math.ceil(self.length / spacing)))
        s = np.minimum(np.arange(count + 1) * spacing, self.length)
        return np.column_stack([np.interp(s, self.s, self.points[:, 0]),
                                np.interp(s, self.s, self.points[:, 1])])


def draw(kind: str, seed: int, name: str = "") -> Wire:
    """A random wire of ``kind`` ('sine' or 'multisine') from ``seed``, within the loop's reach
    (curvature bound :data:`MAX_CURVATURE`; amplitudes are scaled down to meet it)."""
    if kind not in ("sine", "multisine"):
        raise ValueError(f"wire kind={kind!r} is unknown; use 'sine' or 'multisine'")
    rng = np.random.default_rng(seed)
    spec = SINE if kind == "sine" else MULTISINE
    n = 1 if kind == "sine" else spec["components"]
    amps = rng.uniform(*spec["amp"], n)
    freqs = rng.uniform(*spec["freq"], n)
    phases = rng.uniform(0.0, 2 * math.pi, n)
    rotation = float(rng.uniform(-math.pi, math.pi))
    bound = float(sum(amps * (2 * math.pi * freqs) ** 2))
    if bound > MAX_CURVATURE:
        amps = amps * (MAX_CURVATURE / bound)
    r6 = lambda v: tuple(round(float(x), 6) for x in v)
    return Wire(name or f"{kind}-{seed}", int(seed), round(rotation, 6), r6(amps), r6(freqs),
                r6(phases))


def parse_wire(line: str, source: str = "<suite>") -> Wire:
    """One suite line (see the module docstring) as a :class:`Wire`."""
    name, *pairs = line.split()
    try:
        kv = dict(pair.split("=", 1) for pair in pairs)
        nums = lambda key: tuple(float(v) for v in kv[key].split(","))
        wire = Wire(name, int(kv["seed"]), float(kv["rotation"]), nums("amps"), nums("freqs"),
                    nums("phases"))
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{source}: bad wire line {line!r} ({exc}); write '<name> seed=<int> "
                         "rotation=<rad> amps=<a,..> freqs=<f,..> phases=<p,..>'") from None
    if not len(wire.amps) == len(wire.freqs) == len(wire.phases):
        raise ValueError(f"{source}: wire {name!r} needs as many amps as freqs and phases")
    return wire


def load_wires(name: str) -> list[Wire]:
    """The wires of an evaluation suite (name or path of a ``wire-*.txt`` file)."""
    path = Path(name) if name.endswith(".txt") else SUITE_DIR / f"{name}.txt"
    if not path.exists() or name == "wire-train":
        raise ValueError(f"wire suite {name!r} is unknown; use one of {', '.join(EVAL_SEEDS)} "
                         "or the path of a wire suite file")
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return [parse_wire(ln, str(path)) for ln in lines]


def load_distribution(name: str = "wire-train") -> dict:
    """The training distribution file: ``{'kind': str, 'seeds': (lo, hi)}``."""
    path = Path(name) if name.endswith(".txt") else SUITE_DIR / f"{name}.txt"
    kv = {}
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, _, value = line.partition(":")
            kv[key.strip()] = value.strip()
    try:
        lo, hi = (int(v) for v in kv["seeds"].split())
        return {"kind": kv["kind"], "seeds": (lo, hi)}
    except (KeyError, ValueError):
        raise ValueError(f"{path}: needs 'kind: sine|multisine' and 'seeds: <lo> <hi>' lines")


def freeze() -> None:
    """Write the evaluation suites (50 wires each) from :data:`EVAL_SEEDS`."""
    for suite, (kind, base) in EVAL_SEEDS.items():
        wires = [draw(kind, base + i, name=f"{suite}/{i:03d}") for i in range(50)]
        header = (f"# suite {suite}: 50 {kind} wires, frozen by `python -m envs.buzzwire.wires`.\n"
                  "# Format: see envs/buzzwire/wires.py (y = sum a sin(2 pi f x + p), x in [0, 1] m,"
                  " then rotated).\n")
        (SUITE_DIR / f"{suite}.txt").write_text(header + "\n".join(w.to_line() for w in wires)
                                                + "\n")
        print(f"wrote {suite}: {len(wires)} wires")


if __name__ == "__main__":
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    freeze()
