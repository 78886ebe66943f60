"""What the reinforcement-learning trainers share: env factory, episode log, the loop.

:class:`RLTrainer` is the one loop of the family; :class:`pipeline.dqn.DQNTrainer` and
:class:`pipeline.actor_critic.ActorCriticTrainer` fill in its algorithm-specific region
(:meth:`RLTrainer.learn`, called with every worker batch) and their networks. Reading order
of :meth:`RLTrainer.train`:

1. start the collector workers (:class:`collectors.rl_nodes.RLNodes`) with the acting policy;
2. for each worker batch: count frames, log finished episodes (``episodes.csv``), record the
   policy lag, ``learn(batch)`` and push the weights when it updated, evaluate every
   ``eval.every_minutes``; stop when the budget is spent;
3. final evaluation, shutdown, checkpoint (also on Ctrl-C or a worker failure).

The run directory, logger, checkpoints, held-out evaluation, metrics.csv and figures are the
imitation pipeline's (:mod:`pipeline.rundir`, :mod:`pipeline.evaluate`, :mod:`pipeline.reporting.figures`).
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

import envs
from pipeline.reporting import figures
from pipeline.reporting.progress import Progress
from collectors.rl_nodes import RLNodes
from pipeline.rundir import RunDir

#: Evaluation episodes are seeded from here (+ run seed), apart from the workers' seeds.
EVAL_SEED = 10_000


def make_optimiser(config, parameters) -> torch.optim.Optimizer:
    """``config.optimizer`` ('adam' or 'rmsprop', as A3C used) at ``config.lr``."""
    kind = {"adam": torch.optim.Adam, "rmsprop": torch.optim.RMSprop}[config.optimizer]
    return kind(parameters, lr=config.lr)


def clipped_step(optimiser, parameters, loss: torch.Tensor, max_norm: float) -> float:
    """Backward, clip the gradient norm, step; returns the norm before clipping."""
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    norm = torch.nn.utils.clip_grad_norm_(parameters, max_norm)
    optimiser.step()
    return float(norm)


class NavEnvFactory:
    """Picklable env factory for the workers: ``envs.make_env`` + optional transforms.

    Args:
        suite, textures: the training layouts and textures.
        env_options: NavConfig options (``RLConfig.env_options()``).
        transforms: a picklable callable returning the transforms to append (or ``None``).
    """

    def __init__(self, suite: str, textures: str, env_options: dict, transforms=None):
        self.suite, self.textures = suite, textures
        self.env_options, self.transforms = dict(env_options), transforms

    def __call__(self, seed: int | None = None):
        env = envs.make_env(seed=seed, suite=self.suite, textures=self.textures,
                            **self.env_options)
        return env if self.transforms is None else env.append_transform(self.transforms())


class EpisodeLog:
    """Training episodes from worker batches: returns, lengths, success; ``episodes.csv``.

    Sums rewards per worker across its batches; every finished episode appends a row
    (``frames`` collected so far, ``node``, ``return``, ``length``, ``success``). ``window()``
    summarises the episodes since its last call; ``curve_std()`` is the standard deviation
    of the whole episode-reward curve (seed 003 Table 2).
    """

    def __init__(self, path):
        self.path = path
        self.returns: list[float] = []
        self._window: list[tuple[float, int, bool]] = []
        self._partial: dict[int, list[float]] = {}
        if path.exists():  # a resumed run: the curve so far is on disk
            self.returns = [float(r) for r in figures.read_metrics(path).get("return", [])]

    def add(self, batch, frames_before: int) -> None:
        node = int(batch.get("node_id")[0])
        reward = batch.get(("next", "reward")).reshape(-1).tolist()
        done = batch.get(("next", "done")).reshape(-1).tolist()
        success = batch.get(("next", "success")).reshape(-1).tolist()
        total, length = self._partial.get(node, [0.0, 0])
        for t, (r, d, s) in enumerate(zip(reward, done, success)):
            total, length = total + r, length + 1
            if d:
                self._finish(frames_before + t + 1, node, total, length, bool(s))
                total, length = 0.0, 0
        self._partial[node] = [total, length]

    def _finish(self, frames, node, total, length, success) -> None:
        self.returns.append(total)
        self._window.append((total, length, success))
        figures.write_metrics_row(self.path, {"frames": frames, "node": node, "return": total,
                                              "length": length, "success": int(success)})

    def window(self) -> dict:
        """Mean return, success and length of the episodes finished since the last call."""
        rows, self._window = self._window, []
        mean = (lambda i: float(np.mean([r[i] for r in rows]))) if rows else (lambda i: math.nan)
        return {"train_episodes_window": len(rows), "train_return": mean(0),
                "train_success": mean(2), "train_episode_length": mean(1)}

    def curve_std(self) -> float:
        return float(np.std(self.returns)) if self.returns else math.nan

    def reset_partials(self) -> None:
        """Workers restart their episodes on resume: drop the unfinished sums."""
        self._partial = {}


class RLTrainer:
    """The reinforcement-learning loop; subclasses build the networks and ``learn``."""

    #: Columns of the training-loss means logged at each evaluation (subclasses set them).
    LOSS_KEYS: tuple[str, ...] = ()

    def __init__(self, run: RunDir):
        self.run, self.config = run, run.config
        torch.manual_seed(self.config.seed)
        torch.set_num_threads(self.config.learner_threads)
        self.counters = {"frames": 0, "learner_updates": 0, "weight_pushes": 0,
                         "wall_seconds": 0.0, "evaluations": 0, "frames_to_50pct": math.nan}
        self.episodes = EpisodeLog(run.path / "episodes.csv")
        self._sums: dict = {}
        self._lags: list[torch.Tensor] = []
        self.build()
        self._restore()
        self.logger = run.make_logger()

    # -- to fill in ---------------------------------------------------------------------------
    def build(self) -> None:
        """Networks, loss, optimiser, ``self.acting_policy`` (what the workers run)."""
        raise NotImplementedError

    def env_transforms(self):
        """A picklable callable returning transforms for the workers' envs, or None."""
        return None

    def learn(self, batch) -> bool:
        """The algorithm-specific region: use a worker batch; True if the weights changed."""
        raise NotImplementedError

    def make_agent(self):
        """The evaluation agent (see :func:`pipeline.evaluate.evaluate_agent`)."""
        raise NotImplementedError

    def state(self) -> dict:
        return {}

    def load_state(self, state: dict) -> None:
        pass

    def extra_columns(self) -> dict:
        return {}

    # -- checkpoints ------------------------------------------------------------------------
    def _restore(self) -> None:
        state = self.run.load_checkpoint()
        if state is None:
            return
        self.optimiser.load_state_dict(state["optimiser"])
        self.counters.update(state["counters"])
        self.load_state(state)

    def checkpoint(self) -> None:
        self.run.save_checkpoint({"optimiser": self.optimiser.state_dict(),
                                  "counters": dict(self.counters), **self.state()})

    # -- the loop ---------------------------------------------------------------------------
    def train(self) -> dict:
        cfg = self.config
        factory = NavEnvFactory(cfg.world.train_suite, cfg.world.textures, cfg.env_options(),
                                self.env_transforms())
        nodes = RLNodes(factory, self.acting_policy, num_nodes=cfg.nodes,
                        seed=cfg.seed + 1000 * self.counters["evaluations"],
                        run_dir=self.run.path, frames_per_batch=cfg.frames_per_batch)
        progress = Progress(self, enabled=cfg.progress)
        self._session_start = self._last_eval = time.monotonic()
        self._rate_frames, result = self.counters["frames"], {}
        try:
            for batch in nodes.start().batches():
                self.episodes.add(batch, self.counters["frames"])
                self.counters["frames"] += batch.numel()
                self._lags.append(nodes.lag(batch).float())
                if self.learn(batch):
                    nodes.update_policy_weights_()
                    self.counters["weight_pushes"] += 1
                if time.monotonic() - self._last_eval >= 60 * cfg.eval.every_minutes:
                    result = self.evaluate_and_log()
                progress.update(nodes, result)
                if self.budget_spent():
                    break
            result = self.evaluate_and_log()
        finally:
            progress.close()
            nodes.shutdown()
            self.episodes.reset_partials()
            self.checkpoint()
        return result

    def add_train_metrics(self, out: dict) -> None:
        """Accumulate running means of the loss terms since the last evaluation."""
        for key in self.LOSS_KEYS:
            if key in out:
                self._sums[key] = self._sums.get(key, 0.0) + float(out[key].detach().mean())
        self._sums["n"] = self._sums.get("n", 0) + 1

    def _train_means(self) -> dict:
        n = max(self._sums.get("n", 0), 1)
        means = {f"train_{k}": self._sums.get(k, math.nan) / n for k in self.LOSS_KEYS}
        self._sums = {}
        return means

    def elapsed(self) -> float:
        return self.counters["wall_seconds"] + time.monotonic() - self._session_start

    def budget_spent(self) -> bool:
        cfg, c = self.config, self.counters
        return bool((cfg.minutes and self.elapsed() >= 60 * cfg.minutes)
                    or (cfg.frames and c["frames"] >= cfg.frames)
                    or (cfg.learner_updates and c["learner_updates"] >= cfg.learner_updates))

    # -- evaluation -------------------------------------------------------------------------
    def _rate(self, eval_started: float) -> float:
        """Frames per wall-clock second collected since the last evaluation (without it)."""
        frames = self.counters["frames"] - self._rate_frames
        self._rate_frames = self.counters["frames"]
        return round(frames / max(eval_started - self._last_eval, 1e-6), 1)

    def _lag_stats(self) -> dict:
        lags, self._lags = (torch.cat(self._lags) if self._lags else torch.zeros(0)), []
        if not lags.numel():
            return {"policy_lag_mean": math.nan, "policy_lag_max": math.nan}
        return {"policy_lag_mean": float(lags.mean()), "policy_lag_max": float(lags.max())}

    def evaluate_and_log(self) -> dict:
        from pipeline.evaluate import evaluate_agent

        cfg, index = self.config, self.counters["evaluations"]
        video = self.run.path / "videos" / f"eval-{index:03d}.mp4" if cfg.eval.video else None
        options = {**cfg.env_options(), "depth": False}
        started = time.monotonic()
        metrics = evaluate_agent(
            self.make_agent(), options, suite=cfg.world.test_suite,
            textures=cfg.world.textures, seed=EVAL_SEED + cfg.seed,
            layouts=range(cfg.eval.layouts) if cfg.eval.layouts else None,
            episodes_per_layout=cfg.eval.episodes, video_path=video)
        if math.isnan(self.counters["frames_to_50pct"]) and metrics["success"] >= 0.5:
            self.counters["frames_to_50pct"] = float(self.counters["frames"])
        row = {"evaluation": index, "frames": self.counters["frames"],
               "frames_to_50pct": self.counters["frames_to_50pct"],
               "train_episodes": len(self.episodes.returns),
               "learner_updates": self.counters["learner_updates"],
               "weight_pushes": self.counters["weight_pushes"],
               "wall_seconds": round(self.elapsed(), 1),
               "eval_seconds": round(time.monotonic() - started, 1),
               "frames_per_second": self._rate(started), **self._lag_stats(),
               **self.episodes.window(), "reward_curve_std": self.episodes.curve_std(),
               **self.extra_columns(), **self._train_means(),
               **{k: float(v) for k, v in metrics.items()}}
        figures.write_metrics_row(self.run.metrics_csv, row)
        for key, value in row.items():
            self.logger.log_scalar(f"eval/{key}", value, step=self.counters["frames"])
        figures.draw_rl_figures(self.run.metrics_csv, self.run.path / "figures",
                                episodes_csv=self.episodes.path)
        self.counters["evaluations"] = index + 1
        self.counters["wall_seconds"] = self.elapsed()
        self._session_start = self._last_eval = time.monotonic()
        self.checkpoint()
        return row
