"""The imitation family's one training loop (seed 000 Figure 3): MinDagger and its peers.

Algorithms differ only by configuration -- the nodes' schedule and the dataset's write filter
(:data:`ALGORITHM_PARTS`) -- never by a copy of the loop. Reading order:

1. build: network, optimiser, NLL loss, dataset (reopened on resume), mixture policy, nodes;
2. loop until the budget ends: check the nodes, one learner update on a dataset sample,
   push weights every ``updates_per_push`` updates, evaluate every ``eval_every_minutes``;
3. final evaluation, checkpoint, shutdown (also on Ctrl-C or a node failure).
"""

from __future__ import annotations

import functools
import math
import time

import torch

import envs
from collectors import KeepAll, MixturePolicy, algorithm_parts, make_agent_nodes, make_dataset
from collectors.dataset import save_dataset
from losses import NLLLoss, Seed000Net, make_seed000_policy
from pipeline.augment import mirror_half
from pipeline.config import TrainConfig
from pipeline.reporting.progress import Progress
from pipeline.rundir import RunDir

#: algo -> (collectors algorithm, keep every state?): the algorithm-specific region.
ALGORITHM_PARTS = {
    "mindagger": ("mindagger", False),                # alpha = 0.975^t, keep disagreements
    "expert-mindagger": ("expert_mindagger", False),  # alpha = 1, keep disagreements
    "dagger": ("dagger", False),                      # beta-decayed, keep every state
    "active-dagger": ("deep_active_dagger", False),   # entropy-gated, keep uncertain states
    "bc": ("expert_mindagger", True),                 # pi_t drives, keep every state
}


def schedule_and_filter(config: TrainConfig):
    name, keep_all = ALGORITHM_PARTS[config.algo]
    kwargs = {"mindagger": {"decay": config.alpha_decay,
                            "pass_runs": config.alpha_pass_runs or None},
              "dagger": {"beta0": config.beta0, "gamma": config.beta_decay},
              "deep_active_dagger": {"threshold": config.entropy_threshold}}.get(name, {})
    schedule, write_filter = algorithm_parts(name, **kwargs)
    return schedule, (KeepAll(max_nodes=schedule.max_nodes) if keep_all else write_filter)


class ImitationTrainer:
    """Builds the parts of a run and trains until its budget is spent."""

    def __init__(self, run: RunDir):
        self.run, self.config = run, run.config
        cfg = self.config
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(cfg.learner_threads)
        self.net = Seed000Net(cfg.observed_size, dropout=cfg.dropout)
        self.loss = NLLLoss(make_seed000_policy(self.net))
        optimiser = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD}[cfg.optimizer]
        self.optimiser = optimiser(self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.schedule, write_filter = schedule_and_filter(cfg)
        self.dataset = make_dataset(run.path, cfg.observed_size, write_filter=write_filter,
                                    capacity=cfg.capacity, seed=cfg.seed)
        self.counters = {"learner_updates": 0, "wall_seconds": 0.0, "evaluations": 0}
        self._train_sums: dict = {}
        self._augment_rng = torch.Generator().manual_seed(cfg.seed)
        self._restore()
        self.policy = MixturePolicy(self.net, self.schedule, seed=cfg.seed,
                                    speed=cfg.speed_action, no_reversal=cfg.no_reversal)
        self.logger = run.make_logger()

    def _restore(self) -> None:
        state = self.run.load_checkpoint()
        if state is None:
            return
        self.net.load_state_dict(state["net"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.schedule.load_state_dict(state["schedule"])
        self.counters.update(state["counters"])

    def checkpoint(self) -> None:
        """Save the dataset cursor first, then network, optimiser, schedule, counters."""
        save_dataset(self.dataset)
        self.run.save_checkpoint({"net": self.net.state_dict(),
                                  "optimiser": self.optimiser.state_dict(),
                                  "schedule": self.schedule.state_dict(),
                                  "counters": dict(self.counters),
                                  "dataset_size": len(self.dataset)})

    # -- the loop ---------------------------------------------------------------------------
    def train(self) -> dict:
        cfg = self.config
        env_factory = functools.partial(envs.make_env, suite=cfg.train_suite,
                                        textures=cfg.textures, **cfg.env_options())
        nodes = make_agent_nodes(env_factory, self.policy, self.dataset, num_nodes=cfg.nodes,
                                 seed=cfg.seed + self.counters["evaluations"])
        progress = Progress(self, enabled=cfg.progress)
        self._session_start = time.monotonic()
        self._last_eval = self._session_start
        result = {}
        try:
            nodes.start()
            while not self.budget_spent():
                nodes.check()
                if len(self.dataset) < cfg.min_dataset:
                    time.sleep(0.1)
                else:
                    self.learner_step()
                    if self.counters["learner_updates"] % cfg.updates_per_push == 0:
                        nodes.update_policy_weights_()
                if time.monotonic() - self._last_eval >= 60 * cfg.eval_every_minutes:
                    result = self.evaluate_and_log(nodes)
                progress.update(nodes, result)
            result = self.evaluate_and_log(nodes)
        finally:
            progress.close()
            nodes.shutdown()
            self.checkpoint()
        return result

    def learner_step(self) -> dict:
        self.net.train()
        batch = self.dataset.sample(self.config.batch_size)
        if self.config.mirror:
            mirror_half(batch, self._augment_rng)
        out = self.loss(batch)
        for group in self.optimiser.param_groups:
            group["lr"] = self.learning_rate()
        self.optimiser.zero_grad(set_to_none=True)
        out["loss_nll"].backward()
        self.optimiser.step()
        self.counters["learner_updates"] += 1
        for key in ("loss_nll", "accuracy"):  # running means since the last evaluation
            self._train_sums[key] = self._train_sums.get(key, 0.0) + float(out[key].detach())
        self._train_sums["n"] = self._train_sums.get("n", 0) + 1
        return out

    def _train_means(self) -> dict:
        n = max(self._train_sums.get("n", 0), 1)
        means = {f"train_{key}": self._train_sums.get(key, float("nan")) / n
                 for key in ("loss_nll", "accuracy")}
        self._train_sums = {}
        return means

    def elapsed(self) -> float:
        return self.counters["wall_seconds"] + time.monotonic() - self._session_start

    def agent_runs(self) -> int:
        return int(self.schedule.runs.sum())

    def budget_fraction(self) -> float:
        """How much of the budget is spent, in [0, 1]: the largest share over the budgets set."""
        cfg = self.config
        shares = [self.elapsed() / (60 * cfg.minutes) if cfg.minutes else 0.0,
                  self.agent_runs() / cfg.agent_runs if cfg.agent_runs else 0.0,
                  self.counters["learner_updates"] / cfg.learner_updates
                  if cfg.learner_updates else 0.0]
        return min(1.0, max(shares))

    def budget_spent(self) -> bool:
        return self.budget_fraction() >= 1.0

    def learning_rate(self) -> float:
        """Cosine decay from ``lr`` to ``lr * lr_final`` over the budget."""
        cfg = self.config
        cosine = 0.5 * (1.0 + math.cos(math.pi * self.budget_fraction()))
        return cfg.lr * (cfg.lr_final + (1.0 - cfg.lr_final) * cosine)

    # -- evaluation -------------------------------------------------------------------------
    def evaluate_and_log(self, nodes) -> dict:
        from pipeline.reporting import figures
        from pipeline.evaluate import evaluate

        cfg = self.config
        index = self.counters["evaluations"]
        video = self.run.path / "videos" / f"eval-{index:03d}.mp4" if cfg.video else None
        layouts = range(cfg.eval_layouts) if cfg.eval_layouts else None
        metrics = evaluate(self.net, cfg.env_options(), suite=cfg.test_suite,
                           textures=cfg.textures, seed=cfg.seed, layouts=layouts,
                           video_path=video, no_reversal=cfg.no_reversal)
        stats = nodes.stats()
        row = {"evaluation": index, "agent_runs": self.agent_runs(),
               "dataset_size": stats["dataset_size"],
               "states_seen": sum(stats["states_seen"] or [0]),
               "learner_updates": self.counters["learner_updates"],
               "wall_seconds": round(self.elapsed(), 1), **self._train_means(),
               **{k: float(v) for k, v in metrics.items()}}
        figures.write_metrics_row(self.run.metrics_csv, row)
        for key, value in row.items():
            self.logger.log_scalar(f"eval/{key}", value, step=self.counters["learner_updates"])
        figures.draw_run_figures(self.run.metrics_csv, self.run.path / "figures")
        self.counters["evaluations"] = index + 1
        self.counters["wall_seconds"] = self.elapsed()
        self._session_start = time.monotonic()
        self.checkpoint()
        self._last_eval = time.monotonic()
        return row
