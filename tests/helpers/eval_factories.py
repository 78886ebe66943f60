"""Picklable env and policy factories for the evaluation tests (importable by spawned
evaluator processes, as ``tiny_nets`` is for the collector workers)."""

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.envs import Compose

import envs
from collectors import LearnerSchedule, MixturePolicy
from collectors.rl_nodes import EvalModePolicy
from losses import (NavNetConfig, Seed000Net, make_egreedy_policy, make_nav_a3c_d1d2,
                    make_q_network)
from losses.transforms import PrevActionReward


class HeldOutEnv:
    """``envs.make_env`` on a held-out suite; optional picklable ``transforms()`` appended."""

    def __init__(self, suite="course-test", transforms=None, **options):
        self.suite, self.transforms, self.options = suite, transforms, options

    def __call__(self, seed=None):
        env = envs.make_env(seed=seed, suite=self.suite, **self.options)
        return env if self.transforms is None else env.append_transform(self.transforms())


class NavEnvTransforms:
    """PrevActionReward + the LSTM primers of NavA3C+D1D2 (as pipeline.build.parts.NavTransforms)."""

    def __init__(self, config: NavNetConfig):
        self.config = config

    def __call__(self):
        primers = make_nav_a3c_d1d2(self.config).make_primers()
        return Compose(PrevActionReward(self.config.num_actions), primers)


class ExpertDriver(TensorDictModuleBase):
    """Executes pi_t's label: ``action = expert_action``; no parameters."""

    in_keys, out_keys = ["expert_action"], ["action"]

    def forward(self, tensordict):
        tensordict.set("action", tensordict.get("expert_action").clone())
        return tensordict


class MixtureFactory:
    """``MixturePolicy(Seed000Net(in_hw), LearnerSchedule(), no_reversal=...)``."""

    def __init__(self, in_hw, no_reversal=False):
        self.in_hw, self.no_reversal = tuple(in_hw), no_reversal

    def __call__(self):
        return MixturePolicy(Seed000Net(self.in_hw, dropout=0.0), LearnerSchedule(),
                             no_reversal=self.no_reversal)


class LearnerMixture:
    """The imitation rows' evaluation policy around any learner:
    ``MixturePolicy(make_learner(), LearnerSchedule(), speed=..., no_reversal=...)``."""

    def __init__(self, make_learner, speed=False, no_reversal=False):
        self.make_learner, self.speed, self.no_reversal = make_learner, speed, no_reversal

    def __call__(self):
        return MixturePolicy(self.make_learner(), LearnerSchedule(), speed=self.speed,
                             no_reversal=self.no_reversal)


class FixedLogits(nn.Module):
    """Pixels -> always the same logits (a buffer: they travel in the state_dict)."""

    def __init__(self, logits=(5.0, 0.0, 0.0, 0.0)):
        super().__init__()
        self.register_buffer("logits", torch.tensor(logits, dtype=torch.float32))

    def forward(self, pixels):
        assert pixels.dtype == torch.uint8 and pixels.ndim == 4 and pixels.shape[-1] == 3
        return self.logits.expand(pixels.shape[0], -1)


class ModeLogits(nn.Module):
    """Forward in eval mode, turn left in train mode (tells which mode it ran in)."""

    def forward(self, pixels):
        logits = torch.zeros(*pixels.shape[:-3], 4)
        logits[..., 2 if self.training else 0] = 5.0
        return logits


class Argmax(nn.Module):
    def forward(self, logits):
        return logits.argmax(-1)


def mode_actor():
    """A plain TensorDict actor (no MixturePolicy): pixels -> ModeLogits -> argmax action."""
    return TensorDictSequential(TensorDictModule(ModeLogits(), ["pixels"], ["logits"]),
                                TensorDictModule(Argmax(), ["logits"], ["action"]))


class CycleLogits(nn.Module):
    """Plays a fixed cycle of actions, one per call (the calls of one module instance)."""

    def __init__(self, actions):
        super().__init__()
        self.actions, self.calls = list(actions), 0

    def forward(self, pixels):
        logits = torch.zeros(pixels.shape[0], 4)
        logits[:, self.actions[self.calls % len(self.actions)]] = 3.0
        self.calls += 1
        return logits


class NavPolicyFactory:
    """The recurrent NavA3C+D1D2 actor (``make_nav_a3c_d1d2(config).policy``)."""

    def __init__(self, config: NavNetConfig):
        self.config = config

    def __call__(self):
        return make_nav_a3c_d1d2(self.config).policy


class EGreedyFactory:
    """The DQN workers' acting policy: ``EvalModePolicy(make_egreedy_policy(q-network))``."""

    def __init__(self, in_hw, eps=1.0):
        self.in_hw, self.eps = tuple(in_hw), eps

    def __call__(self):
        qnet = make_q_network(in_hw=self.in_hw, dropout=0.0)
        return EvalModePolicy(make_egreedy_policy(qnet, eps_init=self.eps, eps_end=self.eps))


class BrokenFactory:
    """A policy factory that fails, to test error reports."""

    def __call__(self):
        raise RuntimeError("policy factory broke on purpose")


def expert_driver():
    return ExpertDriver()
