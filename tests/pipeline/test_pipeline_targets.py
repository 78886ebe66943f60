"""Seed 001's presets on the one harness: options, the worlds they drive, both views mirrored,
the target metrics of the evaluation, and the refusals that keep a run honest."""

import math

import pytest
import torch
from tensordict import TensorDict

from envs.actions import TURN_LEFT, TURN_RIGHT
from envs.targets import load_target_suite
from pipeline.build import networks, parts
from pipeline.build.augment import mirror_half
from pipeline.config.validate import validate
from pipeline.config.resolve import make_config
from pipeline.config.errors import ConfigError
from pipeline.eval.session import Episode, summarise


def target_config(algo="target-dagger", **overrides):
    return make_config(algo, {"image_size": "16,24", **overrides})


def test_target_presets_train_on_seed_001s_protocol_and_evaluate_on_it():
    cfg = target_config()
    validate(cfg)
    train = parts.env_options(cfg)
    assert train["world"] == "target" and train["expert"] == "geodesic"
    assert train["collision_ends_episode"] and train["time_limit"] == 100.0  # 1,000 steps
    assert not train["crop_bottom"]  # the objects hang at eye height
    evaluation = parts.env_options(cfg, evaluation=True)
    assert evaluation["collision_ends_episode"] and evaluation["time_limit"] == 50.0
    indifferent = target_config(**{"world.collisions": "ignore"})
    assert not parts.env_options(indifferent)["collision_ends_episode"]
    assert parts.env_options(indifferent, evaluation=True)["collision_ends_episode"]
    schedule, _ = parts.schedule_and_filter(cfg)
    assert schedule.pass_runs == 50 and schedule.beta0 == 0.9 and schedule.gamma == 0.95
    kind, options = networks.network_spec(cfg)
    assert kind == "siamese" and options["num_scenes"] == 8 and not options["shared_head"]


def test_the_nodes_policy_reads_both_views_and_the_scene():
    cfg = target_config("target-mindagger")
    policy = parts.PolicyFactory(cfg, "nodes", parts.schedule_and_filter(cfg)[0])()
    assert {"pixels", "target", "scene_id", "expert_action"} <= set(policy.in_keys)
    env = parts.world_factory(cfg)(seed=0)
    state = env.reset()
    td = policy(state.clone())
    assert td["logits"].shape == (4,) and 0 <= int(td["action"]) < 4
    # the learner's logits are those of this view, this target and this scene: each changed
    # alone (everything else the same) changes them, and the same inputs give the same ones
    logits = lambda changes: policy(state.clone().update(changes))["logits"]
    assert torch.equal(logits({}), td["logits"])
    scenes = len(load_target_suite(cfg.world.train_suite))
    other = env.rollout(40, break_when_any_done=False)
    views = [v for v in other["next", "target"] if not torch.equal(v, state["target"])]
    assert views, "the 40 steps met no other target view"
    for changes in ({"target": views[0]}, {"target": torch.zeros_like(state["target"])},
                    {"scene_id": (state["scene_id"] + 1) % scenes},
                    {"pixels": torch.zeros_like(state["pixels"])}):
        assert not torch.allclose(logits(changes), td["logits"]), \
            f"the policy's logits ignore {set(changes)}"


@pytest.mark.parametrize("overrides, problem", [
    ({"world.expert": "demo"}, "world.expert='demo': the target scenes have no demonstration"),
    ({"world.test_suite": "target-heldout-scenes"}, "set net.shared_head=true"),
    ({"world.test_suite": "course-test"}, "no such target suite"),
])
def test_bad_target_options_are_refused_with_the_fix(overrides, problem):
    with pytest.raises(ConfigError, match=problem.replace("(", r"\(").replace(")", r"\)")):
        validate(target_config(**overrides))


def test_a_shared_head_evaluates_on_scenes_never_trained_on():
    cfg = target_config(**{"world.test_suite": "target-heldout-scenes",
                           "net.shared_head": "true"})
    validate(cfg)
    kind, options = networks.network_spec(cfg)
    assert kind == "siamese" and options["shared_head"]
    network = networks.build_network(kind, options)
    assert network.num_scenes == 1 and len(network.heads) == 1  # not one per training scene
    # it drives an episode of a held-out scene, with the evaluation's policy: any scene id
    # (none of the training scenes', none a head of its own) gives the same logits
    policy = parts.PolicyFactory(cfg, "eval").wrap(network)
    env = parts.world_factory(cfg, cfg.world.test_suite)(seed=0)
    trained = {scene.name for scene in load_target_suite(cfg.world.train_suite)}
    held_out = {getattr(scene, "name", scene) for scene in env.task.scenes}
    assert held_out and not trained & held_out  # scenes it never saw
    td = env.reset()
    for _ in range(8):
        td = policy(td)
        assert td["logits"].shape == (4,) and torch.isfinite(td["logits"]).all()
        assert 0 <= int(td["action"]) < 4
        for scene in (0, 7, 8, 100):  # 8 training scenes; 100: far beyond any
            again = policy(td.clone().update({"scene_id": torch.tensor(scene)}))
            assert torch.allclose(again["logits"], td["logits"])
        td = env.step(td)["next"]
        if td["done"].any():
            break


def test_mirror_flips_the_view_and_the_target_view_of_the_same_rows():
    g = torch.Generator().manual_seed(0)
    pixels = torch.randint(0, 256, (64, 4, 6, 3), generator=g, dtype=torch.uint8)
    target = torch.randint(0, 256, (64, 4, 6, 3), generator=g, dtype=torch.uint8)
    labels = torch.full((64,), TURN_LEFT)
    batch = TensorDict({"pixels": pixels.clone(), "target": target.clone(),
                        "expert_action": labels.clone()}, [64])
    mirror_half(batch, torch.Generator().manual_seed(1), pixels_key=("pixels", "target"))
    flipped = batch["expert_action"] == TURN_RIGHT
    assert 0 < int(flipped.sum()) < 64
    for key, before in (("pixels", pixels), ("target", target)):
        assert torch.equal(batch[key][flipped], before[flipped].flip(2))
        assert torch.equal(batch[key][~flipped], before[~flipped])


def test_target_metrics_count_collisions_and_path_length_over_successes():
    episodes = [Episode(success=True, steps=40, start_distance=4.0, path_length=5.0),
                Episode(success=True, steps=20, start_distance=2.0, path_length=2.0),
                Episode(success=False, steps=7, start_distance=3.0, path_length=1.0,
                        collision=True),
                Episode(success=False, steps=500, start_distance=6.0, path_length=30.0)]
    result = summarise(episodes)
    assert result["collision_rate"] == 0.25
    assert result["success_length"] == 30.0  # steps, over the two successes
    assert result["path_ratio"] == pytest.approx((5 / 4 + 1.0) / 2)
    none = summarise(episodes[2:])
    assert math.isnan(none["path_ratio"]) and math.isnan(none["success_length"])
