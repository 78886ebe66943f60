"""Our worlds for outside learners (envs.gym_common, envs.outside): observation keys, the
compass sensor, course selection at reset, the expert as a policy object, the turn-reversal
wrapper and the evaluation any policy is scored with."""

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

import envs
from envs.actions import FORWARD, TURN_LEFT, TURN_RIGHT
from envs.outside import ExpertPolicy, NoReversal, evaluate
from losses.transforms import Compass

TINY = {"image_size": (16, 16), "suite": "course-test", "depth": False}


def make(**options):
    return gymnasium.make("mindagger/Course-v0", **{**TINY, **options})


def test_one_observation_key_gives_its_plain_space_and_the_same_pixels():
    plain, full = make(obs_keys=("pixels",)), make()
    assert plain.observation_space == full.observation_space["pixels"]
    assert isinstance(plain.observation_space, gymnasium.spaces.Box)
    obs, _ = plain.reset(seed=4)
    assert np.array_equal(obs, full.reset(seed=4)[0]["pixels"])
    assert plain.observation_space.contains(obs)
    keys = make(obs_keys=("velocity", "pixels")).reset(seed=0)[0].keys()
    assert sorted(keys) == ["pixels", "velocity"]


@pytest.mark.parametrize("keys, words", [(("pixels", "lidar"), "unknown ['lidar']"),
                                         (("heading",), "privileged_obs=True"), ((), "no key")])
def test_an_unknown_or_privileged_key_is_refused_naming_the_valid_ones(keys, words):
    with pytest.raises(ValueError, match="this env observes") as err:
        make(obs_keys=keys)
    assert words in str(err.value)


def test_the_compass_reads_what_our_network_reads():
    env = make(compass=True)
    torch_env = envs.make_env(seed=0, **TINY).append_transform(Compass())
    obs, info = env.reset(seed=7)
    td = torch_env.reset()
    torch_env.set_seed(7)
    td = torch_env.reset()
    assert np.array_equal(obs["compass"], td["compass"].numpy())
    heading = float(info["heading"][0])
    assert obs["compass"] == pytest.approx([np.cos(heading), np.sin(heading)], abs=1e-6)
    for _ in range(3):
        obs, *_ , info = env.step(TURN_LEFT)
        td = torch_env.step(td.set("action", torch.tensor(TURN_LEFT)))["next"]
        assert np.array_equal(obs["compass"], td["compass"].numpy())
    assert "compass" not in make().observation_space.spaces


def test_reset_options_choose_the_course_by_index_or_name_for_that_reset_only():
    env = make()
    _, info = env.reset(seed=0, options={"layout": 3})
    assert int(info["layout_id"]) == 3 and info["layout_name"] == "course-test/003"
    _, info = env.reset(seed=0, options={"layout": "course-test/006"})
    assert int(info["layout_id"]) == 6
    drawn = {int(env.reset(seed=s)[1]["layout_id"]) for s in range(12)}
    assert len(drawn) > 1  # without the option the env draws again
    # the same episode as the TorchRL evaluation's select_layout + seed
    torch_env = envs.make_env(**TINY)
    torch_env.select_layout(3)
    torch_env.set_seed(11)
    obs, _ = env.reset(seed=11, options={"layout": 3})
    assert np.array_equal(obs["pixels"], torch_env.reset()["pixels"].numpy())


@pytest.mark.parametrize("options, words", [({"layuot": 1}, "unknown keys"),
                                            ({"layout": 10}, "out of range"),
                                            ({"layout": "course-test/999"}, "no course"),
                                            ({"layout": 1.5}, "give an index")])
def test_a_bad_reset_option_raises_naming_the_valid_ones(options, words):
    with pytest.raises(ValueError, match=words):
        make().reset(seed=0, options=options)
    with pytest.raises(ValueError, match=words):  # TorchRL's env takes the same options
        envs.make_env(**TINY).reset(options=options)


def test_course_selection_works_through_make_vec_and_torchrl_gymenv():
    vec = gymnasium.make_vec("mindagger/Course-v0", num_envs=2, vectorization_mode="sync",
                             **TINY)
    _, info = vec.reset(seed=0, options={"layout": 5})
    assert list(info["layout_id"]) == [5, 5]
    vec.close()
    wrapped = GymEnv("mindagger/Course-v0", obs_keys=("pixels", "velocity"), **TINY)
    assert wrapped.reset(options={"layout": 2})["pixels"].shape == (16, 16, 3)
    check_env_specs(wrapped)


@pytest.mark.parametrize("options", [{"obs_keys": ("pixels",)}, {"compass": True},
                                     {"privileged_obs": True, "obs_keys": ("pixels", "heading")},
                                     {"view_for": "NatureCNN", "image_size": (36, 36)}])
def test_the_gymnasium_and_torchrl_checkers_pass_with_each_new_option(options):
    check_env(make(**options).unwrapped, skip_render_check=True)
    check_env_specs(GymEnv("mindagger/Course-v0", **{**TINY, **options}))


def test_a_view_too_small_for_naturecnn_is_refused_with_the_fix():
    with pytest.raises(ValueError, match="NatureCNN takes at least 36x36.*image_size"):
        make(view_for="NatureCNN", image_size=(48, 64), crop_bottom=True)
    assert make(view_for="NatureCNN", image_size=(72, 64), crop_bottom=True) is not None
    with pytest.raises(ValueError, match="view_for='ResNet' is unknown"):
        make(view_for="ResNet")


def _labels(info, n):
    return np.asarray(info["expert_action"]).reshape(n)


def test_the_expert_object_acts_as_the_label_over_an_async_vector_env_across_auto_resets():
    vec = gymnasium.make_vec("mindagger/Course-v0", num_envs=2, vectorization_mode="async",
                             **TINY, time_limit=0.6, spawn_anywhere=0.5)
    expert = ExpertPolicy(vec)
    assert expert.observation_space == vec.single_observation_space
    obs, info = vec.reset(seed=3)
    ends = 0
    try:
        for step in range(40):
            actions, state = expert.predict(obs, None, None, deterministic=True)
            assert state is None and actions.shape == (2,)
            assert np.array_equal(actions, _labels(info, 2)), step
            obs, _, terminated, truncated, info = vec.step(actions)
            ends += int(np.sum(terminated | truncated))
    finally:
        vec.close()
    assert ends >= 4  # 6-step episodes: the check ran through auto-resets on both envs


def test_the_expert_reads_a_single_env_an_sb3_vec_env_and_the_buzz_wire():
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = NoReversal(make())  # through a wrapper
    obs, info = env.reset(seed=0)
    assert int(ExpertPolicy(env).predict(obs)[0]) == int(info["expert_action"])
    venv = DummyVecEnv([lambda: make(), lambda: make()])
    obs = venv.reset()
    labels = [int(e.unwrapped._label) for e in venv.envs]
    assert list(ExpertPolicy(venv)(obs)[0]) == labels
    sb3 = ExpertPolicy(venv).as_sb3_policy()  # what imitation's SimpleDAggerTrainer.train takes
    assert list(sb3.predict(obs, deterministic=True)[0]) == labels
    assert sb3.observation_space == venv.observation_space and not list(sb3.parameters())
    with pytest.raises(ValueError, match="batch of 3"):
        ExpertPolicy(venv).predict(np.zeros((3, 16, 16, 3), np.uint8))
    wire = gymnasium.make("mindagger/BuzzWire-v0", suite="wire-sine-50", image_size=(16, 16))
    obs, info = wire.reset(seed=0, options={"layout": 2})
    assert int(info["wire_id"]) == 2
    for _ in range(5):
        action = ExpertPolicy(wire).predict(obs)[0]
        assert int(action) == int(info["expert_action"])
        obs, _, _, _, info = wire.step(action)


def test_no_reversal_masks_and_replaces_the_opposite_turn():
    env = NoReversal(make())
    env.reset(seed=0)
    assert env.action_masks().all()
    env.step(TURN_LEFT)
    assert list(env.action_masks()) == [True, True, True, False]
    *_, info = env.step(TURN_RIGHT)
    assert info["reversal_blocked"] and env.last_action == FORWARD
    *_, info = env.step(TURN_RIGHT)  # after forward, a turn either way is allowed
    assert not info["reversal_blocked"]
    with pytest.raises(TypeError, match="Discrete\\(4\\)"):
        NoReversal(gymnasium.make("mindagger/BuzzWire-v0", image_size=(16, 16)))


def test_evaluate_scores_any_policy_with_the_protocol_and_repeats():
    records = []
    expert = evaluate(lambda obs: FORWARD, layouts=[0, 1], episodes=2, seed=5, records=records,
                      **TINY, obs_keys=("pixels",))
    assert expert["episodes"] == 4 and [r["seed"] for r in records] == [5, 6, 15, 16]
    assert [r["layout"] for r in records] == [0, 1, 0, 1]
    env = make(privileged_obs=True)  # pi_t's label in the observation: a perfect teacher
    labelled = evaluate(lambda obs: int(obs["expert_action"]), env, layouts=[0, 1, 2], seed=0)
    assert labelled["successes"] == 3 and labelled["accuracy"] == 1.0
    assert labelled["success_lo"] < 1.0 == labelled["success_hi"]
    scores = evaluate(lambda obs: np.eye(4)[int(obs["expert_action"])], env, layouts=[0, 1, 2])
    assert scores == labelled  # four scores: their argmax is the action
    with pytest.raises(ValueError, match="env is given"):
        evaluate(lambda obs: 0, env, suite="course-test")


def test_evaluate_applies_no_reversal_only_when_asked():
    def wobble(obs):  # turns left and right in turn: a two-step cycle on the spot
        wobble.t += 1
        return TURN_LEFT if wobble.t % 2 else TURN_RIGHT
    wobble.t, stuck, ruled = 0, [], []
    evaluate(wobble, layouts=[0], seed=0, records=stuck, **TINY, time_limit=2.0)
    wobble.t = 0
    evaluate(wobble, layouts=[0], seed=0, no_reversal=True, records=ruled, **TINY, time_limit=2.0)
    assert stuck[0]["path_length"] < 0.05  # turning on the spot
    assert ruled[0]["path_length"] > 1.0  # every other step became forward
