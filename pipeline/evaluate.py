"""Held-out evaluation: the network alone (alpha = 0) drives every layout of a suite once.

:func:`evaluate` returns seed 000's metrics (§5: success rate, distance to goal at the end of
each mission, decision accuracy versus the training policy pi_t) plus episode length, SPL and
the death rate. It drives :class:`envs.core.NavTask` directly (no TorchRL in the loop).

:func:`evaluate_agent` drives any *agent* (an object with ``reset(seed)`` and
``act(obs, reward) -> (action, probability)``, e.g. a recurrent actor that keeps its LSTM
state) for several seeded episodes per layout and adds the return (mean and standard
deviation over the episodes). :class:`NetAgent` is the greedy agent of a plain network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from collectors.policy import forbid_turn_reversal
from envs.core import NavConfig, NavTask
from pipeline.reporting.video import EpisodeVideo

#: Keys of ``env_options`` that :func:`evaluate` sets itself (its own arguments win).
OWN_KEYS = ("suite", "textures", "layout")
METRICS = ("success", "distance", "accuracy", "episode_length", "spl", "death_rate", "episodes")
#: :func:`evaluate_agent` returns these too.
RETURN_METRICS = ("return", "return_std")
NUM_ACTIONS = 4


@dataclass
class Episode:
    """What one evaluation episode measured."""

    success: bool = False
    death: bool = False
    steps: int = 0
    start_distance: float = 0.0
    """Geodesic distance to the goal at reset (metres): SPL's shortest path length l."""
    final_distance: float = 0.0
    """Geodesic distance to the goal when the episode ended (metres)."""
    path_length: float = 0.0
    """Metres actually travelled (sum of the position changes per control step): SPL's p."""
    agreements: int = 0
    """Steps where the network's action equals pi_t's label ``obs['expert_action']``."""
    reward_sum: float = 0.0
    """The episode's return (undiscounted sum of the env's rewards)."""

    @property
    def spl(self) -> float:
        longest = max(self.path_length, self.start_distance)
        return float(self.success) * (self.start_distance / longest if longest > 0 else 1.0)


def make_eval_task(env_options: dict, suite: str = "course-test", textures: str = "static",
                   seed: int = 0) -> NavTask:
    """The evaluation world: ``NavConfig(**env_options, suite=suite, textures=textures)``.

    ``env_options`` are NavConfig keyword arguments (see :class:`envs.core.NavConfig`); its
    ``suite``, ``textures`` and ``layout`` keys, if present, are replaced by the evaluation's
    own (the layout is fixed per episode). Explicit ``layouts`` are evaluated instead of the
    suite, as NavConfig does.
    """
    if not isinstance(env_options, dict):
        raise TypeError(f"env_options must be a dict of NavConfig options, got "
                        f"{type(env_options).__name__}")
    options = {k: v for k, v in env_options.items() if k not in OWN_KEYS}
    config = NavConfig.from_kwargs(**options, suite=suite, textures=textures)
    return NavTask(config, seed=seed)


def _device(net: nn.Module) -> torch.device:
    tensor = next(iter(net.parameters()), None)
    if tensor is None:
        tensor = next(iter(net.buffers()), None)
    return tensor.device if tensor is not None else torch.device("cpu")


def decide(net: nn.Module, pixels: np.ndarray, device=None,
           last_action: torch.Tensor | None = None) -> tuple[int, float]:
    """The network's action (argmax of its logits) and that action's softmax probability.

    With ``last_action`` (shape (1,), -1 at the start) the turn opposite to it is ruled out
    (:func:`collectors.policy.forbid_turn_reversal`), as the agent nodes do with
    ``no_reversal``.

    ``pixels`` is one uint8 (H, W, 3) view; ``net`` maps (B, H, W, 3) uint8 to (B, 4) logits.
    Call under ``torch.no_grad()`` with the network in eval mode (``evaluate`` does).
    """
    batch = torch.from_numpy(np.ascontiguousarray(pixels))[None]
    logits = net(batch.to(device or _device(net)))
    if not isinstance(logits, torch.Tensor):
        raise TypeError(f"the network returned {type(logits).__name__}; evaluate needs a "
                        f"tensor of logits of shape (B, {NUM_ACTIONS}) (pass the bare network, "
                        "not a TensorDictModule wrapper: e.g. policy.module)")
    if tuple(logits.shape) != (1, NUM_ACTIONS):
        raise ValueError(f"the network returned shape {tuple(logits.shape)} for a batch of one "
                         f"view; evaluate needs logits of shape (B, {NUM_ACTIONS}) (forward, "
                         f"reverse, turn left, turn right): build it with num_actions="
                         f"{NUM_ACTIONS}")
    probs = torch.softmax(logits.float(), dim=-1)[0]
    if not torch.isfinite(probs).all():
        raise ValueError("the network returned non-finite logits; check its weights")
    choice = probs if last_action is None else forbid_turn_reversal(logits.float(), last_action)[0]
    action = int(torch.argmax(choice))
    return action, float(probs[action])


class NetAgent:
    """The greedy agent of a network mapping uint8 pixels (B, H, W, 3) to (B, 4) logits."""

    def __init__(self, net: nn.Module, no_reversal: bool = False):
        if not isinstance(net, nn.Module):
            raise TypeError(f"net must be a torch.nn.Module mapping pixels to logits, got "
                            f"{type(net).__name__}")
        self.module, self.device, self.no_reversal = net, _device(net), bool(no_reversal)
        self._last = -1

    def reset(self, seed: int | None = None) -> None:
        """Start an episode (the network keeps no state; the agent forgets its last action)."""
        self._last = -1

    def act(self, obs: dict, reward: float = 0.0) -> tuple[int, float]:
        last = torch.tensor([self._last]) if self.no_reversal else None
        action, prob = decide(self.module, obs["pixels"], self.device, last)
        self._last = action
        return action, prob


def run_episode(task: NavTask, net, layout: int, recorder=None, seed: int | None = None
                ) -> Episode:
    """Drive ``layout`` (an index into ``task.layouts``) with the network alone until the end.

    ``net`` is a pixels -> logits ``nn.Module`` (driven greedily) or an agent with
    ``reset(seed)`` and ``act(obs, reward)`` (``reward``: what the step into ``obs`` earned,
    0 after the reset). ``recorder`` (optional) gets ``recorder.add(obs, action, prob)`` for
    every decision and ``recorder.add(obs)`` for the final view (see
    :class:`pipeline.reporting.video.EpisodeVideo`).
    """
    agent = net if hasattr(net, "act") else NetAgent(net)
    agent.reset(seed)
    task.config.layout = layout
    obs, reward = task.reset(), 0.0
    ep = Episode(start_distance=float(obs["geodesic_distance"][0]))
    position, done, info = np.asarray(obs["position"], np.float64), False, {}
    while not done:
        action, prob = agent.act(obs, reward)
        ep.agreements += int(action == int(obs["expert_action"]))
        if recorder is not None:
            recorder.add(obs, action, prob)
        obs, reward, terminated, truncated, info = task.step(action, prob)
        ep.reward_sum += reward
        new_position = np.asarray(obs["position"], np.float64)
        ep.path_length += float(np.linalg.norm(new_position[:2] - position[:2]))
        position, done = new_position, terminated or truncated
    if recorder is not None:
        recorder.add(obs)
    ep.success, ep.death, ep.steps = bool(info["success"]), bool(info["death"]), task.steps
    ep.final_distance = float(obs["geodesic_distance"][0])
    return ep


def summarise(episodes: list[Episode]) -> dict:
    """Seed 000's metrics over ``episodes`` (floats; accuracy pools all decisions)."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    mean = lambda values: float(np.mean(list(values)))
    steps = sum(e.steps for e in episodes)
    return {
        "success": mean(e.success for e in episodes),
        "distance": mean(e.final_distance for e in episodes),
        "accuracy": sum(e.agreements for e in episodes) / steps if steps else math.nan,
        "episode_length": mean(e.steps for e in episodes),
        "spl": mean(e.spl for e in episodes),
        "death_rate": mean(e.death for e in episodes),
        "episodes": float(len(episodes)),
    }


def _layout_indices(task: NavTask, layouts) -> list[int]:
    count = len(task.layouts)
    indices = list(range(count)) if layouts is None else [int(i) for i in layouts]
    if not indices:
        raise ValueError("layouts is empty; pass None to evaluate every layout of the suite")
    bad = [i for i in indices if not 0 <= i < count]
    if bad:
        raise ValueError(f"layouts {bad} are out of range: the evaluation suite has {count} "
                         f"layouts (0..{count - 1})")
    return indices


def _modes(net: nn.Module) -> list[bool]:
    return [m.training for m in net.modules()]


def _restore(net: nn.Module, modes: list[bool]) -> None:
    for module, mode in zip(net.modules(), modes):
        module.training = mode


def evaluate(net: nn.Module, env_options: dict, *, suite: str = "course-test",
             textures: str = "static", seed: int = 0, layouts=None, video_path=None,
             no_reversal: bool = False) -> dict:
    """Held-out evaluation of ``net`` driving alone (alpha = 0), one episode per layout.

    Args:
        net: ``nn.Module`` mapping uint8 pixels (B, H, W, 3) to action logits (B, 4). It runs
            in eval mode under ``torch.no_grad()``; every submodule's train/eval mode is
            restored afterwards. Action = argmax; with ``env_options['speed_action']`` the
            speed is that action's softmax probability (seed 000 §4).
        env_options: NavConfig options of the training world (image size, crop, motion, ...);
            see :func:`make_eval_task` for the keys evaluate overrides.
        suite: the held-out suite (ignored when ``env_options`` gives explicit ``layouts``).
        textures: 'static' or 'random' (random textures re-drawn every episode).
        seed: seeds the world; layout ``i`` is reset with seed ``seed + i``, so a layout's
            episode does not depend on which other layouts are evaluated.
        layouts: indices of the layouts to drive (default: all of them, in order).
        video_path: if given, the first evaluated layout's episode is written there as MP4
            (see :mod:`pipeline.reporting.video`).
        no_reversal: never take the turn opposite to the previous action (as the agent nodes
            of a run with ``no_reversal=true`` do).

    Returns:
        floats: ``success`` (rate), ``distance`` (mean geodesic metres to the goal at episode
        end; a success ends on entering the goal cell, so <= ~0.5 m), ``accuracy`` (fraction
        of all the network's decisions equal to pi_t's label), ``episode_length`` (mean
        steps), ``spl`` (mean of S * l / max(p, l)), ``death_rate``, ``episodes``.
    """
    agent = NetAgent(net, no_reversal)
    return summarise(_drive(agent, env_options, suite, textures, seed, layouts, 1, video_path))


def evaluate_agent(agent, env_options: dict, *, suite: str = "course-test",
                   textures: str = "static", seed: int = 0, layouts=None,
                   episodes_per_layout: int = 1, video_path=None) -> dict:
    """Held-out evaluation of ``agent`` (``reset(seed)``, ``act(obs, reward)``, ``.module``).

    Like :func:`evaluate`, with ``episodes_per_layout`` episodes per layout: episode ``k`` of
    layout ``i`` is seeded ``seed + i + k * len(suite)`` (its spawn, textures and the
    agent's own draws), so ``k = 0`` is :func:`evaluate`'s episode. ``agent.module`` runs in
    eval mode under ``torch.no_grad()`` and gets its modes back. Returns :data:`METRICS`
    plus ``return`` (mean episode return) and ``return_std`` (its standard deviation).
    """
    if int(episodes_per_layout) < 1:
        raise ValueError(f"episodes_per_layout={episodes_per_layout} must be at least 1")
    episodes = _drive(agent, env_options, suite, textures, seed, layouts,
                      int(episodes_per_layout), video_path)
    returns = np.array([e.reward_sum for e in episodes], dtype=np.float64)
    return {**summarise(episodes), "return": float(returns.mean()),
            "return_std": float(returns.std())}


def _drive(agent, env_options, suite, textures, seed, layouts, repeats, video_path):
    task = make_eval_task(env_options, suite, textures, seed)
    indices, modes, episodes = _layout_indices(task, layouts), _modes(agent.module), []
    agent.module.eval()
    try:
        with torch.no_grad():
            for k in range(repeats):
                for n, index in enumerate(indices):
                    episode_seed = seed + index + k * len(task.layouts)
                    task.seed(episode_seed)
                    video = video_path if n == 0 and k == 0 else None
                    episodes.append(_episode(task, agent, index, video, episode_seed))
    finally:
        _restore(agent.module, modes)
    return episodes


def _episode(task: NavTask, agent, index: int, video_path, seed: int) -> Episode:
    if video_path is None:
        return run_episode(task, agent, index, seed=seed)
    with EpisodeVideo(video_path, task.layouts[index]) as video:
        return run_episode(task, agent, index, video, seed=seed)
