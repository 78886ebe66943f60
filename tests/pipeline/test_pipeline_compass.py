"""The heading sensor (``net.compass``): the env transform, a run that trains and drives with it."""

import math

import gymnasium
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import envs
from losses import Compass
from pipeline.build import networks, parts
from pipeline.eval.agent import load_agent
from pipeline.loops.train import train
from pipeline.runs.rundir import RunDir
from tests.helpers.tiny_runs import agent_matches_policy_file, tiny_config


def test_the_compass_is_the_cos_and_sin_of_the_heading_on_reset_and_every_step():
    env = envs.make_env(suite="course-test", image_size=(16, 16), seed=0).append_transform(Compass())
    check_env_specs(env)
    torch.manual_seed(0)
    rollout = env.rollout(40)  # random actions: the agent turns
    for td in (rollout, rollout["next"]):
        heading = td["heading"]
        assert torch.allclose(td["compass"], torch.cat([heading.cos(), heading.sin()], -1), atol=1e-6)
    assert rollout["next", "heading"].abs().max() > 0.2  # the test saw it turn


def test_a_compass_run_trains_and_its_agent_reads_the_heading(tmp_path):
    config = tiny_config(tmp_path, "mindagger", **{"net.compass": "true"})
    run = RunDir.create(config)
    assert networks.network_spec(config)[1]["compass"] is True
    train(run)
    stored = run.path / "dataset" / "storage" / "compass.memmap"
    assert stored.exists()
    payload = torch.load(run.policy_path, weights_only=True)
    assert payload["network_options"]["compass"] is True
    agent_matches_policy_file(run, "mindagger")  # the env's transform feeds the compass

    env = gymnasium.make("mindagger/Course-v0", suite="course-test",
                         image_size=tuple(config.world.image_size), crop_bottom=True)
    agent = load_agent(run.path)
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match="info\\['heading'\\]"):
        agent.act(obs)
    for _ in range(3):
        obs, _, _, _, info = env.step(agent.act({**obs, "heading": info["heading"]}))
    assert math.isfinite(float(agent.last["logits"].sum()))


def test_the_maze_imitation_network_reads_the_compass_unless_told_not_to():
    from pipeline.config.resolve import make_config
    from pipeline.config.errors import ConfigError

    assert networks.network_spec(make_config("mindagger", {}))[1]["compass"] is True
    seed000 = make_config("dagger", {"net.compass": "false", "image_size": "16,16"})
    assert networks.network_spec(seed000)[1]["compass"] is False  # seed 000's pixels-only network
    assert "compass" not in parts.world_factory(seed000)(seed=0).reset().keys()
    with pytest.raises(ConfigError, match="compass"):  # the siamese network has no compass
        make_config("target-dagger", {"net.compass": "true"})
