"""``ALGO=dqn``: vision-based DQN (seed 002 §2.2.1, §4.2, §4.4) on the project's collectors.

Two worker processes drive epsilon-greedy copies of the Q-network (seed 000's trunk, TorchRL
``QValueActor`` + ``EGreedyModule``); every worker batch goes into the frame-once replay
memory (:class:`collectors.frame_replay.FrameReplay`), then the learner takes
``replay.updates_per_batch`` TD steps on uniform samples (optionally n-step, double DQN),
updates the target network (hard every ``target.interval`` steps, or soft) and pushes the
weights -- epsilon included, so the workers follow the linear decay of seed 002 (1.0 -> 1e-4
over ``explore.eps_frames`` frames). Rewards: sparse goal/death, or ``world.reward=progress``
(+ ``world.progress_scale`` per metre of geodesic progress: the arc-length reward of seed
002 §4.4.1 with the maze's shortest path as the wire).
"""

from __future__ import annotations

import torch

from losses import Seed000Net, make_dqn_loss, make_egreedy_policy, make_q_network
from losses import make_target_updater
from pipeline.evaluate import NetAgent
from collectors.frame_replay import FrameReplay
from pipeline.rl_common import RLTrainer, clipped_step, make_optimiser
from collectors.rl_nodes import EvalModePolicy


class DQNTrainer(RLTrainer):
    """The off-policy trainer (see the module docstring)."""

    LOSS_KEYS = ("loss", "grad_norm", "td_error")

    def build(self) -> None:
        cfg = self.config
        self.qnet = make_q_network(in_hw=cfg.observed_size, dropout=0.0)
        self.net = next(m for m in self.qnet.modules() if isinstance(m, Seed000Net))
        self.loss = make_dqn_loss(self.qnet, gamma=cfg.loss.gamma, double_dqn=cfg.loss.double_dqn,
                                  loss_function=cfg.loss.function)
        self.updater = make_target_updater(self.loss, mode=cfg.target.mode,
                                           interval=cfg.target.interval, tau=cfg.target.tau)
        self.optimiser = make_optimiser(cfg, self.qnet.parameters())
        e = cfg.explore
        policy = make_egreedy_policy(self.qnet, eps_init=e.eps_init, eps_end=e.eps_end,
                                     annealing_num_steps=e.eps_frames)
        self.egreedy = policy[-1]
        self.acting_policy = EvalModePolicy(policy)
        self.replay = FrameReplay(self.run.path / "replay", cfg.observed_size,
                                  cfg.replay.capacity, seed=cfg.seed)

    def epsilon(self) -> float:
        """Linear decay with the frames collected (exact on resume)."""
        e = self.config.explore
        done = min(self.counters["frames"] / e.eps_frames, 1.0)
        return e.eps_init + (e.eps_end - e.eps_init) * done

    # -- the algorithm-specific region ------------------------------------------------------
    def learn(self, batch) -> bool:
        cfg = self.config
        self.replay.extend(batch)
        self.egreedy.eps.fill_(self.epsilon())
        if len(self.replay) >= cfg.replay.min_size:
            for _ in range(cfg.replay.updates_per_batch):
                self.learner_step()
                if cfg.learner_updates and self.counters["learner_updates"] >= cfg.learner_updates:
                    break
        return True  # epsilon changed at least: push it with the weights

    def learner_step(self) -> dict:
        cfg = self.config
        self.qnet.train()
        sample = self.replay.sample(cfg.replay.batch_size, gamma=cfg.loss.gamma,
                                    n_steps=cfg.loss.n_steps)
        out = self.loss(sample)
        norm = clipped_step(self.optimiser, self.qnet.parameters(), out["loss"],
                            cfg.max_grad_norm)
        self.updater.step()
        self.counters["learner_updates"] += 1
        self.add_train_metrics({"loss": out["loss"], "grad_norm": torch.tensor(norm),
                                "td_error": sample.get("td_error")})  # written by DQNLoss
        return out

    # -- evaluation and checkpoints ---------------------------------------------------------
    def make_agent(self):
        return NetAgent(self.net)  # greedy on the Q-values

    def extra_columns(self) -> dict:
        return {"epsilon": self.epsilon(), "replay_size": len(self.replay),
                "replay_bytes_per_transition": self.replay.bytes_per_transition(),
                "frame_bytes": self.replay.frame_bytes}

    def checkpoint(self) -> None:
        self.replay.save()  # the cursor first: the frames are already on disk
        super().checkpoint()

    def state(self) -> dict:
        return {"loss": self.loss.state_dict(),
                "updater_counter": getattr(self.updater, "counter", 0),
                "replay_written": self.replay.written}

    def load_state(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        if hasattr(self.updater, "counter"):
            self.updater.counter = state["updater_counter"]
        self.egreedy.eps.fill_(self.epsilon())
