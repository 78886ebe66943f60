"""Held-out evaluation through the TorchRL env + policy module (pipeline.eval.session), in this
process and in its own (pipeline.eval.process.Evaluator), on tiny course-test worlds; the
NavTask-driving oracle (navtask_oracle) is the reference of its decisions and sums."""

import math
import os
import signal
import time

import pytest
import torch
from tests.helpers.eval_factories import (BrokenFactory, EGreedyFactory, HeldOutEnv,
                                          MixtureFactory, NavEnvTransforms, NavPolicyFactory,
                                          expert_driver)
from tests.helpers.navtask_oracle import RecurrentAgent, evaluate

from envs.core import NavConfig, NavTask, expert_success
from losses import NavNetConfig, Seed000Net, make_nav_a3c_d1d2
from pipeline.eval.session import METRICS, EvalSpec, evaluate_policy, load_weights, wilson_interval
from pipeline.eval.process import EvaluationError, Evaluator
from pipeline.reporting.video import read_video


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


SMALL = {"image_size": (32, 32), "crop_bottom": True, "depth": False}  # 16x32 views
IN_HW = (16, 32)


@pytest.fixture(scope="module")
def frames():
    """Views of course-test/0 (a random walk), to calibrate batch norms with."""
    torch.manual_seed(0)  # the random actions
    return HeldOutEnv(**SMALL, time_limit=4.0)(seed=0).rollout(40).get("pixels")


def mixture_weights(frames, seed=0):
    """A MixturePolicy's state_dict (its 'learner.*' entries) for a seeded Seed000Net whose
    batch-norm statistics are fitted to ``frames`` (at initialisation it always takes one
    action; fitted, it turns both ways and drives forward and back)."""
    torch.manual_seed(seed)
    policy = MixtureFactory(IN_HW)()
    for module in policy.learner.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.momentum = None  # cumulative average over the calls
    with torch.no_grad():
        policy.learner.train()(frames)
    return policy.state_dict()


def mixture_spec(layouts=None, seed=0, time_limit=3.0, **options):
    return EvalSpec(HeldOutEnv(**SMALL, time_limit=time_limit, **options),
                    MixtureFactory(IN_HW), layouts=layouts, seed=seed)


def test_wilson_interval_matches_hand_computed_values():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(0, 10) == (0.0, pytest.approx(0.2775, abs=1e-4))
    assert wilson_interval(10, 10) == (pytest.approx(0.7225, abs=1e-4), 1.0)
    assert wilson_interval(1, 1)[1] == 1.0 and wilson_interval(0, 1)[0] == 0.0
    with pytest.raises(ValueError, match="successes=11"):
        wilson_interval(11, 10)
    with pytest.raises(ValueError, match="n=0"):
        wilson_interval(0, 0)


def test_spec_and_weights_are_checked_with_clear_errors():
    env, policy = HeldOutEnv(**SMALL), MixtureFactory(IN_HW)
    with pytest.raises(ValueError, match="episodes=0 must be at least 1"):
        EvalSpec(env, policy, episodes=0)
    with pytest.raises(ValueError, match="exploration='greedy' is unknown"):
        EvalSpec(env, policy, exploration="greedy")
    with pytest.raises(ValueError, match="layouts is empty"):
        EvalSpec(env, policy, layouts=[])
    mixture = policy()
    bare = Seed000Net(IN_HW, dropout=0.0).state_dict()  # the network's, not the module's
    with pytest.raises(ValueError, match=r"missing keys .*learner\..*lack the prefix 'learner\.'"):
        load_weights(mixture, bare)
    partial = dict(mixture.state_dict())
    partial.pop(next(iter(partial)))
    with pytest.raises(ValueError, match="missing keys"):
        load_weights(mixture, partial)
    load_weights(mixture, partial, strict=False)  # non-strict tolerates a few missing keys


def test_layout_index_out_of_range_names_the_suite_size():
    spec = EvalSpec(HeldOutEnv(**SMALL, time_limit=1.0), expert_driver, layouts=[0, 12])
    with pytest.raises(ValueError, match=r"layouts \[12\] are out of range: .* 10 layouts"):
        evaluate_policy(spec, {})
    env = HeldOutEnv(**SMALL)(seed=0)
    with pytest.raises(ValueError, match="layout index 10 is out of range.*10 layouts"):
        env.select_layout(10)
    env.select_layout(3)
    assert int(env.reset()["layout_id"]) == 3
    env.select_layout(None)


def test_the_expert_driver_succeeds_where_pi_t_does():
    layouts = [0, 3, 5]
    task = NavTask(NavConfig(**SMALL, suite="course-test", time_limit=30.0), seed=0)
    expected = [expert_success(task, [i]) for i in layouts]
    spec = EvalSpec(HeldOutEnv(**SMALL, time_limit=30.0), expert_driver, layouts=layouts)
    result = evaluate_policy(spec, {})
    assert set(result) == set(METRICS) and all(isinstance(v, float) for v in result.values())
    assert result["success"] == pytest.approx(sum(expected) / len(layouts))
    assert result["successes"] == sum(expected) and result["episodes"] == len(layouts)
    assert result["accuracy"] == 1.0  # it executes pi_t's label at every step
    assert result["success_lo"] <= result["success"] <= result["success_hi"]
    lo, hi = wilson_interval(int(result["successes"]), len(layouts))
    assert (result["success_lo"], result["success_hi"]) == (lo, hi)
    assert result["return"] == pytest.approx(10.0 * result["success"] - 10 * result["death_rate"])


@pytest.mark.parametrize("no_reversal", [False, True])
def test_the_mixture_policy_reproduces_the_navtask_oracle(no_reversal, frames):
    weights = mixture_weights(frames, seed=3)
    net = Seed000Net(IN_HW, dropout=0.0)
    net.load_state_dict({k[len("learner."):]: v for k, v in weights.items()})
    old = evaluate(net, {**SMALL, "time_limit": 3.0}, seed=7, no_reversal=no_reversal)
    spec = EvalSpec(HeldOutEnv(**SMALL, time_limit=3.0), MixtureFactory(IN_HW, no_reversal),
                    seed=7)
    new = evaluate_policy(spec, weights)
    assert {key: new[key] for key in old} == old  # exactly: the same decisions and sums
    assert 0.0 < old["accuracy"] < 1.0 and old["episodes"] == 10


def test_repeated_evaluations_are_identical_with_random_textures_and_rng_is_left_alone(frames):
    spec = mixture_spec(layouts=[1, 2], textures="random", time_limit=2.0)
    spec.episodes = 2
    weights = mixture_weights(frames, seed=1)
    torch.manual_seed(123)
    state = torch.get_rng_state()
    first = evaluate_policy(spec, weights)
    assert torch.equal(torch.get_rng_state(), state)  # the caller's torch RNG is untouched
    assert same_metrics(evaluate_policy(spec, weights), first)
    assert first["episodes"] == 4


def test_the_greedy_recurrent_actor_reproduces_the_navtask_oracle():
    config = NavNetConfig(in_hw=(24, 32))
    options = {"image_size": (24, 32), "depth": False, "time_limit": 2.0}
    torch.manual_seed(1)
    weights = NavPolicyFactory(config)().state_dict()
    nav = make_nav_a3c_d1d2(config)
    nav.policy.load_state_dict(weights)  # the actor shares the core's modules
    old = evaluate(RecurrentAgent(nav), options, seed=2, layouts=[0, 4], episodes=2)
    env = HeldOutEnv(**options, transforms=NavEnvTransforms(config))
    spec = EvalSpec(env, NavPolicyFactory(config), layouts=[0, 4], episodes=2, seed=2)
    new = evaluate_policy(spec, weights)
    assert {key: new[key] for key in old} == old  # the LSTM state, previous action and reward
    assert old["episodes"] == 4 and 0.0 < old["accuracy"] < 1.0  # it turns and drives


@pytest.mark.parametrize("exploration", ["random", "deterministic"])
def test_the_recurrent_actor_runs_and_repeats(exploration, tmp_path):
    config = NavNetConfig(in_hw=(24, 32))
    env = HeldOutEnv(image_size=(24, 32), depth=False, time_limit=2.0,
                     transforms=NavEnvTransforms(config))
    spec = EvalSpec(env, NavPolicyFactory(config), layouts=[0, 4], episodes=2,
                    exploration=exploration)
    torch.manual_seed(0)
    weights = NavPolicyFactory(config)().state_dict()
    video = tmp_path / "first.mp4"
    first = evaluate_policy(spec, weights, video_path=video)
    assert same_metrics(evaluate_policy(spec, weights), first)
    assert first["episodes"] == 4 and 0.0 <= first["accuracy"] <= 1.0
    frames, _, image = read_video(video)
    assert image is not None and frames >= 2  # the decisions of episode 0, then its last view


def work_while_busy(evaluator, limit):
    """Matmuls in this process while the evaluator is busy; returns how many were done."""
    a, count, start = torch.randn(64, 64), 0, time.monotonic()
    while evaluator.busy and time.monotonic() - start < limit:
        a = torch.tanh(a @ a)
        count += 1
    return count


def same_metrics(a: dict, b: dict) -> bool:
    """Equal metrics, NaN equal to NaN (e.g. ``path_ratio`` with no success)."""
    nan = lambda v: isinstance(v, float) and math.isnan(v)
    return a.keys() == b.keys() and all(a[k] == b[k] or (nan(a[k]) and nan(b[k])) for k in a)


@pytest.mark.serial
def test_the_evaluator_runs_off_the_main_path_and_matches_in_process(frames):
    spec = mixture_spec(layouts=[0, 1, 2])
    weights = mixture_weights(frames, seed=2)
    with Evaluator(spec) as evaluator:
        start = time.monotonic()
        assert evaluator.submit(weights, {"frames": 100})
        assert time.monotonic() - start < 0.5
        assert evaluator.busy and not evaluator.submit(weights, {"frames": 200})
        assert work_while_busy(evaluator, limit=1.0) > 10  # the main process kept working
        tag, metrics = evaluator.wait(timeout=120)
        assert tag == {"frames": 100} and set(metrics) == set(METRICS)
        assert evaluator.poll() == [] and not evaluator.busy
        niceness = os.getpriority(os.PRIO_PROCESS, 0)
        assert os.getpriority(os.PRIO_PROCESS, evaluator.pid) == min(19, niceness + 10)
        assert evaluator.submit(weights, {"frames": 300})  # the process and env are reused
        tag, again = evaluator.wait(timeout=60)
        assert tag == {"frames": 300} and same_metrics(again, metrics)
        pid = evaluator.pid
        start = time.monotonic()
    assert time.monotonic() - start < 5.0
    assert same_metrics(evaluate_policy(spec, weights), metrics)  # same as in this process
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_a_failing_policy_factory_reaches_the_main_process_with_its_traceback():
    spec = EvalSpec(HeldOutEnv(**SMALL, time_limit=1.0), BrokenFactory())
    with Evaluator(spec) as evaluator:
        assert evaluator.submit({}, {"step": 1})
        with pytest.raises(EvaluationError, match="broke on purpose") as info:
            evaluator.wait(timeout=60)
    assert info.value.tag == {"step": 1}
    assert "Traceback" in info.value.child_traceback and "eval_factories.py" in str(info.value)


@pytest.mark.serial
def test_a_killed_evaluator_is_reported_not_waited_for(frames):
    evaluator = Evaluator(mixture_spec(layouts=[0]))
    try:
        assert evaluator.submit(mixture_weights(frames), {"step": 2})
        os.kill(evaluator.pid, signal.SIGKILL)
        with pytest.raises(EvaluationError, match="died with exit code -9") as info:
            evaluator.wait(timeout=30)
        assert info.value.tag == {"step": 2} and not evaluator.busy
        with pytest.raises(RuntimeError, match="no evaluation in flight"):
            evaluator.wait(timeout=1)
    finally:
        start = time.monotonic()
        evaluator.close()
        assert time.monotonic() - start < 5.0


def test_the_greedy_q_policy_is_the_oracles_greedy_evaluation_when_deterministic():
    torch.manual_seed(4)
    policy = EGreedyFactory(IN_HW)()  # epsilon 1: every action random unless deterministic
    net = next(m for m in policy.modules() if isinstance(m, Seed000Net))
    old = evaluate(net, {**SMALL, "time_limit": 2.0}, seed=5, layouts=[0, 1, 2])
    env = HeldOutEnv(**SMALL, time_limit=2.0)
    spec = EvalSpec(env, EGreedyFactory(IN_HW), layouts=[0, 1, 2], seed=5)
    new = evaluate_policy(spec, policy.state_dict())
    assert {key: new[key] for key in old} == old
    spec.exploration = "random"
    assert evaluate_policy(spec, policy.state_dict())["accuracy"] != old["accuracy"]
