"""Load a trained run and drive with it: :func:`load_agent`.

``load_agent("runs/<dir>")`` reads the run's ``config.json`` and ``policy.pt`` (loaded with
``torch.load(..., weights_only=True)``; nothing in the run directory is written), rebuilds the
network and wraps it in the very policy module the evaluation runs
(:class:`pipeline.build.parts.PolicyFactory`, role ``"eval"``). The returned :class:`Agent` keeps
what the env's transforms would carry between steps — the LSTM state, the previous action and
reward, the start-of-episode flag (which also resets the turn-reversal rule) — and reads a
compass network's (cos, sin) from the observation's ``compass`` (the Gymnasium env's
``compass=True``, which ``algo=`` sets for such a preset) or its ``heading``, so
``agent.act(obs)`` works on the plain observations of ``gymnasium.make("mindagger/...")`` or
``envs.make_env``::

    agent = load_agent("runs/mindagger-20261215-130755")
    obs, _ = env.reset(seed=0)
    agent.reset()
    while True:
        obs, reward, terminated, truncated, _ = env.step(agent.act(obs))
        ...
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pipeline.build import networks, parts
from pipeline.runs.rundir import RunDir
from pipeline.worlds import hooks

_EXPLORATION = {"deterministic": ExplorationType.DETERMINISTIC, "random": ExplorationType.RANDOM}


def load_agent(run_dir: str | Path, **overrides) -> "Agent":
    """The agent of a trained run (``overrides``: evaluation options such as ``eval.greedy``)."""
    run = RunDir.read(run_dir, overrides)
    payload = run.load_policy()
    network = networks.build_network(payload["network"], payload["network_options"])
    network.load_state_dict(payload["state_dict"])
    factory = parts.PolicyFactory(run.config, "eval")
    policy = hooks(run.config).agent_policy(run.config, factory.wrap(network))
    return Agent(policy, exploration=factory.exploration())


class Agent:
    """Acts with a TensorDict policy on one observation at a time (batch size ``[]``).

    Args:
        policy: the acting policy module (writes ``"action"``).
        exploration: ``"deterministic"`` (argmax / greedy) or ``"random"`` (samples from the
            policy with torch's generator: seed it with ``torch.manual_seed`` to repeat).
    """

    def __init__(self, policy, exploration: str = "deterministic"):
        self.policy = policy.eval()
        self.exploration = _EXPLORATION[exploration]
        self._initial = _initial_state(policy)
        self._recurrent = list(self._initial.keys())
        self.reset()

    def reset(self) -> None:
        """Start a new episode: zero recurrent state, no previous action or reward."""
        self._carry = self._initial.clone()
        self._prev_action, self._first = -1, True
        self.last: TensorDictBase | None = None

    @torch.no_grad()
    def act(self, obs, reward: float = 0.0) -> int:
        """The action for ``obs`` (a dict of arrays or a TensorDict of one observation);
        ``reward`` is what the step that led to ``obs`` earned (0 after a reset)."""
        td = self._input(obs, reward)
        with set_exploration_type(self.exploration):
            out = self.policy(td)
        self.last = out
        action = int(out.get("action").reshape(-1)[0])
        if self._recurrent:
            self._carry = TensorDict({k: out.get(("next", k)) for k in self._recurrent}, [])
        self._prev_action, self._first = action, False
        return action

    def _input(self, obs, reward: float) -> TensorDict:
        if not isinstance(obs, (dict, TensorDictBase)):  # obs_keys=("pixels",): the view alone
            obs = {"pixels": obs}
        if isinstance(obs, TensorDictBase):
            td = obs.clone(False)
        else:
            td = TensorDict({k: torch.as_tensor(np.asarray(v)) for k, v in obs.items()
                             if k in self._wanted()}, [])
        if "compass" in self.policy.in_keys and "compass" not in td.keys():
            td.set("compass", _compass(obs))
        if "expert_action" in self.policy.in_keys and "expert_action" not in td.keys():
            td.set("expert_action", torch.tensor(0))  # unused: the learner alone drives
        td.update(self._carry)
        td.set("is_init", torch.tensor([self._first]))
        td.set("prev_action", torch.tensor(self._prev_action))
        td.set("prev_reward", torch.tensor([float(reward)]))
        return td

    def _wanted(self) -> set:
        wanted = {k for k in self.policy.in_keys if isinstance(k, str)}
        return wanted | {"heading"} if "compass" in wanted else wanted


def _compass(obs) -> torch.Tensor:
    """The (cos, sin) a compass network reads, from the observation's ``heading``."""
    keys = obs.keys() if isinstance(obs, (dict, TensorDictBase)) else ()
    if "heading" not in keys:
        raise ValueError("this run's network reads a compass (net.compass=true), and the "
                         "observation has neither 'compass' nor 'heading': make the Gymnasium "
                         "env with compass=True (gymnasium.make('mindagger/Course-v0', "
                         "algo=<the run's algorithm>) does), or pass the heading, e.g. "
                         "agent.act({**obs, 'heading': info['heading']})")
    from envs.sensors import compass_reading

    return compass_reading(torch.as_tensor(np.asarray(obs["heading"])).reshape(1))


def _initial_state(policy) -> TensorDict:
    """Zeros of the recurrent state the env's primers would reset (empty: a reactive policy)."""
    from torchrl.envs import Compose
    from torchrl.modules.utils import get_primers_from_module

    primer = get_primers_from_module(policy, warn=False)
    primers = [] if primer is None else list(primer) if isinstance(primer, Compose) else [primer]
    state = TensorDict()
    for p in primers:
        state.update(p.primers.zero())
    return state
