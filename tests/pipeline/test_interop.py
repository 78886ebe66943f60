"""An algorithm's world for outside code (pipeline.interop): the Gymnasium env of every preset
is its nodes' world, and any policy is scored with exactly ``pipeline eval``'s figures."""

import math

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env
import pytest
import torch
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

import pipeline
from envs.evaluation import METRICS
from pipeline.build import networks, parts
from pipeline.config.algorithms import ALGORITHMS, algorithm
from pipeline.config.resolve import make_config
from pipeline.eval.trained import evaluate_run
from pipeline.interop.presets import ALGO_WORLD_IDS, gym_options
from pipeline.loops.train import train
from pipeline.runs.rundir import RunDir
from tests.helpers.tiny_runs import tiny_config


def _base(env):
    """The nodes' env without its transforms (the buzz wire's FENet needs a trained file)."""
    return getattr(env, "base_env", env)


def _spec_matches(space, spec):
    assert tuple(space.shape) == tuple(spec.shape)
    dtype = {torch.uint8: np.uint8, torch.float32: np.float32, torch.int64: np.int64}[spec.dtype]
    assert np.dtype(space.dtype) == dtype


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_every_presets_env_is_its_nodes_world(algo):
    cfg = make_config(algo, {})
    env_id = ALGO_WORLD_IDS[algorithm(algo).world]
    gym_env = gymnasium.make(env_id, algo=algo)
    factory = parts.world_factory(cfg)
    nodes_env = _base(factory(seed=5)) if algorithm(algo).world == "buzzwire" else factory(seed=5)
    spec, keys = nodes_env.observation_spec, gym_env.unwrapped.obs_keys
    space = gym_env.observation_space
    spaces = space.spaces if len(keys) > 1 else {keys[0]: space}  # one key: its plain space
    assert set(spaces) <= set(spec.keys())  # the agent's inputs, no privileged one
    for key, sub in spaces.items():
        _spec_matches(sub, spec[key])
    assert gym_env.action_space.n == nodes_env.action_spec.space.n
    obs, info = gym_env.reset(seed=5)
    obs = obs if len(keys) > 1 else {keys[0]: obs}
    first = nodes_env.reset()
    for key in spaces:
        assert np.array_equal(obs[key], first[key].numpy()), key
    # every input of the preset's network is observed (nothing read from info)
    network_keys = {"compass"} if networks.reads_compass(cfg) else set()
    assert network_keys <= set(spaces)
    config = gym_env.unwrapped.config
    if hasattr(factory, "textures"):
        assert config.textures == factory.textures and config.suite == factory.suite
        assert config.spawn_anywhere == factory.options.get("spawn_anywhere", 0.0)


def test_an_explicit_option_overrides_the_preset_and_config_takes_pipeline_options():
    env = gymnasium.make("mindagger/Course-v0", algo="dagger", image_size=(96, 64),
                         obs_keys=("pixels",), view_for="NatureCNN")
    assert env.observation_space.shape == (48, 64, 3)
    assert env.unwrapped.config.suite == "course-train-200"
    check_env(env.unwrapped, skip_render_check=True)
    check_env(gymnasium.make("mindagger/Course-v0", algo="mindagger").unwrapped,
              skip_render_check=True)
    opts = gym_options("mindagger", config={"textures": "random"})
    assert opts["textures"] == "random"
    held_out = gym_options("dagger", evaluation=True)
    assert held_out["suite"] == "course-test" and "spawn_anywhere" not in held_out
    with pytest.raises(ValueError, match="gymnasium.make\\('mindagger/BuzzWire-v0'"):
        gymnasium.make("mindagger/Course-v0", algo="wire-dqn-gt")
    with pytest.raises(ValueError, match="give algo= too"):
        gymnasium.make("mindagger/Course-v0", evaluation=True)


def test_the_torchrl_env_of_a_preset_is_one_nodes_env_with_its_transforms():
    env = pipeline.make_env("mindagger", seed=3, image_size=(32, 32))
    td = env.reset()
    assert td["pixels"].shape == (16, 32, 3) and td["compass"].shape == (2,)
    check_env_specs(env)
    wrapped = GymEnv("mindagger/Course-v0", algo="dagger")
    assert wrapped.reset(options={"layout": 7})["pixels"].shape == (24, 64, 3)


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """A trained imitation run and a trained recurrent PPO run (sampled actions, previous
    action and reward as inputs): the hardest agent to score through another driver."""
    root = tmp_path_factory.mktemp("runs")
    runs = {}
    for algo in ("mindagger", "ppo"):
        extra = {"eval.layouts": "0", "eval.episodes": "1", "time_limit": "2",
                 "test_suite": "course-test"}
        run = RunDir.create(tiny_config(root, algo, **extra))
        train(run)
        runs[algo] = run.path
    return runs


@pytest.mark.parametrize("algo", ["mindagger", "ppo"])
def test_a_loaded_run_scores_exactly_pipeline_evals_figures(tiny_runs, algo):
    overrides = {"eval.episodes": "2", "world.test_suite": "course-test", "eval.layouts": "4"}
    ours = evaluate_run(RunDir.read(tiny_runs[algo], overrides))
    records = []
    theirs = pipeline.evaluate(tiny_runs[algo], episodes=2, layouts=range(4), records=records)
    assert theirs["episodes"] == ours["episodes"] == 8 and len(records) == 8
    for key in METRICS:
        a, b = ours[key], theirs[key]
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=1e-9), key
    assert theirs["suite"] == ours["suite"] and theirs["textures"] == ours["textures"]


def test_an_outside_callable_is_scored_on_the_runs_own_episodes():
    records = []
    forward = pipeline.evaluate(lambda obs: 0, algo="dagger", layouts=[0, 1], records=records,
                                obs_keys=("pixels",))
    assert forward["episodes"] == 2 and [r["seed"] for r in records] == [10_000, 10_001]
    with pytest.raises(ValueError, match="name the world's preset with algo="):
        pipeline.evaluate(lambda obs: 0)
