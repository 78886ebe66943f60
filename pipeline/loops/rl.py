"""The reinforcement-learning family's one loop: DQN (seed 002), PPO and A3C (seed 003).

The algorithm row's ``loss`` picks the update rule (:data:`pipeline.loops.learners.LEARNERS`); the
loop is the same for all three. Reading order of :func:`train`:

1. build: a wire-dqn-ef run's FENet (:func:`pipeline.worlds.buzzwire.fenet.prepare_fenet`, before the
   budget), the learner (network, loss, optimiser; DQN's replay), restore, the nodes' policy on
   an acting copy of the network, the collector workers (:class:`collectors.rl_nodes.RLNodes`);
2. for each worker batch: log finished training episodes (``episodes.csv``), count frames,
   record the policy lag, ``learner.learn(batch)``; when it updated, push the weights;
   ``h.step``; stop when the budget is spent (also while no batch comes: the loop looks at
   the budget every ``WAIT_SECONDS``, and the nodes' watchdog reports a dead or hung worker);
3. the harness ends the session: final evaluation, worker shutdown, checkpoint.
"""

from __future__ import annotations

import math
import time

import torch

from pipeline.build import parts
from pipeline.config.algorithms import algorithm
from pipeline.loops.harness import Harness
from pipeline.loops.learners import LEARNERS
from pipeline.reporting.episodes import EpisodeLog
from pipeline.runs.rundir import RunDir
from pipeline.worlds import hooks

#: While no worker batch comes, the loop looks at its budget this often (seconds).
WAIT_SECONDS = 1.0


def train(run: RunDir) -> dict:
    """Train the run's reinforcement-learning algorithm until its budget is spent."""
    hooks(run.config).before_budget(run, print)  # e.g. a wire-dqn-ef run's own FENet
    cfg, h = run.config, Harness(run)
    learner = LEARNERS[algorithm(cfg.algo).loss](cfg, h, run.path)
    loop_state = h.restore(learner.network, learner.optimiser)
    if loop_state is not None:
        learner.load_state(loop_state)
    acting = h.acting_copy(learner.network)
    policy = parts.PolicyFactory(cfg, "nodes").wrap(acting)
    learner.attach(policy)
    nodes = parts.rl_nodes(cfg, policy, seed=cfg.seed + 1000 * h.counters["evaluations"],
                           run_dir=run.path)
    episodes = EpisodeLog(run.path / "episodes.csv")
    lags, rate = [], {"frames": h.counters["frames"], "time": time.monotonic()}

    def columns() -> dict:
        now, frames = time.monotonic(), h.counters["frames"]
        fps = (frames - rate["frames"]) / max(now - rate["time"], 1e-6)
        rate.update(frames=frames, time=now)
        lag = torch.cat(lags) if lags else torch.zeros(0)
        lags.clear()
        return {"frames": frames, "train_episodes": len(episodes.returns),
                "frames_per_second": round(fps, 1),
                "policy_lag_mean": float(lag.mean()) if lag.numel() else math.nan,
                "policy_lag_max": float(lag.max()) if lag.numel() else math.nan,
                **episodes.window(), "reward_curve_std": episodes.curve_std(),
                **learner.columns()}

    with h.session(nodes, policy, learner.network, learner.optimiser, state=learner.state,
                   columns=columns, train_keys=learner.TRAIN_KEYS):
        for batch in nodes.batches(idle=WAIT_SECONDS):
            if h.done():  # e.g. a resumed run whose budget is already spent
                break
            if batch is None:  # no worker batch for a while (the nodes were checked)
                h.step()
                continue
            episodes.add(batch, h.counters["frames"])
            h.counters["frames"] += batch.numel()
            lags.append(nodes.lag(batch).float())
            # -- the algorithm-specific region: the learner's update rule ---------------------
            updates = learner.learn(batch)
            if updates is not None:
                h.sync(acting, learner.network)
                nodes.update_policy_weights_()
                h.pushed()
            for scalars in updates or [None]:
                h.step(scalars)
            if h.done():
                break
    episodes.reset_partials()
    return h.last_row
