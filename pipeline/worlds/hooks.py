"""What the generic stages ask of a world: :class:`WorldHooks`.

The harness, the run directory, the evaluation and ``load_agent`` are written once for every
world; where a world needs more (the buzz wire's FENet: trained before the budget, loaded into
the env, checked before an evaluation), it says so through these hooks, found by the world's
name in :data:`pipeline.worlds.WORLDS`. Every hook's default does nothing, which is what the
mazes and the target scenes need."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


def _nothing(*_args, **_kwargs) -> None:
    return None


def _same_policy(_config, policy):
    return policy


@dataclass(frozen=True)
class WorldHooks:
    """A world's answers to the generic stages; each field is a plain function."""

    env_factory: Callable | None = None
    """``(cfg, suite, evaluation) -> factory``: a picklable ``factory(seed)`` making the TorchRL
    env (``suite``: the training suite, or the evaluation's); None: the maze worlds' factory."""
    resolve_paths: Callable = _nothing
    """``(config, run_path)``: fill the run-relative defaults of a config in memory
    (:class:`pipeline.runs.rundir.RunDir` calls it when it opens a run)."""
    before_budget: Callable = _nothing
    """``(run, log)``: work a run needs before its budget starts (the RL loop calls it)."""
    init_network: Callable = _nothing
    """``(cfg, network)``: a learner's start, before any checkpoint is restored."""
    check_trained: Callable = _nothing
    """``(config)``: a ConfigError naming the fix where a trained run cannot be driven again."""
    agent_policy: Callable = _same_policy
    """``(config, policy) -> policy``: what ``load_agent`` acts with on plain observations."""
