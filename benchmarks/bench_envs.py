"""World benchmarks: step vs render-only rate, reset time, depth cost, the cost of building a
world, and the training policy's success on every layout of every course suite.

Run with ``make bench`` (or ``.venv/bin/python benchmarks/bench_envs.py [--quick]``). The
rate figures pin this process and llvmpipe to one core, as the targets ask.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import time

os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe: one render thread (before GL loads)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402,F401  (chooses the GL backend)
from envs.core import NavConfig, NavTask, expert_success  # noqa: E402


#: CPU time of this process (all its threads, llvmpipe's included): robust to other load on
#: the machine, and equal to wall time when the process has its core to itself.
CLOCK = time.process_time


def _replay(task, poses, depth: bool) -> float:
    """Seconds spent rendering ``poses`` (qpos arrays) alone; the physics state is restored."""
    physics = task.maze.physics
    data, saved = physics.data, (physics.data.qpos.copy(), physics.data.qvel.copy())
    spent = 0.0
    for qpos in poses:
        data.qpos[:] = qpos
        mujoco.mj_kinematics(physics.model.ptr, data.ptr)
        tick = CLOCK()
        task.maze.render(depth=depth)
        spent += CLOCK() - tick
    data.qpos[:], data.qvel[:] = saved
    mujoco.mj_forward(physics.model.ptr, data.ptr)
    return spent


def step_vs_render(steps: int, block: int = 25) -> dict:
    """Env steps/s over ``steps`` random actions, against rendering the very same views alone.

    Work alternates in blocks of ``block`` env steps followed by the render-only replay of the
    poses those steps produced (same compiled scene, same views), so both figures see the same
    machine load; RGB-only replays are timed the same way.
    """
    task = NavTask(NavConfig(suite="course-train", image_size=(120, 160), depth=True), seed=0)
    task.reset()
    actions = iter(np.random.default_rng(0).integers(0, 4, size=steps))
    env_time = render_time = rgb_time = 0.0
    done_steps, ratios = 0, []
    while done_steps < steps:
        poses, ended = [], False
        tick = CLOCK()
        for action in itertools.islice(actions, block):
            _, _, terminated, truncated, _ = task.step(int(action))
            poses.append(task.maze.physics.data.qpos.copy())
            if terminated or truncated:
                ended = True
                break
        spent = CLOCK() - tick
        done_steps += len(poses)
        rendered = _replay(task, poses, depth=True)
        rgb_time += _replay(task, poses, depth=False)
        if ended:
            tick = CLOCK()
            task.reset()
            spent += CLOCK() - tick
        env_time, render_time = env_time + spent, render_time + rendered
        ratios.append(rendered / spent)
    env_rate, render_rate, rgb_rate = (done_steps / t for t in (env_time, render_time, rgb_time))
    return {"env steps/s (120x160 RGB+depth, resets included)": env_rate,
            "render-only /s (same scene and views, RGB+depth)": render_rate,
            "ratio env/render, all steps": env_rate / render_rate,
            "ratio env/render, median of blocks (target >= 0.85)": statistics.median(ratios),
            "RGB-only renders/s (same views)": rgb_rate,
            "RGB+depth cost / RGB cost (target <= 1.2)": rgb_rate / render_rate}


def reset_median(resets: int) -> dict:
    task = NavTask(NavConfig(suite="course-train", image_size=(120, 160), textures="random"),
                   seed=0)
    times = []
    for _ in range(resets):
        start = CLOCK()
        task.reset()
        times.append(CLOCK() - start)
    return {"reset, new layout + random textures, median ms (target <= 20)":
            1000 * statistics.median(times)}


def build_times(worlds: int) -> dict:
    """CPU ms to build a world and render its first frame: the first of the process (compiling
    the model, making the thread's GL context) and the median of the later ones (a copy of the
    compiled model and a MuJoCo context in the shared GL context; envs.world, envs.render)."""
    times = []
    for seed in range(worlds + 1):
        start = CLOCK()
        NavTask(NavConfig(suite="course-train", image_size=(120, 160), textures="random"),
                seed=seed).reset()
        times.append(CLOCK() - start)
    return {"world built + first frame, first of the process, ms": 1000 * times[0],
            "world built + first frame, later ones, median ms": 1000 * statistics.median(times[1:])}


def success(suite: str, textures: str) -> float:
    task = NavTask(NavConfig(suite=suite, textures=textures, depth=False, image_size=(32, 32)),
                   seed=0)
    return expert_success(task)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short timings, fewer resets")
    args = parser.parse_args()
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        print("(could not pin to one core)")
    rows = {**build_times(3 if args.quick else 10), **step_vs_render(500 if args.quick else 3000),
            **reset_median(20 if args.quick else 200)}
    for suite in ("course-train", "course-test"):
        for textures in ("static", "random"):
            rows[f"pi_t success, {suite}, {textures} textures (all layouts; target >= 0.95)"] = \
                success(suite, textures)
    width = max(len(k) for k in rows)
    print(f"{'figure':<{width}}  value")
    for key, value in rows.items():
        print(f"{key:<{width}}  {value:,.3f}")


if __name__ == "__main__":
    main()
