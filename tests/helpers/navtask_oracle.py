"""Test oracle: the former NavTask-driving held-out evaluation (the evaluate() of the removed
pipeline module, before evaluation moved onto the TorchRL env and policy module).

It drives :class:`envs.core.NavTask` directly (no TorchRL, no TensorDict policy) with the
same seeding and metric definitions as :func:`pipeline.eval.session.evaluate_policy`, so the
tests can check that the TorchRL path takes the very same decisions and sums:

* episode ``k`` of layout ``i`` is seeded ``seed + i + k * len(suite)``;
* ``success``/``death_rate``/``spl`` (S * l / max(p, l))/``distance`` (final geodesic metres)/
  ``accuracy`` (decisions equal to ``expert_action``, pooled)/``episode_length``/``episodes``
  and the return's mean ``return`` and standard deviation ``return_std``.

Agents: :class:`NetAgent` (greedy argmax of a pixels -> logits network, optionally never
undoing its last turn) and :class:`RecurrentAgent` (the NavA3C+D1D2 actor, greedy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from collectors.policy import forbid_turn_reversal
from envs.core import NavConfig, NavTask

LSTM_KEYS = ("lstm1_h", "lstm1_c", "lstm2_h", "lstm2_c")


@dataclass
class Episode:
    success: bool = False
    death: bool = False
    steps: int = 0
    start_distance: float = 0.0
    final_distance: float = 0.0
    path_length: float = 0.0
    agreements: int = 0
    reward_sum: float = 0.0

    @property
    def spl(self) -> float:
        longest = max(self.path_length, self.start_distance)
        return float(self.success) * (self.start_distance / longest if longest > 0 else 1.0)


class NetAgent:
    """Greedy agent of a network mapping uint8 pixels (B, H, W, 3) to (B, 4) logits."""

    def __init__(self, net: torch.nn.Module, no_reversal: bool = False):
        self.module, self.no_reversal, self._last = net, bool(no_reversal), -1

    def reset(self, seed=None) -> None:
        self._last = -1

    def act(self, obs: dict, reward: float = 0.0) -> int:
        logits = self.module(torch.from_numpy(np.ascontiguousarray(obs["pixels"]))[None]).float()
        if self.no_reversal:
            logits = forbid_turn_reversal(logits, torch.tensor([self._last]))
        self._last = int(torch.argmax(logits[0]))
        return self._last


class RecurrentAgent:
    """The NavA3C+D1D2 actor (``nav`` from ``losses.make_nav_a3c_d1d2``), greedy: keeps its
    LSTM state, previous action and reward over an episode, as the old evaluation did."""

    def __init__(self, nav):
        self.core = self.module = nav.core
        self.sizes = {"lstm1": nav.config.lstm1_hidden, "lstm2": nav.config.lstm2_hidden}
        self.reset()

    def reset(self, seed=None) -> None:
        self.state = {f"{n}_{k}": torch.zeros(1, 1, size) for n, size in self.sizes.items()
                      for k in "hc"}
        self.prev_action, self.first = -1, True

    def act(self, obs: dict, reward: float = 0.0) -> int:
        td = TensorDict({"pixels": torch.as_tensor(obs["pixels"])[None],
                         "velocity": torch.as_tensor(obs["velocity"]).float()[None],
                         "prev_action": torch.tensor([self.prev_action]),
                         "prev_reward": torch.tensor([[float(reward)]]),
                         "is_init": torch.tensor([[self.first]]), **self.state}, [1])
        out = self.core(td)
        action = int(out["logits"][0].float().argmax())
        self.state = {k: out["next", k] for k in LSTM_KEYS}
        self.prev_action, self.first = action, False
        return action


def run_episode(task: NavTask, agent, layout: int, seed: int) -> Episode:
    agent.reset(seed)
    task.config.layout = layout
    obs, reward = task.reset(), 0.0
    ep = Episode(start_distance=float(obs["geodesic_distance"][0]))
    position, done, info = np.asarray(obs["position"], np.float64), False, {}
    while not done:
        action = agent.act(obs, reward)
        ep.agreements += int(action == int(obs["expert_action"]))
        obs, reward, terminated, truncated, info = task.step(action)
        ep.reward_sum += reward
        new_position = np.asarray(obs["position"], np.float64)
        ep.path_length += float(np.linalg.norm(new_position[:2] - position[:2]))
        position, done = new_position, terminated or truncated
    ep.success, ep.death, ep.steps = bool(info["success"]), bool(info["death"]), task.steps
    ep.final_distance = float(obs["geodesic_distance"][0])
    return ep


def summarise(episodes: list[Episode]) -> dict:
    mean = lambda values: float(np.mean(list(values)))
    steps = sum(e.steps for e in episodes)
    returns = np.array([e.reward_sum for e in episodes], dtype=np.float64)
    return {"success": mean(e.success for e in episodes),
            "distance": mean(e.final_distance for e in episodes),
            "accuracy": sum(e.agreements for e in episodes) / steps if steps else math.nan,
            "episode_length": mean(e.steps for e in episodes),
            "spl": mean(e.spl for e in episodes),
            "death_rate": mean(e.death for e in episodes),
            "episodes": float(len(episodes)),
            "return": float(returns.mean()), "return_std": float(returns.std())}


def evaluate(net_or_agent, env_options: dict, *, suite: str = "course-test",
             textures: str = "static", seed: int = 0, layouts=None, episodes: int = 1,
             no_reversal: bool = False) -> dict:
    """The old held-out evaluation: ``net_or_agent`` (a pixels -> logits network, driven
    greedily, or an agent with ``reset(seed)``/``act(obs, reward)``/``module``) drives every
    layout of ``suite`` (or ``layouts``) ``episodes`` times, in eval mode, without gradients."""
    agent = net_or_agent if hasattr(net_or_agent, "act") else NetAgent(net_or_agent, no_reversal)
    config = NavConfig.from_kwargs(**env_options, suite=suite, textures=textures)
    task = NavTask(config, seed=seed)
    indices = list(range(len(task.layouts))) if layouts is None else [int(i) for i in layouts]
    agent.module.eval()
    results = []
    with torch.no_grad():
        for k in range(episodes):
            for index in indices:
                episode_seed = seed + index + k * len(task.layouts)
                task.seed(episode_seed)
                results.append(run_episode(task, agent, index, episode_seed))
    return summarise(results)
