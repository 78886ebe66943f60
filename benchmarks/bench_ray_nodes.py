"""Agent nodes on Ray: figures at seed 000's 60x160 frames, seed-000 CNN.

1. collection rate of 2 Ray nodes (``nodes.backend=ray``) vs 2 local nodes, same policy, image
   size and runs (target ratio >= 0.9), in alternating windows while the other set is paused;
2. bytes that cross from the nodes per stored state (MinDagger's disagreement filter on the
   node) vs the raw uint8 frame + int64 label (target <= 1.1x);
3. the central dataset under load: write rate and learner ``sample(64)`` rate as 1 -> 64
   simulated nodes (threads writing 25-state runs, as the Ray drain thread does) write into it
   while the learner samples, and the per-node rate that keeps one learner's batches fresh.

Run with ``make bench`` or ``.venv/bin/python benchmarks/bench_ray_nodes.py [--quick]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import threading
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from bench_collectors import ENV, FRAME, RUN_STEPS
from collectors import AgentNodes, KeepAll, MixturePolicy, make_dataset, make_parts
from collectors.dataset import example_record
from collectors.filters import FILTERED_ON_NODE
from collectors.ray_nodes import RayAgentNodes, connect
from losses.networks.reactive import Seed000Net

RAW = FRAME[0] * FRAME[1] * 3 + 8  # uint8 frame + int64 label


def _setup(kind: str, root: Path, write_filter, schedule: str = "beta-decay"):
    dataset = make_dataset(root, FRAME, write_filter=write_filter, capacity=200_000, seed=0)
    policy = MixturePolicy(Seed000Net(FRAME), make_parts(schedule, "all")[0], seed=0)
    cls = RayAgentNodes if kind == "ray" else AgentNodes
    return cls(ENV, policy, dataset, num_nodes=2, seed=5, max_steps_per_run=RUN_STEPS), dataset


def _pause(nodes):
    return nodes.pause() if isinstance(nodes, RayAgentNodes) else nodes.collector.pause()


def collection_rates(window: float, slices: int, root: Path) -> dict:
    setups = {kind: _setup(kind, root / kind, KeepAll()) for kind in ("ray", "local")}
    rates = {kind: [] for kind in setups}
    try:
        for nodes, dataset in setups.values():
            nodes.start()
            nodes.wait_until(lambda: len(dataset) >= 2 * RUN_STEPS, timeout=300)
        for _ in range(slices):
            for kind, other in (("ray", "local"), ("local", "ray")):
                nodes, dataset = setups[kind]
                with _pause(setups[other][0]):
                    time.sleep(2.0)  # the other set's runs under way finish
                    start, tick = len(dataset), time.perf_counter()
                    time.sleep(window)
                    rates[kind].append((len(dataset) - start) / (time.perf_counter() - tick))
                    nodes.check()
    finally:
        for nodes, _ in setups.values():
            nodes.shutdown(save=False)
    return rates


def wire_bytes(window: float, root: Path) -> dict:
    """MinDagger on Ray nodes: bytes received per stored state and per state seen."""
    schedule, write_filter = make_parts("alpha-decay", "disagreement")
    dataset = make_dataset(root, FRAME, write_filter=write_filter, capacity=200_000, seed=0)
    policy = MixturePolicy(Seed000Net(FRAME), schedule, seed=0)
    nodes = RayAgentNodes(ENV, policy, dataset, num_nodes=2, seed=7,
                          max_steps_per_run=RUN_STEPS)
    try:
        nodes.start()
        nodes.wait_until(lambda: len(dataset) >= 2 * RUN_STEPS, timeout=300)
        time.sleep(window)
        stats = nodes.stats()
    finally:
        nodes.shutdown(save=False)
    stored, seen = stats["dataset_size"], sum(stats["states_seen"])
    return {"bytes": stats["bytes_received"], "stored": stored, "seen": seen}


def _run_rows(states: int, node: int) -> TensorDict:
    rows = example_record(FRAME).expand(states).clone()
    rows["pixels"] = torch.randint(0, 256, rows["pixels"].shape, dtype=torch.uint8)
    rows["node_id"] = torch.full((states,), node)
    counts = torch.zeros(states, dtype=torch.int64)
    counts[0] = states
    rows.set(FILTERED_ON_NODE, TensorDict({"seen": counts, "runs": (counts > 0).long()},
                                          batch_size=[states]))
    return rows


def scaling(writers: list[int], window: float, root: Path) -> list[tuple[int, float, float]]:
    """(writers, states written/s, states sampled/s) with the learner sampling meanwhile."""
    out = []
    for n in writers:
        dataset = make_dataset(root / f"scale{n}", FRAME, write_filter=KeepAll(),
                               capacity=50_000, seed=0)
        dataset.extend(_run_rows(256, 0))
        stop, written = threading.Event(), [0] * n

        def write(node: int) -> None:
            rows = _run_rows(RUN_STEPS, node % 64)
            while not stop.is_set():
                dataset.extend(rows.clone())
                written[node] += RUN_STEPS

        threads = [threading.Thread(target=write, args=(i,), daemon=True) for i in range(n)]
        for t in threads:
            t.start()
        sampled, end = 0, time.monotonic() + window
        tick = time.perf_counter()
        while time.monotonic() < end:
            dataset.sample(64)
            sampled += 64
        spent = time.perf_counter() - tick
        stop.set()
        for t in threads:
            t.join()
        out.append((n, sum(written) / spent, sampled / spent))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter windows (smoke run)")
    args = parser.parse_args()
    window, slices = (4.0, 1) if args.quick else (10.0, 3)
    owns = connect("local")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            rates = collection_rates(window, slices, tmp)
            ray_rate, local = statistics.median(rates["ray"]), statistics.median(rates["local"])
            print(f"collection rate, 2 nodes at {FRAME[0]}x{FRAME[1]} (median of {slices} "
                  f"alternating {window:.0f}-s windows): ray {ray_rate:.1f} states/s, local "
                  f"{local:.1f} states/s, ratio {ray_rate / local:.2f} (target >= 0.9); "
                  f"windows {[round(r) for r in rates['ray']]} / "
                  f"{[round(r) for r in rates['local']]}")
            w = wire_bytes(window, tmp / "wire")
            print(f"bytes from the nodes per stored state (MinDagger, filter on the node): "
                  f"{w['bytes'] / max(w['stored'], 1):.0f} vs raw frame + label {RAW}, ratio "
                  f"{w['bytes'] / max(w['stored'], 1) / RAW:.3f} (target <= 1.1); "
                  f"{w['stored']} of {w['seen']} states kept, {w['bytes'] / max(w['seen'], 1):.0f} "
                  f"bytes per state seen")
            counts = [1, 2, 4, 8] if args.quick else [1, 2, 4, 8, 16, 32, 64]
            print("simulated writing nodes | states written/s | learner samples/s")
            for n, wr, sa in scaling(counts, 2.0 if args.quick else 5.0, tmp):
                print(f"{n:>23} | {wr:>16.0f} | {sa:>17.0f}")
    finally:
        if owns:
            import ray

            ray.shutdown()


if __name__ == "__main__":
    main()
