"""``ALGO=ppo`` (seed 003's appoNav) and ``ALGO=a3c`` (its a3cNav baseline): one trainer.

Both train NavA3C+D1D2 (:func:`losses.make_nav_a3c_d1d2`: conv encoder, two LSTMs, policy and
value heads, depth heads D1 and D2) from asynchronous worker unrolls on ``labmaze-static``
(fixed layout, random spawn and heading; goal +10, apples +1, like DMLab's nav_maze_static).
The workers sample the recurrent policy with the weights they have; each unroll of
``frames_per_batch`` steps comes back with its next observations, stamped with the version of
the weights that collected it. Every ``onpolicy.batches`` unrolls the learner computes GAE,
standardises the advantage and takes ``onpolicy.epochs`` optimiser steps on

    clipped PPO surrogate (ppo) or A2C policy loss (a3c) - entropy + value loss
    + depth_coef * (CE(D1) + CE(D2))

(:class:`losses.PPODepthLoss` / :class:`losses.A2CDepthLoss`), then pushes its weights. PPO's
clipped ratio against the stored log-probabilities is what makes stale unrolls safe to reuse;
A3C takes one step per unroll, as a3cNav's workers apply their gradients one by one.
``loss.depth_coef=0`` is the no-depth ablation.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.envs import Compose

from losses import A2CDepthLoss, NavNetConfig, PPODepthLoss, PrevActionReward, make_nav_a3c_d1d2
from pipeline.rl_common import RLTrainer, clipped_step, make_optimiser

LSTM_KEYS = ("lstm1_h", "lstm1_c", "lstm2_h", "lstm2_c")


class NavTransforms:
    """Picklable: the env transforms the recurrent network needs in each worker."""

    def __init__(self, net_config: NavNetConfig):
        self.net_config = net_config

    def __call__(self) -> Compose:
        primers = make_nav_a3c_d1d2(self.net_config).make_primers()
        return Compose(PrevActionReward(self.net_config.num_actions), primers)


class RecurrentAgent:
    """The NavA3C+D1D2 actor for :func:`pipeline.evaluate.evaluate_agent`: keeps its LSTM
    state, previous action and reward over an episode; argmax or seeded sampling."""

    def __init__(self, nav, greedy: bool = False):
        self.core, self.module, self.greedy = nav.core, nav.core, greedy
        self.sizes = {"lstm1": nav.config.lstm1_hidden, "lstm2": nav.config.lstm2_hidden}
        self.reset(0)

    def reset(self, seed: int | None = None) -> None:
        self.state = {f"{n}_{k}": torch.zeros(1, 1, size) for n, size in self.sizes.items()
                      for k in "hc"}
        self.prev_action, self.first = -1, True
        self.generator = torch.Generator().manual_seed(int(seed or 0))

    def act(self, obs: dict, reward: float = 0.0) -> tuple[int, float]:
        td = TensorDict({"pixels": torch.as_tensor(obs["pixels"])[None],
                         "velocity": torch.as_tensor(obs["velocity"]).float()[None],
                         "prev_action": torch.tensor([self.prev_action]),
                         "prev_reward": torch.tensor([[float(reward)]]),
                         "is_init": torch.tensor([[self.first]]), **self.state}, [1])
        out = self.core(td)
        probs = out["logits"][0].float().softmax(-1)
        action = int(probs.argmax() if self.greedy
                     else torch.multinomial(probs, 1, generator=self.generator))
        self.state = {k: out["next", k] for k in LSTM_KEYS}
        self.prev_action, self.first = action, False
        return action, float(probs[action])


class ActorCriticTrainer(RLTrainer):
    """The on-policy trainer of ``ppo`` and ``a3c`` (they differ by loss and update count)."""

    LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy", "loss_depth1", "loss_depth2",
                 "entropy", "grad_norm", "advantage_mean")

    def build(self) -> None:
        cfg, c = self.config, self.config.loss
        self.nav = make_nav_a3c_d1d2(in_hw=cfg.observed_size)
        kwargs = dict(value_network=self.nav.core, lambda_depth1=c.depth_coef,
                      lambda_depth2=c.depth_coef, gamma=c.gamma, lmbda=c.gae_lambda,
                      entropy_coeff=c.entropy_coef, critic_coeff=c.critic_coef)
        if cfg.algo == "ppo":
            self.loss = PPODepthLoss(self.nav.network, clip_epsilon=c.clip_epsilon, **kwargs)
        else:
            self.loss = A2CDepthLoss(self.nav.network, **kwargs)
        self.optimiser = make_optimiser(cfg, self.nav.network.parameters())
        self.acting_policy = self.nav.policy
        self._drop = [k for k in self.nav.network.out_keys if isinstance(k, str)]
        self._unrolls: list = []

    def env_transforms(self):
        return NavTransforms(self.nav.config)

    # -- the algorithm-specific region ------------------------------------------------------
    def learn(self, batch) -> bool:
        cfg = self.config
        self._unrolls.append(batch.exclude(*self._drop).unsqueeze(0))  # keep what was acted
        if len(self._unrolls) < cfg.onpolicy.batches:
            return False
        data = torch.cat(self._unrolls, 0).refine_names(..., "time")  # [unrolls, T]
        self._unrolls = []
        self.loss.compute_advantage(data)
        advantage = data.get("advantage")
        if cfg.loss.normalize_advantage and advantage.numel() > 1:
            data.set("advantage", (advantage - advantage.mean()) / advantage.std().clamp_min(1e-6))
        for _ in range(cfg.onpolicy.epochs):
            self.learner_step(data, float(advantage.mean()))
        return True

    def learner_step(self, data, advantage_mean: float) -> dict:
        out = self.loss(data)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        norm = clipped_step(self.optimiser, self.nav.network.parameters(), total,
                            self.config.max_grad_norm)
        self.counters["learner_updates"] += 1
        self.add_train_metrics({**out, "grad_norm": torch.tensor(norm),
                                "advantage_mean": torch.tensor(advantage_mean)})
        return out

    # -- evaluation and checkpoints ---------------------------------------------------------
    def make_agent(self) -> RecurrentAgent:
        return RecurrentAgent(self.nav, greedy=self.config.eval.greedy)

    def extra_columns(self) -> dict:
        return {"depth_coef": self.config.loss.depth_coef}

    def state(self) -> dict:
        return {"network": self.nav.network.state_dict()}

    def load_state(self, state: dict) -> None:
        self.nav.network.load_state_dict(state["network"])
