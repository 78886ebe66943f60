"""Agent-node and dataset benchmarks.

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
from collectors import AgentNodes, KeepAll, MixturePolicy, make_dataset, make_parts
from collectors.dataset import example_record, stored_bytes_per_state
from losses.networks.reactive import Seed000Net

FRAME = (60, 160)
RUN_STEPS = 25  # short runs: rates count finished runs, so this is their granularity
ENV = functools.partial(envs.make_env, world="course", image_size=(120, 160),
                        crop_bottom=True, depth=False, time_limit=5.0)


def _nodes(num_nodes: int, root: Path) -> tuple[AgentNodes, object]:
    dataset = make_dataset(root, FRAME, write_filter=KeepAll(), capacity=200_000)
    policy = MixturePolicy(Seed000Net(FRAME), make_parts("beta-decay", "all")[0], seed=0)
    return AgentNodes(ENV, policy, dataset, num_nodes=num_nodes, seed=num_nodes,
                      max_steps_per_run=RUN_STEPS), dataset


def _cpu_seconds(nodes: AgentNodes) -> float:
    """CPU seconds (user + system) used so far by the worker processes (Linux /proc)."""
    ticks = 0
    for proc in nodes.collector.procs:
        with open(f"/proc/{proc.pid}/stat") as file:
            fields = file.read().rsplit(")", 1)[1].split()
        ticks += int(fields[11]) + int(fields[12])  # utime, stime
    return ticks / os.sysconf("SC_CLK_TCK")


def collection_rates(window: float, slices: int, root: Path) -> dict:
    """Env steps/s (states of finished runs, all kept) of 1 node and of 2 nodes, and steps
    per worker CPU-second.

    Both collectors live side by side; measurement windows alternate between them while the
    other one is paused, so both see the same background load of the machine.
    """
    setups = {n: _nodes(n, root / f"rate{n}") for n in (1, 2)}
    rates, per_cpu = {1: [], 2: []}, {1: [], 2: []}
    try:
        for nodes, _ in setups.values():
            nodes.start()
        for nodes, _ in setups.values():  # every worker has rendered and written once
            nodes.wait_until(lambda: min(nodes.stats()["states_seen"]) > 0, timeout=180)
        for _ in range(slices):
            for n, other in ((1, 2), (2, 1)):
                nodes, dataset = setups[n]
                with setups[other][0].collector.pause():
                    time.sleep(1.0)  # let the resumed workers get going again
                    start, tick, cpu = len(dataset), time.perf_counter(), _cpu_seconds(nodes)
                    time.sleep(window)
                    steps = len(dataset) - start
                    rates[n].append(steps / (time.perf_counter() - tick))
                    per_cpu[n].append(steps / max(_cpu_seconds(nodes) - cpu, 1e-9))
                    nodes.check()
    finally:
        for nodes, _ in setups.values():
            nodes.shutdown(save=False)
    return {"rate": rates, "per_cpu": per_cpu}


def bytes_per_state(root: Path) -> tuple[int, int, float]:
    dataset = make_dataset(root, FRAME, capacity=10)
    dataset.extend(example_record(FRAME))
    raw = FRAME[0] * FRAME[1] * 3 + 8
    stored = stored_bytes_per_state(dataset)
    return stored, raw, stored / raw


def sample_rates(root: Path, states: int, batches: int) -> tuple[float, float]:
    """samples/s of ``dataset.sample(64)`` and of the same gather from in-RAM tensors.

    One torch thread, as the learner has while 2 nodes run on 2 cores (TorchRL's default); a
    second thread makes gathers ~5x slower when the other core is busy.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _sample_rates(root, states, batches)
    finally:
        torch.set_num_threads(threads)


def _sample_rates(root: Path, states: int, batches: int) -> tuple[float, float]:
    dataset = make_dataset(root, FRAME, capacity=states, seed=0)
    rows = example_record(FRAME).expand(states).clone()
    rows["pixels"] = torch.randint(0, 256, rows["pixels"].shape, dtype=torch.uint8)
    rows["expert_action"] = torch.randint(0, 4, (states,))
    dataset.extend(rows)
    in_ram = rows.clone()
    generator = torch.Generator().manual_seed(0)
    for _ in range(20):  # warm the page cache and allocators
        dataset.sample(64)
    spent = {"memmap": 0.0, "ram": 0.0}
    for _ in range(batches):  # interleaved, so both see the same machine load
        tick = time.perf_counter()
        dataset.sample(64)
        spent["memmap"] += time.perf_counter() - tick
        tick = time.perf_counter()
        in_ram[torch.randint(0, states, (64,), generator=generator)]
        spent["ram"] += time.perf_counter() - tick
    return batches * 64 / spent["memmap"], batches * 64 / spent["ram"]


def version_lag(window: float, root: Path) -> tuple[float, float, int, int]:
    """Median/p90 of (learner version - stored policy_version) when each state is stored."""
    schedule, write_filter = make_parts("alpha-decay", "disagreement")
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
    window = 3.0 if args.quick else 6.0
    slices = 2 if args.quick else 4
    print(f"load average before the run: {os.getloadavg()[0]:.2f} (other work on the cores "
          "lowers every figure below)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        measured = collection_rates(window, slices, tmp)
        rates, per_cpu = measured["rate"], measured["per_cpu"]
        one, two = statistics.median(rates[1]), statistics.median(rates[2])
        print(f"collection rate at {FRAME[0]}x{FRAME[1]} (median of {slices} alternating "
              f"{window:.0f}-s windows): 1 node {one:.1f} steps/s, 2 nodes {two:.1f} steps/s, "
              f"ratio {two / one:.2f} (target >= 1.7); windows {[round(r) for r in rates[1]]} "
              f"/ {[round(r) for r in rates[2]]}")
        cpu_one, cpu_two = statistics.median(per_cpu[1]), statistics.median(per_cpu[2])
        print(f"steps per worker CPU-second: 1 node {cpu_one:.1f}, 2 nodes {cpu_two:.1f} "
              f"(ratio {cpu_two / cpu_one:.2f}: 2 nodes on 2 idle cores would give ~2x this "
              f"times the 1-node rate); load average now {os.getloadavg()[0]:.2f}")
        stored, raw, ratio = bytes_per_state(tmp / "bytes")
        print(f"stored bytes per state: {stored} vs raw frame + label {raw}, ratio {ratio:.4f} "
              "(target <= 1.1)")
        memmap, ram = sample_rates(tmp / "sample", 2_000 if args.quick else 10_000,
                                   50 if args.quick else 300)
        print(f"sample(64) at {FRAME[0]}x{FRAME[1]}: memmap dataset {memmap:.0f} samples/s, "
              f"in-RAM tensors {ram:.0f} samples/s, ratio {memmap / ram:.2f}")
        median, p90, count, pushes = version_lag(5.0 if args.quick else 15.0, tmp / "lag")
        print(f"policy-version lag of stored states (learner SGD + push every step): median "
              f"{median:.0f}, p90 {p90:.0f} versions over {count} states, {pushes} pushes")


if __name__ == "__main__":
    main()
