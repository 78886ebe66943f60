"""Reinforcement-learning pipelines: a smoke run per ALGO (train, evaluate, checkpoint, resume),
the frame-once replay memory (bytes per transition, transitions, n-step, reopen), options."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.transforms import Transform

from collectors import AgentNodeError
from losses import make_egreedy_policy, make_q_network

from pipeline.__main__ import main, make_trainer
from pipeline.config import ConfigError
from pipeline.evaluate import METRICS, NetAgent, evaluate_agent
from pipeline.reporting.figures import read_metrics
from collectors.frame_replay import SCALARS, FrameReplay
from pipeline.rl_common import NavEnvFactory
from pipeline.rl_config import RL_ALGOS, make_rl_config, rl_help_text
from collectors.rl_nodes import EvalModePolicy, RLNodes
from pipeline.rundir import RunDir

TINY = {"frames_per_batch": "16", "world.time_limit": "3", "eval.every_minutes": "10",
        "eval.layouts": "1", "eval.episodes": "2", "progress": "false", "minutes": "0"}
PER_ALGO = {
    "dqn": {"world.image_size": "16,32", "replay.capacity": "2000", "replay.min_size": "32",
            "replay.batch_size": "16", "replay.updates_per_batch": "2", "loss.n_steps": "3",
            "loss.double_dqn": "true"},
    "ppo": {"world.image_size": "24,32", "onpolicy.batches": "2", "onpolicy.epochs": "2"},
    "a3c": {"world.image_size": "24,32"},
}
WEIGHTS = {"dqn": "loss", "ppo": "network", "a3c": "network"}  # checkpoint entry
SCALAR_BYTES = sum(torch.empty(0, dtype=d).element_size() for d in SCALARS.values())


def tiny_run(tmp_path, algo, **extra):
    config = make_rl_config(algo, {**TINY, **PER_ALGO[algo], "runs_dir": str(tmp_path),
                                   "run_name": algo, "learner_updates": "8", **extra})
    return RunDir.create(config)


@pytest.mark.parametrize("algo", RL_ALGOS)
def test_algo_trains_evaluates_writes_artefacts_and_resumes(tmp_path, algo):
    run = tiny_run(tmp_path, algo)
    trainer = make_trainer(run)
    initial = {k: v.clone() for k, v in trainer.state()[WEIGHTS[algo]].items()}
    first = trainer.train()
    assert first["learner_updates"] == 8 and first["frames"] > 0
    saved = torch.load(run.checkpoint_path, weights_only=False)[WEIGHTS[algo]]
    assert any(not torch.equal(saved[k], v) for k, v in initial.items())  # it learned
    assert set(METRICS) | {"return", "return_std", "reward_curve_std"} <= set(first)
    assert 0.0 <= first["success"] <= 1.0 and first["episodes"] == 2
    assert first["train_episodes"] >= 1 and math.isfinite(first["reward_curve_std"])
    assert 0 <= first["policy_lag_mean"] <= first["policy_lag_max"]
    assert first["frames_per_second"] > 0 and "frames_to_50pct" in first
    for name in ("config.json", "metrics.csv", "episodes.csv", "checkpoints/last.pt",
                 "figures/figure-frames.png", "figures/figure-episodes.png"):
        assert (run.path / name).exists(), name
    assert list((run.path / "videos").glob("*.mp4"))
    assert list((run.path / "logs").rglob("*.csv"))  # TorchRL CSV logger

    resumed = RunDir.open(run.path, {"learner_updates": "16"})
    assert resumed.config.algo == algo
    second = make_trainer(resumed).train()
    assert second["learner_updates"] == 16 and second["frames"] > first["frames"]
    assert second["train_episodes"] >= first["train_episodes"]
    metrics = read_metrics(run.metrics_csv)
    assert metrics["evaluation"].tolist() == [0, 1]
    if algo == "dqn":  # the replay memory was reopened and grew; each frame stored once
        assert second["replay_size"] > first["replay_size"]
        assert second["replay_bytes_per_transition"] <= (1.2 * second["frame_bytes"]
                                                         + SCALAR_BYTES)
        assert 0.0 < second["epsilon"] < 1.0


def test_dqn_runs_on_labmaze_with_sparse_rewards(tmp_path):
    run = tiny_run(tmp_path, "dqn", **{"world.train_suite": "labmaze-static",
                                       "world.test_suite": "labmaze-static",
                                       "world.random_spawn": "true", "world.reward": "sparse",
                                       "eval.video": "false"})
    result = make_trainer(run).train()
    assert result["learner_updates"] == 8 and result["episodes"] == 2


# -- the replay memory ---------------------------------------------------------------------
def _codes(codes, hw):
    """Frames whose first pixel spells the integer ``code`` (24 bits) over ``hw``."""
    x = torch.tensor(codes, dtype=torch.int64)
    rgb = torch.stack([(x >> 16) & 255, (x >> 8) & 255, x & 255], -1).to(torch.uint8)
    return rgb[:, None, None, :].expand(-1, *hw, 3).clone()


def _decode(pixels):
    p = pixels[:, 0, 0].long()
    return (p[:, 0] << 16) | (p[:, 1] << 8) | p[:, 2]


def worker_batches(node, lengths, steps_per_batch, hw):
    """A worker's batches over episodes of ``lengths``: frame code = episode * 1000 + t,
    action t % 4, reward t; even episodes terminate, odd ones are truncated."""
    steps = []
    for e, length in enumerate(lengths):
        ep = (node * 100 + e) * 1000
        steps += [(ep + t, t % 4, float(t), t == length - 1 and e % 2 == 0,
                   t == length - 1 and e % 2 == 1, node * 1000 + e) for t in range(length)]
    for i in range(0, len(steps) - steps_per_batch + 1, steps_per_batch):
        c, a, r, term, trunc, traj = (list(v) for v in zip(*steps[i:i + steps_per_batch]))
        col = lambda v, d: torch.tensor(v, dtype=d).unsqueeze(-1)
        yield TensorDict({
            "pixels": _codes(c, hw), "action": torch.tensor(a),
            "node_id": torch.full((len(c),), node), ("collector", "traj_ids"): torch.tensor(traj),
            ("next", "pixels"): _codes([v + 1 for v in c], hw),
            ("next", "reward"): col(r, torch.float32),
            ("next", "terminated"): col(term, torch.bool),
            ("next", "truncated"): col(trunc, torch.bool),
            ("next", "done"): col([x or y for x, y in zip(term, trunc)], torch.bool)},
            [len(c)])


def fill(replay, hw, steps_per_batch=32):
    rng = np.random.default_rng(0)
    streams = [worker_batches(n, rng.integers(10, 60, 30).tolist(), steps_per_batch, hw)
               for n in (0, 1)]
    for pair in zip(*streams):  # two workers' batches interleaved, as the collector yields
        for batch in pair:
            replay.extend(batch)


def test_replay_stores_each_frame_once(tmp_path):
    hw = (24, 64)  # DQN's default view: 48x64 rendered, bottom half kept
    replay = FrameReplay(tmp_path / "replay", hw, capacity=5_000)
    fill(replay, hw)
    frame = hw[0] * hw[1] * 3
    per_transition = replay.bytes_per_transition()  # memmap file bytes / row x rows / step
    print(f"\nbytes per transition {per_transition:.0f} = {per_transition / frame:.3f} x "
          f"one raw uint8 frame ({frame} B); scalars {SCALAR_BYTES} B/row")
    assert replay.storage_bytes() == replay.capacity * (frame + SCALAR_BYTES)
    assert per_transition <= 1.2 * frame + SCALAR_BYTES
    assert per_transition < 0.6 * (2 * frame)  # what storing s and s' would cost


def test_replay_transitions_and_n_step_targets_follow_the_episodes(tmp_path):
    hw = (4, 5)
    replay = FrameReplay(tmp_path / "replay", hw, capacity=600, seed=1)
    fill(replay, hw, steps_per_batch=8)
    one = replay.sample(512)
    s, s2 = _decode(one["pixels"]), _decode(one["next", "pixels"])
    assert torch.equal(s2, s + 1)  # s' is the next frame of the same episode
    assert torch.equal(one["action"], (s % 1000) % 4)
    assert torch.equal(one["next", "reward"].squeeze(-1), (s % 1000).float())
    gamma = 0.5
    three = replay.sample(512, gamma=gamma, n_steps=3)
    s, s2 = _decode(three["pixels"]), _decode(three["next", "pixels"])
    n = three["steps_to_next_obs"].squeeze(-1)
    assert torch.equal(s2, s + n) and set(n.tolist()) == {1, 2, 3}  # cut at episode ends
    t = (s % 1000).float()
    expected = sum(gamma ** k * (t + k) * (n > k) for k in range(3))
    torch.testing.assert_close(three["next", "reward"].squeeze(-1), expected)
    ended = three["next", "done"].squeeze(-1)
    assert torch.equal(ended, three["next", "terminated"].squeeze(-1)
                       | three["next", "truncated"].squeeze(-1)) and ended.any()
    replay.save()
    again = FrameReplay(tmp_path / "replay", hw, capacity=600)
    assert torch.equal(again.successor, replay.successor) and len(again) == len(replay)
    with pytest.raises(ValueError, match="same capacity"):
        FrameReplay(tmp_path / "replay", hw, capacity=700)


# -- options -------------------------------------------------------------------------------
@pytest.mark.parametrize("algo, args, fragment", [
    ("ppo", ["replay.capacity=5"], "applies to algo dqn only"),
    ("dqn", ["loss.depth_coef=0"], "applies to algo ppo/a3c only"),
    ("a3c", ["clip_epsilon=0.1"], "applies to algo ppo only"),
    ("ppo", ["loss.depth_cof=0"], "did you mean 'loss.depth_coef'"),
    ("dqn", ["gamma=soon"], "loss.gamma='soon': expected float"),
    ("dqn", ["replay.min_size=10", "replay.batch_size=64"], "replay.min_size=10"),
    ("ppo", ["image_size=16,16"], "at least 20x20"),
    ("ppo", ["minutes=0"], "no budget"),
])
def test_bad_options_fail_before_any_work(tmp_path, capsys, algo, args, fragment):
    assert main(["train", "--algo", algo, f"runs_dir={tmp_path}", *args]) == 2
    assert fragment in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_options_listing_aliases_and_resume_rules(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["train", "--algo", "ppo", "--help"])
    listing = capsys.readouterr().out
    assert "loss.depth_coef=1.0" in listing and "replay.capacity" not in listing
    assert "replay.capacity=100000" in rl_help_text("dqn")
    assert make_rl_config("ppo", {"depth_coef": "0"}).loss.depth_coef == 0.0  # plain leaf
    run = tiny_run(tmp_path, "ppo")
    with pytest.raises(ConfigError, match="cannot change on resume"):
        RunDir.open(run.path, {"loss.gamma": "0.5"})
    assert RunDir.open(run.path, {"minutes": "3"}).config.minutes == 3.0


class Forward(torch.nn.Module):
    def forward(self, pixels):
        return torch.tensor([[5.0, 0.0, 0.0, 0.0]]).expand(pixels.shape[0], 4)


def test_evaluate_agent_seeds_several_episodes_per_layout():
    corridor = "*******\n*S...G*\n*.....*\n*******"
    result = evaluate_agent(NetAgent(Forward()), {"image_size": (24, 24), "depth": False,
                                                  "layouts": (corridor,)}, episodes_per_layout=3)
    assert result["episodes"] == 3 and result["success"] == 1.0
    assert result["return"] == pytest.approx(10.0) and result["return_std"] == 0.0


# -- collector workers ---------------------------------------------------------------------
class FailAtStep(Transform):
    """Test fault: raise at the ``step``-th env step."""

    def __init__(self, step):
        super().__init__()
        self.step, self.count = step, 0

    def _step(self, tensordict, next_tensordict):
        self.count += 1
        if self.count >= self.step:
            raise RuntimeError("injected failure")
        return next_tensordict


class Faulty:
    def __call__(self):
        return FailAtStep(20)


def test_a_failing_worker_stops_the_batches_with_its_traceback(tmp_path):
    factory = NavEnvFactory("course-train", "static", {"image_size": (16, 16), "depth": False},
                            Faulty())
    policy = EvalModePolicy(make_egreedy_policy(make_q_network(in_hw=(16, 16))))
    nodes = RLNodes(factory, policy, num_nodes=2, run_dir=tmp_path, frames_per_batch=8)
    try:
        with pytest.raises(AgentNodeError, match="injected failure") as failure:
            for _ in nodes.start().batches():
                pass
    finally:
        nodes.shutdown()
    assert "test_pipeline_rl.py" in failure.value.worker_traceback
