"""The table of algorithms: each ``ALGO=`` name is a named configuration of parts.

A row names the family whose one loop trains it (``imitation``: :mod:`pipeline.loops.imitation`;
``rl``: :mod:`pipeline.loops.rl`), the parts that loop composes — the nodes' schedule and the
dataset's write filter (:mod:`collectors`), the network and the loss (:mod:`losses`) — and its
preset, the option values (:mod:`pipeline.config.options`) that differ from the defaults. The CLI,
the collectors' parts, ``--help`` and the README's table are all read from here; a new
algorithm is a new row.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.config.errors import ConfigError

#: The imitation family in seed 000's courses (what ``make compare`` compares by default).
MAZE_IMITATION = ("mindagger", "dagger", "active-dagger", "expert-mindagger", "bc")
#: Seed 001's target-driven presets: the imitation loop on the target world (envs.targets).
TARGET_IMITATION = ("target-dagger", "target-mindagger")
#: Seed 001's baselines on the same scenes: the random walk, and target-driven RL (A3C).
TARGET_RL = ("target-random", "target-a3c")
TARGET = TARGET_IMITATION + TARGET_RL
#: The rows on seed 001's siamese network.
SIAMESE = TARGET_IMITATION + ("target-a3c",)
IMITATION = MAZE_IMITATION + TARGET_IMITATION
#: The rows driven by the alpha / beta schedules and the disagreement filter.
ALPHA, BETA = ("mindagger", "target-mindagger"), ("dagger", "target-dagger")
DISAGREEMENT = ("mindagger", "expert-mindagger", "target-mindagger")
#: The buzz-wire members of the DQN family (seed 002): the world is envs.buzzwire, not a maze.
WIRE = ("wire-dqn-gt", "wire-dqn-ef", "wire-dqn-pixels")
DQN, AC = ("dqn",) + WIRE, ("ppo", "a3c", "target-a3c")
RL = DQN + AC + ("target-random",)
ALL = IMITATION + RL
#: The algorithms that drive the mazes or the target scenes (the maze world's options apply to
#: these only).
MAZE = tuple(a for a in ALL if a not in WIRE)
MAZE_RL = tuple(a for a in RL if a not in WIRE)


@dataclass(frozen=True)
class Algorithm:
    """One ``ALGO=`` row: its family's loop and the parts it is made of."""

    name: str
    family: str
    """'imitation' or 'rl': the loop that trains it."""
    summary: str
    network: str
    """'seed000' (6-conv CNN), 'seed000-q' (its Q-values), 'nav-q' (NavA3C's encoder + Q head),
    'wire-q-features' (dense Q-net on the buzz wire's 46 features), 'wire-q-pixels' (FENet's
    trunk + a Q head), 'nav-a3c-d1d2' (CNN + 2 LSTMs), 'siamese' (seed 001's target-conditioned
    network: losses.networks.SiameseTargetNet), 'siamese-ac' (the same with a value output),
    'uniform' (the random walk: losses.networks.UniformPolicyNet)."""
    loss: str
    """'nll', 'dqn', 'ppo-depth', 'a2c-depth' or 'none' (nothing is trained)."""
    schedule: str | None = None
    """Who drives the nodes (collectors.schedules name); None: the learner's own policy."""
    write_filter: str | None = None
    """Which states the dataset keeps: 'disagreement', 'all', 'entropy'; None: no dataset."""
    preset: dict = field(default_factory=dict)
    world: str = "maze"
    """'maze' (envs.make_env's mazes), 'target' (seed 001's target scenes, envs.targets) or
    'buzzwire' (envs.buzzwire, seed 002's wire)."""


#: MinDagger's preset: alpha falls twice as fast as seed 000's 0.975 per pass, and the write
#: filter also keeps the states the learner gets right by a narrow margin (about 20 % of the
#: states its nodes see are kept); its nodes collect for 70 % of the budget (DAgger's 80 %), the
#: learner training alone on the dataset for the rest. Why: docs/results/decisions.md
#: #near-misses and #collect-fraction.
_MINDAGGER = {"schedule.alpha_decay": 0.95, "replay.keep_margin": 0.6,
              "nodes.collect_fraction": 0.7}

_RL_WORLD = {"world.crop_bottom": False, "world.train_suite": "labmaze-static",
             "world.test_suite": "labmaze-static", "nodes.count": 2, "optim.lr": 2.5e-4,
             "optim.lr_final": 1.0, "budget.minutes": 15.0, "eval.episodes": 8}

#: The maze DQN: Mnih et al. 2013's network (NavA3C's encoder), gamma 0.95 with 3-step
#: double-DQN targets (seed 002's gamma = 0.4 makes a +10 goal five steps away worth 0.1),
#: epsilon 1 -> 0.02 over 100,000 frames, Adam 2.5e-4, 2 updates per 32-frame batch; evaluated
#: at epsilon 0.05 (Mnih et al. 2015's protocol; PPO's evaluation samples its policy too). Why:
#: docs/results/decisions.md#dqn-in-the-mazes.
_MAZE_DQN = {**_RL_WORLD, "world.reward": "progress", "eval.epsilon": 0.05,
             "loss.gamma": 0.95, "loss.n_steps": 3, "loss.double_dqn": True, "optim.lr": 2.5e-4, "optim.max_grad_norm": 10.0,
             "replay.capacity": 100_000, "replay.min_size": 2_000,
             "replay.updates_per_batch": 2, "explore.eps_end": 0.02,
             "explore.eps_frames": 100_000, "budget.minutes": 30.0}

#: Seed 002's Table 4.2 (DQN on features): epsilon 1 -> 1e-4 linear, gamma 0.4, batch 256,
#: target update every 100 updates, 2000 steps before learning; 64x64 loop-camera views. Ours:
#: the 'shaped' reward (with seed 002's 'sparse' and 'end_to_end' schemes our runs learned to
#: stand still: docs/results/decisions.md#wire-reward), epsilon over 100,000 frames (what 20
#: minutes on 2 CPUs collect).
_WIRE = {"world.train_suite": "wire-train", "world.test_suite": "wire-sine-50",
         "world.image_size": (64, 64), "nodes.count": 1, "loss.gamma": 0.4,
         "buzzwire.reward": "shaped", "optim.batch_size": 256, "optim.lr": 1e-3,
         "optim.lr_final": 0.1, "optim.max_grad_norm": 10.0, "replay.capacity": 1_000_000,
         "replay.min_size": 2_000, "target_net.interval": 100, "explore.eps_init": 1.0,
         "explore.eps_end": 1e-4, "explore.eps_frames": 100_000, "budget.minutes": 20.0,
         "eval.episodes": 1, "eval.every_minutes": 5.0}

#: Seed 001's protocol on the target scenes (envs.targets): the shortest collision-free path
#: as the label, full 32x48 views (the objects hang at eye height: no crop; the siamese trunk
#: runs on two views per state), training episodes of up
#: to 1,000 steps that end at a wall contact (collision-avoiding), evaluated on targets never
#: trained on within 500 steps with a contact counted as a failure; alpha decays per pass
#: through target-train's 16 (scene, target) pairs.
_TARGET_WORLD = {"world.train_suite": "target-train",
                 "world.test_suite": "target-heldout-targets", "world.crop_bottom": False,
                 "world.time_limit": 100.0, "world.image_size": (32, 48)}
_TARGET = {**_TARGET_WORLD, "world.expert": "geodesic"}
#: The baselines on the same scenes: Zhu et al.'s target-driven A3C (+10 at the target; the
#: siamese network with a value output; no depth: it has no depth heads) and the random walk,
#: which trains nothing (its budget collects frames only) and is evaluated as it is.
_TARGET_RL = {**_RL_WORLD, **_TARGET_WORLD, "eval.episodes": 1}

ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (
    Algorithm("mindagger", "imitation", "MinDagger (seed 000): alpha = 0.95^t mixture, keep "
              "the states where learner and pi_t disagree, and those the learner gets right "
              "with less than 0.6 probability", "seed000", "nll", "alpha-decay", "disagreement",
              preset=_MINDAGGER),
    Algorithm("dagger", "imitation", "DAgger with beta decay (seed 001): beta0 * 0.95^t, keep "
              "every state", "seed000", "nll", "beta-decay", "all"),
    Algorithm("active-dagger", "imitation", "Deep Active DAgger: pi_t takes over where the "
              "learner's entropy is high, keep those states", "seed000", "nll",
              "entropy-gate", "entropy"),
    Algorithm("expert-mindagger", "imitation", "Expert MinDagger: pi_t always drives, keep the "
              "states where the learner disagrees", "seed000", "nll", "expert",
              "disagreement"),
    Algorithm("bc", "imitation", "behaviour cloning: pi_t always drives, keep every state",
              "seed000", "nll", "expert", "all"),
    Algorithm("target-dagger", "imitation", "Deep DAgger (seed 001): the siamese network to "
              "any target shown as an image; beta0 * 0.95^k over T = 50 agent runs, keep every "
              "state", "siamese", "nll", "beta-decay", "all",
              preset={**_TARGET, "schedule.beta_pass_runs": 50}, world="target"),
    Algorithm("target-mindagger", "imitation", "MinDagger on the target task: the siamese "
              "network, alpha = 0.975^t mixture, keep the states where learner and the "
              "shortest-path expert disagree", "siamese", "nll", "alpha-decay", "disagreement",
              preset={**_TARGET, "schedule.alpha_pass_runs": 16}, world="target"),
    Algorithm("dqn", "rl", "vision DQN (seed 002's learner in the mazes): epsilon-greedy "
              "nodes, frame-once replay, target network, on NavA3C's encoder", "nav-q", "dqn",
              preset=dict(_MAZE_DQN)),
    Algorithm("wire-dqn-gt", "rl", "buzz-wire DQN on ground-truth features (seed 002's pi_GT)",
              "wire-q-features", "dqn", preset={**_WIRE, "buzzwire.features": "truth",
                                                  "eval.video": False},
              world="buzzwire"),
    Algorithm("wire-dqn-ef", "rl", "buzz-wire DQN on FENet's estimated features with the "
              "feature-noise profile (seed 002's pi_EF)", "wire-q-features", "dqn",
              preset={**_WIRE, "buzzwire.features": "estimated", "noise.features": "profile",
                      "nodes.count": 2},  # a node renders and runs FENet: ~120 steps/s
              world="buzzwire"),
    Algorithm("wire-dqn-pixels", "rl", "buzz-wire end-to-end DQN from the loop camera's pixels "
              "(seed 002 section 4.4; FENet's trunk, frozen)", "wire-q-pixels", "dqn", preset={
                  **_WIRE, "buzzwire.features": "none", "buzzwire.noop": False, "optim.batch_size": 64, "replay.capacity": 150_000},
              world="buzzwire"),
    Algorithm("ppo", "rl", "appoNav (seed 003): asynchronous clipped PPO on NavA3C+D1D2 with "
              "depth auxiliaries", "nav-a3c-d1d2", "ppo-depth", preset=dict(_RL_WORLD)),
    Algorithm("a3c", "rl", "a3cNav (seed 003's baseline): one A2C step per worker unroll on "
              "NavA3C+D1D2", "nav-a3c-d1d2", "a2c-depth", preset={
                  **_RL_WORLD, "onpolicy.batches": 1, "onpolicy.epochs": 1,
                  "loss.gae_lambda": 1.0, "optim.lr": 1e-4}),
    Algorithm("target-a3c", "rl", "target-driven RL (seed 001's Table 1 baseline, Zhu et al.): "
              "A2C steps per worker unroll on the siamese network with a value output, +10 at "
              "the target", "siamese-ac", "a2c-depth", preset={
                  **_TARGET_RL, "onpolicy.batches": 1, "onpolicy.epochs": 1,
                  "loss.gae_lambda": 1.0, "optim.lr": 1e-4, "loss.depth_coef": 0.0},
              world="target"),
    Algorithm("target-random", "rl", "random walk (seed 001's Table 1 baseline): each of the "
              "four actions with probability 1/4, nothing trained", "uniform", "none",
              preset={**_TARGET_RL, "budget.minutes": 1.0}, world="target"),
)}
assert tuple(ALGORITHMS) == ALL

#: The values a run of the maze imitation presets with ``world.textures`` other than 'static'
#: takes where its options do not set them (:func:`pipeline.config.resolve.make_config`): with random
#: textures the network must read geometry, not the few hundred colours it was trained on:
#: colour jitter (``ARGS="textures=random net.jitter=0"`` turns it off), and the collection
#: share the random-texture runs were measured with (the mindagger preset's 0.7 was measured on
#: static textures only). Why: docs/results/decisions.md#jitter and #collect-fraction.
RANDOM_TEXTURES = {"net.jitter": 0.3, "nodes.collect_fraction": 0.8}


def algorithm(name: str) -> Algorithm:
    """The row of ``name``; a :class:`ConfigError` listing the algorithms otherwise."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(f"algo={name!r} is unknown; use one of {', '.join(ALGORITHMS)}") from None


def markdown_table() -> str:
    """The README's table of algorithms."""
    rows = ["| `ALGO=` | family | network | loss | schedule | dataset keeps | what it is |",
            "|---|---|---|---|---|---|---|"]
    for a in ALGORITHMS.values():
        rows.append(f"| `{a.name}` | {a.family} | {a.network} | {a.loss} | "
                    f"{a.schedule or 'learner'} | {a.write_filter or '-'} | {a.summary} |")
    return "\n".join(rows)
