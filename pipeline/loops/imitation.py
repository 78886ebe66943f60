"""The imitation family's one loop (seed 000 Figure 3): MinDagger, DAgger, Deep Active DAgger,
Expert MinDagger and behaviour cloning.

Algorithms differ only by the parts their row in :data:`pipeline.config.algorithms.ALGORITHMS` names
— the nodes' schedule and the dataset's write filter — never by a copy of this loop. Reading
order of :func:`train`:

1. build: network, optimiser, NLL loss, dataset (reopened on resume), mixture policy, nodes;
2. until the budget is spent: check the nodes, one learner update on a dataset sample (cosine
   learning rate; a non-finite loss or gradient never steps: :func:`pipeline.runs.safety.guarded_step`),
   push the weights every ``optim.updates_per_push`` updates, ``h.step``; after
   ``nodes.collect_fraction`` of the budget the nodes stop and the learner trains on the
   aggregated dataset alone;
3. the harness ends the session: final evaluation, node shutdown, checkpoint.
"""

from __future__ import annotations

import torch

from collectors import make_dataset
from collectors.dataset import dataset_runs, label_shares, save_dataset
from collectors.store import DatasetStateError
from losses import NLLLoss
from pipeline.build import networks, parts
from pipeline.build.augment import colour_jitter, mirror_half, random_shift
from pipeline.config.errors import ConfigError
from pipeline.loops.harness import Harness
from pipeline.runs.rundir import RunDir
from pipeline.runs.safety import guarded_step


def train(run: RunDir) -> dict:
    """Train the run's imitation algorithm until its budget is spent; the last metrics row."""
    cfg, h = run.config, Harness(run)
    kind, options = networks.network_spec(cfg)
    net = networks.build_network(kind, options).to(h.device)
    loss = NLLLoss(networks.network_module(kind, net))
    optimiser = parts.make_optimiser(cfg, net.parameters())
    schedule, write_filter = parts.schedule_and_filter(cfg)
    loop_state = h.restore(net, optimiser)
    if loop_state is not None:
        schedule.load_state_dict(loop_state["schedule"])
    dataset = _open_dataset(cfg, run, write_filter, loop_state)
    # after a kill -9 the dataset holds runs finished after the checkpoint: count them too
    schedule.runs.copy_(torch.maximum(schedule.runs, dataset_runs(dataset)))
    acting = h.acting_copy(net)
    policy = parts.PolicyFactory(cfg, "nodes", schedule).wrap(acting)
    nodes = parts.agent_nodes(cfg, policy, dataset, seed=cfg.seed + h.counters["evaluations"])
    augment_rng = torch.Generator().manual_seed(cfg.seed)
    views = ("pixels", "target") if parts.stores_target(cfg) else "pixels"

    def state() -> dict:
        save_dataset(dataset)  # the cursor first: the states are already on disk
        return {"schedule": schedule.state_dict(), "dataset_size": len(dataset)}

    def columns() -> dict:
        stats = nodes.stats()
        return {"agent_runs": h.counters["agent_runs"], "dataset_size": stats["dataset_size"],
                "states_seen": sum(stats["states_seen"] or [0]), **label_shares(dataset),
                **keep_rates(stats)}

    last = {"seen": [0] * cfg.nodes.count, "kept": [0] * cfg.nodes.count}

    def keep_rates(stats) -> dict:
        """Per node, the share of the states seen since the last row that the dataset kept
        (MinDagger: the disagreement rate; NaN for a node that saw none)."""
        seen, kept = stats["states_seen"] or last["seen"], stats["states_kept"] or last["kept"]
        rates = {f"keep_rate_node{i}": (k - pk) / (s - ps) if s > ps else float("nan")
                 for i, (s, k, ps, pk) in enumerate(zip(seen, kept, last["seen"], last["kept"]))}
        last.update(seen=list(seen), kept=list(kept))
        return rates

    with h.session(nodes, policy, net, optimiser, state=state, columns=columns,
                   train_keys=("loss_nll", "accuracy", "lr")):
        while not h.done():
            if (nodes.collecting and h.budget_fraction() >= cfg.nodes.collect_fraction
                    and len(dataset) >= cfg.replay.min_size):
                nodes.shutdown()  # the rest of the budget trains on the aggregated dataset
            nodes.check(h.counters["learner_updates"])  # reproducible mode: the nodes' turn
            h.counters["agent_runs"] = int(schedule.runs.sum())
            if len(dataset) < cfg.replay.min_size:
                nodes.wait()
                h.step()
                continue
            # -- the learner update ----------------------------------------------------------
            net.train()
            batch = dataset.sample(cfg.optim.batch_size).to(h.device)
            if cfg.net.mirror:  # the target view too: a mirrored scene holds a mirrored target
                mirror_half(batch, augment_rng, pixels_key=views)
            random_shift(batch, cfg.net.shift, augment_rng)
            colour_jitter(batch, cfg.net.jitter, augment_rng)
            out = loss(batch)
            lr = h.apply_learning_rate(optimiser)
            if guarded_step(h.nonfinite, optimiser, net.parameters(), out["loss_nll"]) is None:
                h.step()  # a non-finite batch skipped (optim.nonfinite=skip)
                continue
            h.counters["learner_updates"] += 1
            if h.counters["learner_updates"] % cfg.optim.updates_per_push == 0 and nodes.collecting:
                h.sync(acting, net)
                nodes.update_policy_weights_()
                h.pushed()
            h.step({"loss_nll": out["loss_nll"], "accuracy": out["accuracy"], "lr": lr})
    return h.last_row


def _open_dataset(cfg, run: RunDir, write_filter, loop_state: dict | None):
    """The run's dataset, reopened on resume; a missing or damaged state file is a
    :class:`~pipeline.config.errors.ConfigError` naming it (never an empty dataset)."""
    try:
        return make_dataset(run.path, cfg.observed_size, write_filter=write_filter,
                            capacity=cfg.replay.capacity, seed=cfg.seed,
                            **parts.dataset_columns(cfg),
                            expected_size=(loop_state or {}).get("dataset_size", 0))
    except DatasetStateError as err:
        raise ConfigError(f"resume: {err}") from None
