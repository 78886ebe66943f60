"""The evaluation protocol every driver shares: which episodes (layout, episode ``k``, seed) in
which order, what one episode measured (:class:`Episode`), the success count's Wilson 95 %
interval and the summary (:func:`summarise`).

Two drivers run it: the TorchRL one of the training runs (:mod:`pipeline.eval.session`: ``pipeline
eval``, the in-training evaluator, a study's final evaluation) and the Gymnasium one any policy
can be scored with (:func:`envs.outside.evaluate`: a callable, a Stable-Baselines3 model, an
``imitation`` policy, a loaded run). Episode ``k`` of layout ``i`` is seeded
``seed + i + k * len(suite)`` (:func:`episode_plan`), so a layout's episode does not depend on
which other layouts are evaluated; its success is the env's ``success`` at the episode's last
step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate ``successes / n`` (95 % for z = 1.96);
    exactly 0 at 0 successes and exactly 1 at ``n``."""
    if int(n) < 1:
        raise ValueError(f"n={n} must be at least 1 (the number of episodes)")
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} must be in [0, n={n}]")
    p, z2 = successes / n, z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def episode_plan(suite_size: int, layouts=None, episodes: int = 1,
                 seed: int = 0) -> list[tuple[int, int, int]]:
    """``(layout index, k, episode seed)`` of every evaluation episode, in driving order: for
    each ``k`` in ``0..episodes-1``, every layout of ``layouts`` (default: the whole suite, in
    order); the seed is ``seed + index + k * suite_size``. Raises ``ValueError`` for a layout
    outside the suite or fewer than one episode."""
    if int(episodes) < 1:
        raise ValueError(f"episodes={episodes} must be at least 1 (episodes per layout)")
    indices = list(range(suite_size)) if layouts is None else [int(i) for i in layouts]
    if not indices:
        raise ValueError("layouts is empty; pass None to evaluate every layout")
    bad = [i for i in indices if not 0 <= i < suite_size]
    if bad:
        raise ValueError(f"layouts {bad} are out of range: the evaluation suite has {suite_size} "
                         f"layouts (0..{suite_size - 1})")
    return [(i, k, int(seed) + i + k * suite_size) for k in range(int(episodes)) for i in indices]


#: Keys of a summary (:func:`summarise`; the result of every evaluation) (all floats).
METRICS = ("success", "distance", "accuracy", "episode_length", "spl", "death_rate", "episodes",
           "return", "return_std", "successes", "success_lo", "success_hi", "collision_rate",
           "path_ratio", "success_length")
@dataclass
class Episode:
    """What one evaluation episode measured (a maze's, or a buzz wire's: ``death`` is a hit,
    distances are arc length to the finish point): geodesic metres to the goal at the start (SPL's
    shortest path length l) and at the end, metres travelled (the sum of the position changes
    per control step: SPL's p), steps where the executed action equals pi_t's label
    ``expert_action``, the return (undiscounted sum of the env's rewards) and whether the agent
    touched a wall (``collision``; False where the env reports none)."""

    success: bool = False
    death: bool = False
    steps: int = 0
    start_distance: float = 0.0
    final_distance: float = 0.0
    path_length: float = 0.0
    agreements: int = 0
    reward_sum: float = 0.0
    collision: bool = False

    @property
    def path_ratio(self) -> float:
        """Metres travelled per metre of the shortest path (1 = the shortest path)."""
        return self.path_length / self.start_distance if self.start_distance > 0 else 1.0

    @property
    def spl(self) -> float:
        longest = max(self.path_length, self.start_distance)
        return float(self.success) * (self.start_distance / longest if longest > 0 else 1.0)


def json_metrics(metrics: dict) -> dict:
    """``metrics`` for strict JSON: a NaN or infinite value (``path_ratio`` with no success)
    becomes ``null``, which every JSON reader takes (Python's ``NaN`` is not JSON)."""
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v
            for k, v in metrics.items()}


def episode_record(episode: Episode, layout: int, name: str, k: int, seed: int,
                   textures: tuple[str, str] = ("", "")) -> dict:
    """One episode as a flat row (``pipeline eval episodes_csv=``): the layout's index in the
    suite and its name, the episode ``k`` on that layout and its seed, the names of its
    ``wall_texture`` and ``floor_texture`` (empty outside the mazes), the :class:`Episode`
    fields (``return`` for ``reward_sum``), ``spl``, ``path_ratio`` and the ``outcome``:
    ``success``, ``death`` or ``timeout`` (neither: the time limit or the step cap)."""
    row = {"layout": layout, "layout_name": name, "episode": k, "seed": seed,
           "wall_texture": textures[0], "floor_texture": textures[1],
           "outcome": "success" if episode.success else "death" if episode.death else "timeout"}
    row.update({f.name: getattr(episode, f.name) for f in fields(Episode)})
    row["return"] = row.pop("reward_sum")
    row.update(spl=episode.spl, path_ratio=episode.path_ratio)
    return {key: int(v) if isinstance(v, bool) else v for key, v in row.items()}


def summarise(episodes: list[Episode]) -> dict:
    """:data:`METRICS` over ``episodes`` (floats; accuracy pools all decisions), the return's
    mean and standard deviation, the success count with its Wilson 95 % interval, the share of
    episodes with a wall contact, and over the successful episodes the mean steps
    (``success_length``: seed 001's trajectory length) and metres travelled per metre of the
    shortest path (``path_ratio``; both NaN without a success)."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    mean = lambda values: float(np.mean(list(values)))
    steps, successes = sum(e.steps for e in episodes), sum(e.success for e in episodes)
    won = [e for e in episodes if e.success]
    returns = np.array([e.reward_sum for e in episodes], dtype=np.float64)
    lo, hi = wilson_interval(successes, len(episodes))
    return {"success": mean(e.success for e in episodes),
            "distance": mean(e.final_distance for e in episodes),
            "accuracy": sum(e.agreements for e in episodes) / steps if steps else math.nan,
            "episode_length": mean(e.steps for e in episodes),
            "spl": mean(e.spl for e in episodes),
            "death_rate": mean(e.death for e in episodes),
            "episodes": float(len(episodes)),
            "return": float(returns.mean()), "return_std": float(returns.std()),
            "successes": float(successes), "success_lo": lo, "success_hi": hi,
            "collision_rate": mean(e.collision for e in episodes),
            "path_ratio": mean(e.path_ratio for e in won) if won else math.nan,
            "success_length": mean(e.steps for e in won) if won else math.nan}
