"""Gymnasium and TorchRL interfaces, determinism across processes, GL backend choice."""

import ctypes.util
import json
import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

import envs
from envs.registration import ENV_IDS

SMALL = {"image_size": (24, 32)}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    env = gymnasium.make(env_id, **SMALL)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_gymnasium_speed_action_space():
    env = gymnasium.make("mindagger/Course-v0", speed_action=True, **SMALL).unwrapped
    check_env(env)
    env.reset(seed=0)
    env.step({"action": 0, "speed": np.array([0.5], np.float32)})


@pytest.mark.parametrize("world", ["course", "labmaze", "target"])
def test_torchrl_check_env_specs(world):
    env = envs.make_env(world=world, seed=0, **SMALL)
    check_env_specs(env)
    rollout = env.rollout(5)
    assert rollout["pixels"].dtype == torch.uint8 and rollout["pixels"].shape == (5, 24, 32, 3)
    assert rollout["expert_action"].shape == (5,) and rollout["depth"].shape == (5, 24, 32)
    assert rollout["next", "success"].shape == (5, 1)


def test_torchrl_speed_action():
    env = envs.make_env(seed=0, speed_action=True, **SMALL)
    check_env_specs(env)
    assert set(env.full_action_spec.keys()) == {"action", "speed"}


def test_unknown_option_is_named():
    with pytest.raises(TypeError, match="imagesize"):
        envs.make_env(imagesize=(3, 3))
    with pytest.raises(ValueError, match="textures='shiny'"):
        envs.make_env(textures="shiny")
    with pytest.raises(ValueError, match="layout=99 is out of range"):
        envs.make_env(layout=99)


def test_family_is_the_old_keyword_of_world():
    """``family=`` (``make_env``, ``NavConfig``, ``NavConfig.from_kwargs``, ``gymnasium.make``)
    is ``world=`` until 0.3.0, with a DeprecationWarning naming ``world=`` at the caller's
    line; ``NavConfig.family`` and ``envs.core.FAMILIES`` read the new names, warning too."""
    from envs import core
    from envs.core import WORLDS, NavConfig

    with pytest.warns(DeprecationWarning, match="family='labmaze' is now world='labmaze'") as seen:
        assert NavConfig(family="labmaze").world == "labmaze"
    assert seen[0].filename == __file__
    with pytest.warns(DeprecationWarning, match="world='target'") as seen:
        assert NavConfig.from_kwargs(family="target").world == "target"
    assert seen[0].filename == __file__
    with pytest.warns(DeprecationWarning, match="NavConfig.family is now NavConfig.world"):
        assert NavConfig(world="labmaze").family == "labmaze"
    with pytest.warns(DeprecationWarning, match="envs.core.FAMILIES is now envs.core.WORLDS"):
        assert core.FAMILIES is WORLDS
    with pytest.warns(DeprecationWarning, match="world='labmaze'") as seen:
        env = envs.make_env(family="labmaze", seed=0, **SMALL)
    assert seen[0].filename == __file__ and env.config.world == "labmaze"
    with pytest.warns(DeprecationWarning, match="world='buzzwire'"):
        wire = envs.make_env(family="buzzwire", seed=0, pixels=False)
    assert type(wire).__name__ == "BuzzWireTorchEnv"
    with pytest.warns(DeprecationWarning, match="world='labmaze'"):  # the caller's wins over
        gym = gymnasium.make("mindagger/Course-v0", family="labmaze", **SMALL)  # the id's
    assert gym.unwrapped.config.world == "labmaze"
    with pytest.warns(DeprecationWarning), pytest.raises(
            TypeError, match="got an unexpected keyword argument 'frameskip'"):
        NavConfig.from_kwargs(family="course", frameskip=4)  # family is not unknown


FINGERPRINT = """
import hashlib, json, gymnasium
env = gymnasium.make("envs:mindagger/Course-v0", textures="random", image_size=(24, 32))
out = []
for i in range(3):
    obs, info = env.reset(seed={seed} if i == 0 else None)
    out.append([int(info["layout_id"]), hashlib.sha1(obs["pixels"].tobytes()).hexdigest()])
print(json.dumps(out))
"""


def fingerprint(seed):
    result = subprocess.run([sys.executable, "-c", FINGERPRINT.format(seed=seed)], check=True,
                            capture_output=True, text=True, env=os.environ.copy(), timeout=120)
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_same_seed_same_layouts_textures_and_frames_across_processes():
    first, second, other = fingerprint(7), fingerprint(7), fingerprint(8)
    assert first == second
    assert first != other
    assert len({frame for _, frame in first}) > 1


BACKEND = "import os, envs; print(os.environ['MUJOCO_GL'])"
PLATFORM = "import os, envs; print(os.environ['MUJOCO_GL'], os.environ.get('PYOPENGL_PLATFORM'))"


def backend(extra, code=BACKEND):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**env, **extra})


def test_gl_backend_defaults_to_egl_and_honours_the_user():
    assert backend({}, PLATFORM).stdout.split() == ["egl", "egl"]
    assert backend({"MUJOCO_GL": " EGL "}, PLATFORM).stdout.split() == ["egl", "egl"]
    # a backend other than the default (nothing renders on import, so no display is needed):
    # kept, in dm_control's spelling, and PyOpenGL's platform left to it
    result = backend({"MUJOCO_GL": "GLFW"}, PLATFORM)
    assert result.stdout.split() == ["glfw", "None"], result.stderr[-2000:]


def test_gl_backend_without_its_library_gets_a_one_line_fix():
    result = backend({"MUJOCO_GL": "osmesa"})
    if ctypes.util.find_library("OSMesa"):
        assert result.stdout.strip() == "osmesa"
    else:
        last = result.stderr.strip().splitlines()[-1]
        assert result.returncode != 0
        assert "MUJOCO_GL=osmesa" in last and "apt-get install" in last
