"""Outside clients drive both worlds: Gymnasium vector envs in every start method (fork after
a rendered env included), TorchRL's ``GymEnv``/``SerialEnv``/``ParallelEnv`` by id; the
Gymnasium observation holds no privileged field; ``MUJOCO_GL`` is accepted in any case.

Every multi-process case runs in a fresh interpreter in its own process group, killed whole at
its time limit, so a hang fails the test instead of hanging the suite.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from torchrl.envs import GymEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

import envs
from envs.actions import FORWARD, TURN_LEFT
from envs.gym_env import PRIVILEGED

TINY = {"image_size": (16, 32)}
WORLDS = {"mindagger/Course-v0": {"suite": "course-test", **TINY}, "mindagger/LabMaze-v0": TINY}
SEEN = {"pixels", "depth", "velocity"}


def run_script(tmp_path, code: str, limit: float, *args, **env) -> dict:
    """Run ``code`` as a file (spawned workers re-import it) in a fresh interpreter with
    ``env`` changes (None removes a variable); return the JSON of its last line of output."""
    script = tmp_path / "client.py"
    script.write_text(textwrap.dedent(code))
    environ = {k: v for k, v in {**os.environ, **env}.items() if v is not None}
    proc = subprocess.Popen([sys.executable, str(script), *args], cwd=tmp_path, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=environ,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the script and every worker it started
        out, err = proc.communicate()
        pytest.fail(f"{args} hung: no result within {limit} s; stderr: {err[-2000:]}")
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


VECTOR = """
import json, sys, time
import gymnasium, numpy as np
import envs

WORLDS = {worlds}

if __name__ == "__main__":
    context, out = sys.argv[1], {{}}
    for env_id, options in WORLDS.items():
        main = gymnasium.make(env_id, **options)  # made and rendered here, before any fork
        first = main.reset(seed=0)[0]["pixels"]
        main.render()
        start = time.perf_counter()
        vec = gymnasium.make_vec(env_id, num_envs=2, vectorization_mode="async",
                                 vector_kwargs={{"context": context}}, **options)
        obs, info = vec.reset(seed=0)
        ready = time.perf_counter() - start
        same = bool((obs["pixels"][0] == first).all())
        for _ in range(3):
            obs, _, _, _, info = vec.step(np.array([0, 2]))
        out[env_id] = {{"ready": ready, "same": same, "shape": list(obs["pixels"].shape),
                       "keys": sorted(obs), "labels": np.asarray(info["expert_action"]).tolist()}}
        vec.close()
        main.close()
    print(json.dumps(out))
"""


def check_vector(result: dict, worlds) -> None:
    for env_id in worlds:
        got = result[env_id]
        assert got["same"], f"{env_id}: a worker's first frame differs from the main process's"
        assert got["shape"] == [2, 16, 32, 3] and set(got["keys"]) == SEEN
        assert len(got["labels"]) == 2 and all(0 <= a < 4 for a in got["labels"])


@pytest.mark.serial  # workers ready within 10 s: a deadline, which holds on a free machine only
def test_make_vec_forks_after_an_env_rendered_in_the_main_process(tmp_path):
    # One llvmpipe rasteriser thread in the parent: the set-up that hung forked workers.
    result = run_script(tmp_path, VECTOR.format(worlds=WORLDS), 90, "fork", LP_NUM_THREADS="1")
    check_vector(result, WORLDS)
    assert all(result[env_id]["ready"] < 10 for env_id in WORLDS), result


def test_make_vec_spawn_and_forkserver(tmp_path):
    course = {"mindagger/Course-v0": WORLDS["mindagger/Course-v0"]}
    for context in ("spawn", "forkserver"):
        check_vector(run_script(tmp_path, VECTOR.format(worlds=course), 120, context), course)


@pytest.mark.parametrize("env_id", WORLDS)
def test_make_vec_sync(env_id):
    vec = gymnasium.make_vec(env_id, num_envs=2, vectorization_mode="sync", **WORLDS[env_id])
    obs, info = vec.reset(seed=0)
    obs, reward, *_, info = vec.step(info["expert_action"])
    assert set(obs) == SEEN and obs["pixels"].shape == (2, 16, 32, 3)
    assert info["position"].shape == (2, 2) and reward.shape == (2,)
    # each sub-env acts on its own action: forward and a left turn from the same reset lead
    # to different poses and frames (forward keeps the heading, the turn changes it)
    after = {}
    for actions in ((FORWARD, TURN_LEFT), (TURN_LEFT, FORWARD)):
        vec.reset(seed=0)
        obs, *_, info = vec.step(np.array(actions))
        for i, action in enumerate(actions):
            after[i, action] = (info["heading"][i], obs["pixels"][i])
    for i in range(2):
        (kept, ahead), (turned, aside) = after[i, FORWARD], after[i, TURN_LEFT]
        assert not np.array_equal(kept, turned), f"sub-env {i}: a turn kept the heading"
        assert not np.array_equal(ahead, aside), f"sub-env {i}: forward and a turn look alike"
    vec.close()


NESTED = """
import json, multiprocessing, time
import gymnasium
import envs

ID, OPTIONS = "mindagger/Course-v0", {options}


def nested(queue):
    gymnasium.make(ID, **OPTIONS).reset(seed=0)  # a forked child renders: a display of its own
    start, error = time.perf_counter(), None
    try:  # its own forked workers have no display left that they did not inherit
        vec = gymnasium.make_vec(ID, num_envs=1, vectorization_mode="async",
                                 vector_kwargs={{"context": "fork"}}, **OPTIONS)
        vec.reset(seed=0)
    except Exception as err:
        error = f"{{type(err).__name__}}: {{err}}"
    queue.put({{"seconds": time.perf_counter() - start, "error": error}})


if __name__ == "__main__":
    gymnasium.make(ID, **OPTIONS).reset(seed=0)
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=nested, args=(queue,))
    child.start()
    print(json.dumps(queue.get(timeout=60)))
    child.join(10)
"""


@pytest.mark.serial
def test_a_fork_that_cannot_render_fails_fast_with_the_fix(tmp_path):
    result = run_script(tmp_path, NESTED.format(options=WORLDS["mindagger/Course-v0"]), 90,
                        LP_NUM_THREADS="1")
    assert result["error"] is not None and result["seconds"] < 10, result
    assert "\n" not in result["error"].strip() and "'spawn'" in result["error"], result


@pytest.mark.parametrize("env_id", WORLDS)
def test_torchrl_gymenv_by_id(env_id):
    env = GymEnv(env_id, **WORLDS[env_id])  # TorchRL offers frameskip and drops it on our error
    check_env_specs(env)
    rollout = env.rollout(4)
    assert rollout["next", "pixels"].shape == (4, 16, 32, 3)
    assert not set(PRIVILEGED) & set(rollout.keys(True, True))
    serial = SerialEnv(2, lambda: GymEnv(env_id, **WORLDS[env_id]))
    assert serial.rollout(2)["pixels"].shape == (2, 2, 16, 32, 3)
    serial.close()


PARALLEL = """
import json, time
import torch
from torchrl.envs import GymEnv, ParallelEnv
import envs  # registers the ids here and in the spawned workers, which import this file
from envs.actions import FORWARD, TURN_LEFT


def frames_after(env, actions):
    # the frame each worker sees after one step of its action, from the same seeded reset
    env.set_seed(0)
    td = env.reset()
    td["action"] = torch.nn.functional.one_hot(torch.tensor(actions), 4).to(
        env.full_action_spec["action"].dtype)
    return env.step(td)["next", "pixels"]


WORLDS = {worlds}

if __name__ == "__main__":
    out = {{}}
    for (env_id, options), start in zip(WORLDS.items(), (None, "fork")):
        if start == "fork":  # render in the main process first
            GymEnv(env_id, **options).rollout(2)
        begin = time.perf_counter()
        env = ParallelEnv(2, lambda: GymEnv(env_id, **options), mp_start_method=start)
        rollout = env.rollout(3)
        seconds = time.perf_counter() - begin
        one = frames_after(env, [FORWARD, TURN_LEFT])
        other = frames_after(env, [TURN_LEFT, FORWARD])
        again = frames_after(env, [FORWARD, TURN_LEFT])
        out[env_id] = {{"seconds": seconds, "shape": list(rollout["next", "pixels"].shape),
                       "repeat": torch.equal(one, again),
                       "differ": [not torch.equal(one[i], other[i]) for i in range(2)]}}
        env.close()
    print(json.dumps(out))
"""


def test_torchrl_parallel_env_by_id_spawn_and_fork(tmp_path):
    result = run_script(tmp_path, PARALLEL.format(worlds=WORLDS), 150)
    for env_id in WORLDS:
        assert result[env_id]["shape"] == [2, 3, 16, 32, 3], result
        # every worker acts on its own action: forward and a left turn from the same seeded
        # reset show different frames (the same actions again, the same frames)
        assert result[env_id]["repeat"] and result[env_id]["differ"] == [True, True], result


@pytest.mark.parametrize("env_id", WORLDS)
def test_gymnasium_observation_holds_only_what_an_agent_sees(env_id):
    env = gymnasium.make(env_id, **WORLDS[env_id])
    obs, info = env.reset(seed=0)
    assert set(obs) == set(env.observation_space.spaces) == SEEN
    obs, _, _, _, info = env.step(int(info["expert_action"]))
    assert set(obs) == SEEN and set(PRIVILEGED) <= set(info)
    privileged = gymnasium.make(env_id, privileged_obs=True, **WORLDS[env_id])
    check_env(privileged.unwrapped)
    obs, info = privileged.reset(seed=0)
    assert set(obs) == SEEN | set(PRIVILEGED)
    assert all(np.array_equal(obs[key], info[key]) for key in PRIVILEGED)
    with pytest.raises(TypeError, match="privileged_obs='yes' must be True or False"):
        gymnasium.make(env_id, privileged_obs="yes")


def test_unknown_option_in_pythons_words_with_the_known_ones():
    with pytest.raises(TypeError, match="got an unexpected keyword argument 'frameskip'; "
                                        "known options: .*'image_size'"):
        gymnasium.make("mindagger/Course-v0", frameskip=4)
    with pytest.raises(TypeError, match=r"'abc' \(unknown options: \['abc', 'zzz'\]\)"):
        envs.make_env(abc=1, zzz=2)


UPPER = """
import json, os
import gymnasium
import envs

env = gymnasium.make("mindagger/Course-v0", suite="course-test", image_size=(16, 32))
obs, _ = env.reset(seed=0)
print(json.dumps({"MUJOCO_GL": os.environ["MUJOCO_GL"], "shape": list(obs["pixels"].shape)}))
"""


def test_upper_case_mujoco_gl_renders(tmp_path):
    result = run_script(tmp_path, UPPER, 60, MUJOCO_GL="EGL", PYOPENGL_PLATFORM=None)
    assert result == {"MUJOCO_GL": "egl", "shape": [16, 32, 3]}
