"""Agent-node and dataset benchmarks (issue "Agent nodes and the MinDagger dataset").

Figures, all at seed 000's 60x160 frames (120x160 rendered, bottom half kept) with the
seed-000 CNN as the learner:

1. collection rate (env steps/s written through ``KeepAll``) with 2 agent nodes vs 1 node,
   same policy, image size and per-worker thread caps (target ratio >= 1.7 on 2 cores);
2. stored bytes per state vs the raw uint8 frame + int64 label (target <= 1.1x);
3. ``sample(64)`` rate of the memmap dataset vs indexing the same columns in plain RAM tensors;
4. median policy-version lag of stored states while the learner trains and pushes weights
   continuously.

Run with ``make bench`` or ``.venv/bin/python benchmarks/bench_collectors.py [--quick]``.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

import envs
from collectors import AgentNodes, KeepAll, MixturePolicy, algorithm_parts, make_dataset
from collectors.dataset import example_record, stored_bytes_per_state
from losses.networks.reactive import Seed000Net

FRAME = (60, 160)
ENV = functools.partial(envs.make_env, family="course", image_size=(120, 160),
                        crop_bottom=True, depth=False, time_limit=5.0)


def collection_rate(num_nodes: int, window: float, root: Path) -> float:
    """Env steps/s of ``num_nodes`` nodes (states of finished runs, all kept)."""
    dataset = make_dataset(root, FRAME, write_filter=KeepAll(), capacity=200_000)
    policy = MixturePolicy(Seed000Net(FRAME), algorithm_parts("dagger")[0], seed=0)
    nodes = AgentNodes(ENV, policy, dataset, num_nodes=num_nodes, seed=0)
    try:
        nodes.start()
        nodes.wait_until(lambda: min(nodes.stats()["states_seen"]) > 0, timeout=120)  # warm
        start, tick = len(dataset), time.perf_counter()
        time.sleep(window)
        return (len(dataset) - start) / (time.perf_counter() - tick)
    finally:
        nodes.shutdown(save=False)


def bytes_per_state(root: Path) -> tuple[int, int, float]:
    dataset = make_dataset(root, FRAME, capacity=10)
    dataset.extend(example_record(FRAME))
    raw = FRAME[0] * FRAME[1] * 3 + 8
    stored = stored_bytes_per_state(dataset)
    return stored, raw, stored / raw


def sample_rates(root: Path, states: int, batches: int) -> tuple[float, float]:
    """samples/s of ``dataset.sample(64)`` and of the same gather from in-RAM tensors."""
    dataset = make_dataset(root, FRAME, capacity=states, seed=0)
    rows = example_record(FRAME).expand(states).clone()
    rows["pixels"] = torch.randint(0, 256, rows["pixels"].shape, dtype=torch.uint8)
    rows["expert_action"] = torch.randint(0, 4, (states,))
    dataset.extend(rows)
    in_ram = rows.clone()
    generator = torch.Generator().manual_seed(0)
    for _ in range(20):  # warm the page cache and allocators
        dataset.sample(64)
    tick = time.perf_counter()
    for _ in range(batches):
        dataset.sample(64)
    memmap_rate = batches * 64 / (time.perf_counter() - tick)
    tick = time.perf_counter()
    for _ in range(batches):
        index = torch.randint(0, states, (64,), generator=generator)
        in_ram[index]
    return memmap_rate, batches * 64 / (time.perf_counter() - tick)


def version_lag(window: float, root: Path) -> tuple[float, float, int, int]:
    """Median/p90 of (learner version - stored policy_version) when each state is stored."""
    schedule, write_filter = algorithm_parts("mindagger")
    dataset = make_dataset(root, FRAME, capacity=200_000, seed=0, write_filter=write_filter)
    learner = Seed000Net(FRAME)
    policy = MixturePolicy(learner, schedule, seed=0)
    nodes = AgentNodes(ENV, policy, dataset, num_nodes=2, seed=1)
    optimiser = torch.optim.SGD(learner.parameters(), lr=1e-3)
    lags, seen = [], 0
    try:
        nodes.start()
        nodes.wait_until(lambda: len(dataset) >= 64, timeout=120)
        end = time.monotonic() + window
        while time.monotonic() < end:
            batch = dataset.sample(64)
            loss = torch.nn.functional.cross_entropy(learner(batch["pixels"]),
                                                     batch["expert_action"])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            nodes.update_policy_weights_()
            size = len(dataset)
            if size > seen:
                lags += (nodes.policy_version - dataset[seen:size]["policy_version"]).tolist()
                seen = size
        return statistics.median(lags), sorted(lags)[int(0.9 * len(lags))], len(lags), \
            nodes.policy_version
    finally:
        nodes.shutdown(save=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter windows (smoke run)")
    args = parser.parse_args()
    window = 4.0 if args.quick else 15.0
    repeats = 1 if args.quick else 2
    print(f"load average before the run: {os.getloadavg()[0]:.2f} (other work on the cores "
          "lowers every figure below)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rates = {1: [], 2: []}
        for repeat in range(repeats):  # interleaved, so both see the same machine load
            for num_nodes in (1, 2):
                rates[num_nodes].append(collection_rate(num_nodes, window,
                                                        tmp / f"rate{num_nodes}-{repeat}"))
        one, two = statistics.mean(rates[1]), statistics.mean(rates[2])
        print(f"collection rate at {FRAME[0]}x{FRAME[1]}: 1 node {one:.1f} steps/s, 2 nodes "
              f"{two:.1f} steps/s, ratio {two / one:.2f} (target >= 1.7; runs "
              f"{[round(r) for r in rates[1]]} / {[round(r) for r in rates[2]]})")
        stored, raw, ratio = bytes_per_state(tmp / "bytes")
        print(f"stored bytes per state: {stored} vs raw frame + label {raw}, ratio {ratio:.4f} "
              "(target <= 1.1)")
        memmap, ram = sample_rates(tmp / "sample", 2_000 if args.quick else 10_000,
                                   50 if args.quick else 300)
        print(f"sample(64) at {FRAME[0]}x{FRAME[1]}: memmap dataset {memmap:.0f} samples/s, "
              f"in-RAM tensors {ram:.0f} samples/s, ratio {memmap / ram:.2f}")
        median, p90, count, pushes = version_lag(window, tmp / "lag")
        print(f"policy-version lag of stored states (learner SGD + push every step): median "
              f"{median:.0f}, p90 {p90:.0f} versions over {count} states, {pushes} pushes")


if __name__ == "__main__":
    main()
