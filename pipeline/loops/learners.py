"""The update rules of the reinforcement-learning family: the algorithm-specific region of
:func:`pipeline.loops.rl.train`, chosen by the algorithm row's ``loss``.

A learner owns its network, loss and optimiser. :meth:`learn` takes one worker batch and
returns the training scalars of the updates it made (``None`` when it only stored the batch);
:meth:`state` / :meth:`load_state` are its part of the checkpoint (plain data). Every step goes
through :func:`pipeline.runs.safety.guarded_step` (clipped to ``optim.max_grad_norm``): a batch with a
non-finite loss or gradient stops the run or, with ``optim.nonfinite=skip``, is dropped.

* :class:`DQNLearner` (``dqn``, seed 002): the batch goes into the frame-once replay; after
  ``replay.min_size`` transitions, ``replay.updates_per_batch`` TD steps on uniform samples
  (n-step, double DQN), target updates, and epsilon decayed linearly with the frames.
* :class:`NoLearner` (``none``: the random walk) updates nothing.
* :class:`ActorCriticLearner` (``ppo-depth`` / ``a2c-depth``, seed 003): every
  ``onpolicy.batches`` unrolls, GAE, a standardised advantage and ``onpolicy.epochs`` steps on
  clipped PPO (or A2C) + entropy + value + ``depth_coef`` * (CE(D1) + CE(D2)).
"""

from __future__ import annotations

import torch

from pipeline.build import networks, parts
from pipeline.config.algorithms import algorithm
from pipeline.runs.safety import check_space, guarded_step


class DQNLearner:
    """Off-policy: replay, TD updates, target network, epsilon schedule."""

    TRAIN_KEYS = ("loss", "grad_norm", "td_error")

    def __init__(self, cfg, harness, run_path):
        from collectors.frame_replay import FrameReplay
        from losses import make_dqn_loss, make_target_updater

        self.cfg, self.h = cfg, harness
        self.network = networks.build_network(*networks.network_spec(cfg))
        networks.init_network(cfg, self.network)  # e.g. a FENet trunk, frozen
        self.network = self.network.to(harness.device)
        self.loss = make_dqn_loss(self.network, gamma=cfg.loss.gamma,
                                  double_dqn=cfg.loss.double_dqn, loss_function=cfg.loss.function)
        self.updater = make_target_updater(self.loss, mode=cfg.target_net.mode,
                                           interval=cfg.target_net.interval, tau=cfg.target_net.tau)
        self.optimiser = parts.make_optimiser(cfg, self.network.parameters())
        key, shape, dtype = networks.observation_spec(cfg)
        self.replay = FrameReplay(run_path / "replay", shape, cfg.replay.capacity,
                                  seed=cfg.seed, key=key, dtype=dtype)
        self.run_path = run_path
        self._egreedy = None

    def attach(self, policy) -> None:
        """The nodes' policy: its epsilon module follows :meth:`epsilon`."""
        self._egreedy = policy.module[-1]
        self._egreedy.eps.fill_(self.epsilon())

    def epsilon(self) -> float:
        """Linear decay with the frames collected (exact on resume)."""
        e = self.cfg.explore
        done = min(self.h.counters["frames"] / e.eps_frames, 1.0)
        return e.eps_init + (e.eps_end - e.eps_init) * done

    def learn(self, batch) -> list[dict]:
        cfg = self.cfg
        # a memmap write on a full disk would kill this process (SIGBUS): stop cleanly first
        check_space(self.run_path, 2 * batch.numel() * (self.replay.frame_bytes + 64) + 2**20,
                    "before writing to the replay")
        self.replay.extend(batch)
        self._egreedy.eps.fill_(self.epsilon())
        out = []
        if len(self.replay) >= cfg.replay.min_size:
            for _ in range(cfg.replay.updates_per_batch):
                scalars = self.update()
                out += [scalars] if scalars is not None else []
                if self.h.budget_fraction() >= 1.0:
                    break
        return out  # epsilon changed at least: the loop pushes it with the weights

    def update(self) -> dict | None:
        """One TD step; None when the batch was non-finite and skipped."""
        cfg = self.cfg
        self.network.train()
        sample = self.replay.sample(cfg.optim.batch_size, gamma=cfg.loss.gamma,
                                    n_steps=cfg.loss.n_steps).to(self.h.device)
        out = self.loss(sample)
        self.h.apply_learning_rate(self.optimiser)
        norm = guarded_step(self.h.nonfinite, self.optimiser, self.network.parameters(),
                            out["loss"], cfg.optim.max_grad_norm)
        if norm is None:
            return None
        self.updater.step()
        self.h.counters["learner_updates"] += 1
        return {"loss": out["loss"], "grad_norm": norm, "td_error": sample.get("td_error")}

    def columns(self) -> dict:
        return {"epsilon": self.epsilon(), "replay_size": len(self.replay),
                "replay_bytes_per_transition": self.replay.bytes_per_transition(),
                "frame_bytes": self.replay.frame_bytes}

    def state(self) -> dict:
        self.replay.save()  # the cursor first: the frames are already on disk
        return {"loss": self.loss.state_dict(), "replay_written": self.replay.written,
                "updater_counter": getattr(self.updater, "counter", 0)}

    def load_state(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        if hasattr(self.updater, "counter"):
            self.updater.counter = state["updater_counter"]


class ActorCriticLearner:
    """On-policy: stacked worker unrolls, GAE, PPO or A2C with the depth auxiliaries."""

    TRAIN_KEYS = ("loss_objective", "loss_critic", "loss_entropy", "loss_depth1", "loss_depth2",
                  "entropy", "grad_norm", "advantage_mean")

    def __init__(self, cfg, harness, run_path):
        from losses import A2CDepthLoss, PPODepthLoss

        self.cfg, self.h, c = cfg, harness, cfg.loss
        self.network = networks.build_network(*networks.network_spec(cfg)).to(harness.device)
        core = parts.nav_policy(self.network).module[0]
        kwargs = dict(value_network=core, lambda_depth1=c.depth_coef, lambda_depth2=c.depth_coef,
                      gamma=c.gamma, lmbda=c.gae_lambda, entropy_coeff=c.entropy_coef,
                      critic_coeff=c.critic_coef)
        if algorithm(cfg.algo).loss == "ppo-depth":
            self.loss = PPODepthLoss(self.network, clip_epsilon=c.clip_epsilon, **kwargs)
        else:
            self.loss = A2CDepthLoss(self.network, **kwargs)
        self.optimiser = parts.make_optimiser(cfg, self.network.parameters())
        self._drop = [k for k in self.network.out_keys if isinstance(k, str)]
        self._unrolls: list = []

    def attach(self, policy) -> None:
        """Nothing to follow: the nodes sample the policy with the weights they have."""

    def learn(self, batch) -> list[dict] | None:
        cfg = self.cfg
        self._unrolls.append(batch.exclude(*self._drop).unsqueeze(0).to(self.h.device))
        if len(self._unrolls) < cfg.onpolicy.batches:
            return None
        data = torch.cat(self._unrolls, 0).refine_names(..., "time")  # [unrolls, T]
        self._unrolls = []
        self.loss.compute_advantage(data)
        advantage = data.get("advantage")
        if cfg.loss.normalize_advantage and advantage.numel() > 1:
            data.set("advantage", (advantage - advantage.mean()) / advantage.std().clamp_min(1e-6))
        mean, out = float(advantage.mean()), []
        for _ in range(cfg.onpolicy.epochs):
            scalars = self.update(data)
            out += [{**scalars, "advantage_mean": mean}] if scalars is not None else []
            if self.h.budget_fraction() >= 1.0:
                break
        return out

    def update(self, data) -> dict | None:
        """One epoch's step; None when the batch was non-finite and skipped."""
        out = self.loss(data)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        self.h.apply_learning_rate(self.optimiser)
        norm = guarded_step(self.h.nonfinite, self.optimiser, self.network.parameters(), total,
                            self.cfg.optim.max_grad_norm)
        if norm is None:
            return None
        self.h.counters["learner_updates"] += 1
        return {**{k: out[k] for k in self.TRAIN_KEYS if k in out}, "grad_norm": norm}

    def columns(self) -> dict:
        return {"depth_coef": self.cfg.loss.depth_coef}

    def state(self) -> dict:
        return {}

    def load_state(self, state: dict) -> None:
        pass


class NoLearner:
    """The random walk (``target-random``): the nodes act with the network as it is and
    nothing is updated; the run's frames, training episodes and evaluations are its figures."""

    TRAIN_KEYS = ()

    def __init__(self, cfg, harness, run_path):
        self.network = networks.build_network(*networks.network_spec(cfg)).to(harness.device)
        self.optimiser = parts.make_optimiser(cfg, self.network.parameters())  # never steps

    def attach(self, policy) -> None:
        pass

    def learn(self, batch) -> None:
        return None

    def columns(self) -> dict:
        return {}

    def state(self) -> dict:
        return {}

    def load_state(self, state: dict) -> None:
        pass


#: The algorithm row's ``loss`` -> its learner.
LEARNERS = {"dqn": DQNLearner, "ppo-depth": ActorCriticLearner, "a2c-depth": ActorCriticLearner,
            "none": NoLearner}
