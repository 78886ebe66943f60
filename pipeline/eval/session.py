"""Held-out evaluation through the agents' own TorchRL env, transforms and policy module.

It drives what an agent node runs: ``env_factory(seed=...)`` wrapped by
:class:`collectors._worker.NodeEnvFactory` (``InitTracker`` + ``node_id``) and the acting
TensorDict policy (``MixturePolicy`` with a ``LearnerSchedule``, the epsilon-greedy Q policy in
``EvalModePolicy``, the recurrent NavA3C+D1D2 actor) with the learner's ``state_dict`` loaded.
Metrics come from the rollout TensorDicts under the protocol of :mod:`envs.evaluation` (which
episodes in which order, :class:`Episode`, :func:`summarise`), the one the Gymnasium driver
:func:`envs.outside.evaluate` runs for any other policy: episode ``k`` of layout ``i`` is
seeded ``seed + i + k * len(suite)`` (env and torch).

:class:`EvalSpec` (picklable) says what to evaluate; :func:`evaluate_policy` evaluates in this
process; :class:`pipeline.eval.process.Evaluator` in a spawned, low-priority process off the
learner's path. Weights are loaded and snapshotted by :mod:`pipeline.eval.weights`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from collectors._worker import NodeEnvFactory
from envs.actions import NUM_ACTIONS
from envs.layout import Layout
from envs.evaluation import (METRICS, Episode, episode_plan, episode_record,  # noqa: F401
                             json_metrics, summarise, wilson_interval)  # (re-exported)
from pipeline.reporting.video import write_video
from pipeline.runs import stop
from pipeline.eval.weights import load_weights, snapshot_weights  # noqa: F401  (re-exported)

EXPLORATION = {"deterministic": ExplorationType.DETERMINISTIC, "random": ExplorationType.RANDOM}


@dataclass
class EvalSpec:
    """What an evaluation needs; picklable (factories must be importable top-level callables,
    or ``functools.partial`` of them) so that :class:`Evaluator` can send it to its process."""

    env_factory: Callable
    """``env_factory(seed=int)`` -> TorchRL env on an ``envs.make_env`` world of the held-out
    suite, with the family's transforms appended (as the agent nodes' factory)."""
    policy_factory: Callable
    """``policy_factory()`` -> the acting TensorDict policy (same class the nodes run)."""
    layouts: list | None = None
    """Layout indices to drive; None: every layout of the suite, in order."""
    episodes: int = 1
    """Episodes per layout (>= 1)."""
    seed: int = 0
    """Base seed: episode k of layout i is seeded ``seed + i + k * len(suite)``."""
    exploration: str = "deterministic"
    """'deterministic' (greedy epsilon-greedy, the actor's mode) or 'random' (sampled)."""
    max_steps: int = 100_000
    """Cap on the steps of one episode (the env truncates itself at its time limit)."""
    strict: bool = True
    """Weights must match the policy's state_dict keys exactly."""

    def __post_init__(self):
        for name in ("env_factory", "policy_factory"):
            if not callable(value := getattr(self, name)):
                raise TypeError(f"EvalSpec.{name} must be callable, got {type(value).__name__}")
        if self.exploration not in EXPLORATION:
            raise ValueError(f"exploration={self.exploration!r} is unknown; use one of "
                             f"{sorted(EXPLORATION)}")
        if int(self.episodes) < 1:
            raise ValueError(f"episodes={self.episodes} must be at least 1 (episodes per layout)")
        if int(self.max_steps) < 1:
            raise ValueError(f"max_steps={self.max_steps} must be at least 1")
        if self.layouts is not None:
            self.layouts = [int(i) for i in self.layouts]
            if not self.layouts:
                raise ValueError("layouts is empty; pass None to evaluate every layout")
        self.episodes, self.seed, self.max_steps = (int(self.episodes), int(self.seed),
                                                    int(self.max_steps))


def _scalar(tensor: torch.Tensor) -> float:
    return float(tensor.reshape(-1)[0])


def episode_from_rollout(rollout: TensorDictBase) -> Episode:
    """The :class:`Episode` of one ``env.rollout(...)`` (batch ``[T]``)."""
    nxt = rollout.get("next")
    position = rollout.get("position").double().numpy()
    new_position = nxt.get("position").double().numpy()
    path = 0.0
    for before, after in zip(position, new_position):  # step by step, in float64
        path += float(np.linalg.norm(after[:2] - before[:2]))
    actions, labels = rollout.get("action").reshape(-1), rollout.get("expert_action").reshape(-1)
    # a maze episode dies in lava or water; a buzz-wire episode "dies" when the loop hits
    death = nxt.get("death")[-1] if "death" in nxt.keys() else nxt.get("hit").any()
    collision = bool(nxt.get("collision").any()) if "collision" in nxt.keys() else False
    return Episode(success=bool(_scalar(nxt.get("success")[-1])),
                   death=bool(_scalar(death)), steps=int(rollout.shape[0]),
                   start_distance=_scalar(rollout.get("geodesic_distance")[0]),
                   final_distance=_scalar(nxt.get("geodesic_distance")[-1]), path_length=path,
                   agreements=int((actions == labels).sum()),
                   reward_sum=float(nxt.get("reward").double().sum()), collision=collision)


# -- in-process evaluation ----------------------------------------------------------------
class EvalSession:
    """The env and a checked policy of ``spec``, built once; :meth:`run` evaluates weights
    (each run acts with a fresh ``policy_factory()`` policy, so no state leaks between runs)."""

    def __init__(self, spec: EvalSpec):
        if not isinstance(spec, EvalSpec):
            raise TypeError(f"spec must be an EvalSpec, got {type(spec).__name__}")
        self.spec = spec
        self.env = NodeEnvFactory(spec.env_factory, node=0, seed=spec.seed, status_dir=None)()
        self.base = self.env.base_env
        if not hasattr(self.base, "select_layout"):
            raise TypeError(f"env_factory built a {type(self.base).__name__}; the evaluation "
                            "needs an envs.make_env world (NavTorchEnv) to choose layouts")
        self.suite_size = len(self.base.task.layouts)
        self.plan = episode_plan(self.suite_size, spec.layouts, spec.episodes, spec.seed)
        self.indices = [i for i, k, _ in self.plan if k == 0]
        self._policy = self._make_policy()

    def _make_policy(self):
        with torch.random.fork_rng(devices=[]):  # initialising weights draws from torch's RNG
            policy = self.spec.policy_factory()
        if not isinstance(policy, torch.nn.Module):
            raise TypeError(f"policy_factory must return a TensorDict policy (an nn.Module "
                            f"reading and writing TensorDicts), got {type(policy).__name__}")
        return policy

    def rollouts(self, weights) -> Iterator[tuple[int, int, TensorDictBase]]:
        """Load ``weights`` into a fresh policy, check one decision of it
        (:func:`check_decision`), then yield ``(layout index, k, rollout)`` for every
        (episode ``k``, layout), in :meth:`run`'s order."""
        policy = self._policy if self._policy is not None else self._make_policy()
        self._policy = None
        load_weights(policy, weights, self.spec.strict)
        policy.eval()
        check_decision(policy, self.env, self.spec.exploration)
        for index, k, seed in self.plan:
            yield index, k, self.rollout(policy, index, seed)

    def episode_seed(self, index: int, k: int) -> int:
        """The seed of episode ``k`` on layout ``index`` (:func:`envs.evaluation.episode_plan`)."""
        return self.spec.seed + index + k * self.suite_size

    def run(self, weights, video_path=None, records: list | None = None) -> dict:
        """Load ``weights`` and drive every (episode, layout); returns :data:`METRICS`. A
        ``records`` list receives one :func:`episode_record` per episode, in driving order."""
        episodes = []
        for index, k, rollout in self.rollouts(weights):
            layout = self.base.task.layouts[index]  # a maze Layout, or a buzz Wire (no map)
            if video_path is not None and not episodes:
                write_video(video_path, layout if isinstance(layout, Layout) else None, rollout)
            episodes.append(episode_from_rollout(rollout))
            if records is not None:
                records.append(self._record(episodes[-1], index, k, layout))
        return summarise(episodes)

    def _record(self, episode: Episode, index: int, k: int, layout) -> dict:
        """:func:`episode_record` of one episode, with the textures the maze drew for it."""
        drawn = getattr(getattr(self.base.task, "maze", None), "texture_names", ("", ""))
        return episode_record(episode, index, getattr(layout, "name", ""), k,
                              self.episode_seed(index, k), drawn)

    def rollout(self, policy, index: int, seed: int) -> TensorDictBase:
        """One episode on layout ``index``, env and torch seeded with ``seed``."""
        self.base.select_layout(index)
        self.env.set_seed(seed)
        with torch.random.fork_rng(devices=[]):  # the caller's RNG state is left as it was
            torch.manual_seed(seed)
            with torch.no_grad(), set_exploration_type(EXPLORATION[self.spec.exploration]):
                return self.env.rollout(self.spec.max_steps, policy, break_when_any_done=True,
                                        callback=_take_a_stop)


def _take_a_stop(*_) -> None:
    """After each step: a deferred stop (``pipeline eval``'s) ends the evaluation here."""
    stop.raise_if_asked()


def env_actions(env) -> int:
    """How many discrete actions ``env`` has (the mazes' 4, the buzz wire's 27 or 26)."""
    space = getattr(env.action_spec, "space", None)
    return int(getattr(space, "n", NUM_ACTIONS))


def check_decision(policy: torch.nn.Module, env, exploration: str = "deterministic") -> None:
    """One decision of a copy of ``policy`` on ``env``'s (all-zero) fake observation: it must
    write an ``action`` in 0..n-1 and, if it writes ``logits``, finite logits of the n actions
    (n = :func:`env_actions`: 4 in the mazes). Neither ``policy``, the env nor torch's RNG is
    touched. Raises TypeError / ValueError naming the fix."""
    probe, name = copy.deepcopy(policy), type(policy).__name__
    n = env_actions(env)
    tensordict = env.fake_tensordict().exclude("next")
    with torch.random.fork_rng(devices=[]), torch.no_grad(), \
            set_exploration_type(EXPLORATION[exploration]):
        try:
            out = probe(tensordict)
        except Exception as err:
            reason = _learner_output_problem(probe, tensordict)
            if reason is None:
                raise
            raise TypeError(reason) from err
    logits = out.get("logits", None)
    if isinstance(logits, torch.Tensor):
        if logits.shape[-1:] != (n,):
            raise ValueError(f"the policy {name} wrote logits of shape {tuple(logits.shape)} for "
                             f"one view; the evaluation needs the logits of {n} actions "
                             f"(the env's action space): build the network with "
                             f"num_actions={n}")
        if not torch.isfinite(logits).all():
            raise ValueError(f"the policy {name} wrote non-finite logits; check its weights")
    action = out.get("action", None)
    if not isinstance(action, torch.Tensor) or action.is_floating_point():
        raise TypeError(f"the policy {name} wrote no integer 'action' (got "
                        f"{type(action).__name__}); it must write the action index in "
                        f"0..{n - 1}")
    if action.numel() != 1 or not 0 <= int(action.reshape(-1)[0]) < n:
        raise ValueError(f"the policy {name} wrote action {action.tolist()} for one view; it "
                         f"must be one index in 0..{n - 1}")


def _learner_output_problem(policy, tensordict) -> str | None:
    """Why a plain pixels -> logits learner (``policy.learner``, as in MixturePolicy) failed,
    if it returned something other than a tensor; None otherwise."""
    learner = getattr(policy, "learner", None)
    if not isinstance(learner, torch.nn.Module) or isinstance(learner, TensorDictModuleBase):
        return None
    pixels = tensordict.get(getattr(policy, "pixels_key", "pixels"), None)
    if not isinstance(pixels, torch.Tensor):
        return None
    try:
        out = learner(pixels.reshape(-1, *pixels.shape[-3:]))
    except Exception:
        return None
    if isinstance(out, torch.Tensor):
        return None
    return (f"the network in {type(policy).__name__} returned {type(out).__name__}; the "
            f"evaluation needs a tensor of logits of shape (B, {NUM_ACTIONS}) (pass the bare "
            "network, not a TensorDictModule wrapper or a module with several outputs)")


def evaluate_policy(spec: EvalSpec, weights, video_path=None, records: list | None = None) -> dict:
    """Evaluate ``weights`` (a ``state_dict`` of the module ``spec.policy_factory`` builds) on
    ``spec``'s layouts, in this process. With ``video_path`` the first episode (k = 0, first
    layout) is written there (:class:`pipeline.reporting.video.EpisodeVideo`); a ``records``
    list receives one :func:`episode_record` per episode.

    Returns floats: ``success`` (rate), ``distance`` (mean final geodesic metres), ``accuracy``
    (fraction of all decisions equal to pi_t's label), ``episode_length``, ``spl``,
    ``death_rate``, ``episodes``, ``return``/``return_std``, ``successes`` (count) and its
    Wilson 95 % interval ``success_lo``/``success_hi``, ``collision_rate``, and over the
    successful episodes ``success_length`` (steps) and ``path_ratio`` (see :func:`summarise`).
    """
    return EvalSession(spec).run(weights, video_path, records)
