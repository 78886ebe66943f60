"""Buzz-wire benchmarks (seed 002's world): step rates at 64x64 and the pixel replay's bytes.

* Gymnasium ``mindagger/BuzzWire-v0`` steps per CPU-second with the loop camera at 64x64
  (target >= 500 on one core), and without the camera (``pixels=False``, the feature DQN's
  nodes); the TorchRL env through ``rollout``; FENet's estimate per view.
* Bytes the frame-once replay (``collectors.frame_replay``) stores per transition, over one raw
  64x64 frame (target <= 1.05), for expert-driven episodes (about 120 steps: a trained
  policy's length) and for random ones (a hit within a few steps: epsilon = 1).

``.venv/bin/python benchmarks/bench_wire.py [--quick]``; this process and llvmpipe on one core.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe: one render thread (before GL loads)

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import envs  # noqa: E402,F401  (registers the ids, chooses the GL backend)

CLOCK = time.process_time


def gym_rate(steps: int, **options) -> float:
    env = gymnasium.make("mindagger/BuzzWire-v0", suite="wire-sine-50", **options)
    obs, info = env.reset(seed=0)
    start = CLOCK()
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(int(info["expert_action"]))
        if terminated or truncated:
            obs, info = env.reset()
    return steps / (CLOCK() - start)


def torchrl_rate(steps: int) -> float:
    env = envs.make_env(world="buzzwire", suite="wire-sine-50", seed=0)
    env.rollout(5)
    start = CLOCK()
    env.rollout(steps, break_when_any_done=False)
    return steps / (CLOCK() - start)


def fenet_ms(views: int) -> float:
    from losses.networks import FENet

    torch.set_num_threads(1)
    net, x = FENet((64, 64)), torch.randint(0, 255, (64, 64, 3), dtype=torch.uint8)
    net.predict(x)
    start = CLOCK()
    for _ in range(views):
        net.predict(x)
    return 1000 * (CLOCK() - start) / views


def replay_ratio(steps: int, expert: bool) -> tuple[float, float]:
    """(bytes per transition / raw frame bytes, mean episode length) of a pixel replay."""
    from collectors.frame_replay import FrameReplay
    from tensordict import TensorDict
    from torchrl.envs.utils import step_mdp

    env = envs.make_env(world="buzzwire", suite="wire-sine-50", seed=0, reward="end_to_end")
    rng = np.random.default_rng(0)
    td, rows, episodes = env.reset(), [], 0
    for _ in range(steps):
        action = int(td["expert_action"]) if expert else int(rng.integers(27))
        td = env.step(td.set("action", torch.tensor(action)))
        rows.append(td.clone())
        episodes += bool(td["next", "done"])
        td = env.reset() if td["next", "done"] else step_mdp(td)  # same keys as a reset's
    batch = torch.stack(rows)
    batch.set(("collector", "traj_ids"), torch.cumsum(torch.cat([torch.zeros(1, dtype=torch.long),
              batch["next", "done"].reshape(-1)[:-1].long()]), 0))
    with tempfile.TemporaryDirectory() as folder:
        replay = FrameReplay(folder, (64, 64), capacity=4 * steps)
        for chunk in batch.split(32):
            replay.extend(TensorDict(chunk.to_dict(), chunk.batch_size))
        return replay.bytes_per_transition() / replay.frame_bytes, steps / max(episodes, 1)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    quick = parser.parse_args().quick
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    n = 300 if quick else 2000
    print(f"Gymnasium steps/CPU-s at 64x64 with the camera: {gym_rate(n):.0f} (target >= 500)")
    print(f"Gymnasium steps/CPU-s without the camera:      {gym_rate(n, pixels=False, features_obs=True):.0f}")
    print(f"TorchRL rollout steps/CPU-s with the camera:   {torchrl_rate(n):.0f}")
    print(f"FENet estimate per 64x64 view:                 {fenet_ms(n // 4):.2f} ms")
    for expert in (True, False):
        ratio, length = replay_ratio(n // 2 if quick else 1500, expert)
        who = "expert" if expert else "random"
        print(f"pixel replay bytes / transition / raw frame, {who} episodes of {length:.0f} "
              f"steps: {ratio:.3f} (target <= 1.05)")


if __name__ == "__main__":
    main()
