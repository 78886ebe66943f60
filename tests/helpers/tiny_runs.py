"""Tiny runs shared by the training, compass, determinism and fault tests: each family's
smallest options (``COMMON``, ``FAMILY``), a config of an ``ALGO=`` preset
(:func:`tiny_config`), its ``pipeline train`` arguments (:func:`args_of`), the check of a
command's one error line (:func:`one_line`) and of a run's ``policy.pt``
(:func:`agent_matches_policy_file`)."""

import torch

from pipeline.build import networks, parts
from pipeline.eval.agent import load_agent
from pipeline.config.algorithms import DQN, IMITATION, WIRE
from pipeline.config.resolve import make_config

COMMON = {"eval.every_minutes": "10", "eval.layouts": "1", "log.progress": "false",
          "minutes": "0", "log.every_updates": "5"}
FAMILY = {
    # 3-second (30-step) episodes: every evaluation and node run of a smoke test is short
    "imitation": {"image_size": "16,32", "nodes": "1", "batch_size": "16", "min_size": "16",
                  "updates_per_push": "5", "time_limit": "3"},
    "dqn": {"image_size": "24,32", "frames_per_batch": "16", "time_limit": "3", "eval.episodes": "2",
            "replay.capacity": "2000", "replay.min_size": "32", "batch_size": "16",
            "updates_per_batch": "2", "n_steps": "3", "double_dqn": "true"},
    "ac": {"image_size": "24,32", "frames_per_batch": "16", "time_limit": "3",
           "eval.episodes": "2"},
    # the buzz wire: 16x16 views, 20-step episodes, a FENet of 64 views trained for ~1 s
    "wire": {"image_size": "16,16", "frames_per_batch": "16", "buzzwire.max_steps": "20",
             "replay.capacity": "2000", "replay.min_size": "32", "batch_size": "16",
             "updates_per_batch": "2", "n_steps": "3", "eval.video": "true",
             "buzzwire.fenet_minutes": "0.02", "buzzwire.fenet_images": "64"},
}
UPDATES = 12
#: Baselines that train nothing (seed 001's random walk): a budget of frames, no update.
UNTRAINED = ("target-random",)


def tiny_config(tmp_path, algo, **extra):
    family = "imitation" if algo in IMITATION else (
        "dqn" if algo == "dqn" else "wire" if algo in WIRE else "ac")
    budget = {"frames": "64"} if algo in UNTRAINED else {"learner_updates": str(UPDATES)}
    return make_config(algo, {**COMMON, **FAMILY[family], "runs_dir": str(tmp_path),
                              "run_name": algo, **budget, **extra})


def agent_matches_policy_file(run, algo):
    """``policy.pt`` alone (weights_only) rebuilds a network acting as ``load_agent`` does."""
    payload = torch.load(run.policy_path, weights_only=True)
    network = networks.build_network(payload["network"], payload["network_options"])
    network.load_state_dict(payload["state_dict"])
    network.eval()
    env = parts.world_factory(run.config, run.config.world.test_suite)(seed=3)
    greedy = ({"eval.greedy": "true"} if algo in ("ppo", "a3c", "target-a3c")
              else {"eval.epsilon": "0"} if algo in DQN else {})
    agent = load_agent(run.path, **greedy)
    td = env.reset()
    for _ in range(5):
        agent.reset()
        action = agent.act(td)
        if algo in UNTRAINED:  # the random walk samples: any of the four actions
            assert 0 <= action < 4
        else:
            assert action == network_action(network, payload["network"], td)
        td = env.rand_step(td)["next"]


@torch.no_grad()
def network_action(network, kind, td) -> int:
    if kind == "seed000":
        compass = (td["compass"][None],) if network.compass else ()
        return int(network(td["pixels"][None], *compass).argmax(-1))
    if kind == "siamese":
        return int(network(td["pixels"][None], td["target"][None], td["scene_id"][None]).argmax(-1))
    if kind in networks.Q_NETWORKS:
        return int(network(td.clone())["action"])
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    policy = parts.nav_policy(network)
    from pipeline.eval.agent import Agent

    inputs = Agent(policy)._input(td, 0.0)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return int(policy(inputs)["action"])


def one_line(capsys, rc, expected_rc, *fragments) -> str:
    """The command's one error line, checked: exit status, nothing else on stderr."""
    err = capsys.readouterr().err
    lines = [l for l in err.strip().splitlines() if not l.startswith(("run directory:", "note:"))]
    assert rc == expected_rc, err[-3000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), err[-3000:]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def args_of(algo: str, tmp_path, name: str, **extra) -> list[str]:
    family = {"dqn": "dqn", "ppo": "ac", "a3c": "ac"}.get(algo, "imitation")
    options = {**COMMON, **FAMILY[family], "runs_dir": str(tmp_path), "run_name": name,
               "deterministic": "true", "eval.video": "false", "learner_updates": "6", **extra}
    return ["train", "--algo", algo, *[f"{k}={v}" for k, v in options.items()]]
