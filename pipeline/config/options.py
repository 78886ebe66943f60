"""The one option tree of every algorithm: dotted groups, documented leaves, checked values.

A key is ``group.leaf`` (``eval.every_minutes=1``, ``loss.depth_coef=0``) or, where no other
leaf has that name, the bare leaf (``minutes=17``, ``lr=1e-3``, ``textures=random``); a group
that has a ``count`` leaf also takes the group name itself (``nodes=2`` is ``nodes.count=2``).
Every leaf declares the algorithms it applies to; setting it for another algorithm is refused
with a message naming the algorithms it does apply to. Values are parsed to the leaf's type and
checked against its range before any work starts (:func:`pipeline.config.resolve.make_config`);
every error is a :class:`~pipeline.config.errors.ConfigError` with a one-line message naming key,
value and what is allowed.

The defaults of the dataclasses are MinDagger's; :data:`pipeline.config.algorithms.ALGORITHMS` holds
each algorithm's preset (the values that differ), so ``--help`` shows every algorithm's own
defaults. :mod:`pipeline.config.reopening` lists the options a resumed run may change.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

from pipeline.config.algorithms import (AC, ALGORITHMS, ALPHA, BETA, DISAGREEMENT, DQN, IMITATION,
                                        MAZE, MAZE_IMITATION, MAZE_RL, RL, SIAMESE, TARGET,
                                        algorithm)


from pipeline.config.fields import _opt
from pipeline.config.options_wire import BuzzWire, Noise


@dataclass
class Budget:
    """When the run ends: the first budget reached (0 = no limit)."""

    minutes: float = _opt(17.0, "wall-clock minutes of training", lo=0)
    agent_runs: int = _opt(0, "finished agent runs over all nodes", algos=IMITATION, lo=0)
    frames: int = _opt(0, "env frames collected by all nodes", algos=RL, lo=0)
    learner_updates: int = _opt(0, "learner updates", lo=0)


@dataclass
class World:
    """The mazes the nodes train in and the held-out evaluation drives (envs.make_env)."""

    image_size: tuple = _opt((48, 64), "rendered egocentric view H,W before the crop (e.g. "
                             "48,64 or 48x64)")
    crop_bottom: bool = _opt(True, "keep the bottom half of the view (seed 000: 60x160 of "
                             "120x160)", algos=MAZE)
    textures: str = _opt("static", "wall/floor textures of the nodes: 'static', 'random' (drawn "
                         "per episode from the training split of the pools) or 'heldout' (the "
                         "other split)", choices=("static", "random", "heldout"), algos=MAZE)
    test_textures: str = _opt("auto", "textures of the evaluation; 'auto': 'heldout' when "
                              "textures=random (textures the nodes never drew), else textures",
                              choices=("auto", "static", "random", "heldout"), algos=MAZE)
    train_suite: str = _opt("course-train-200", "layouts the nodes train on (a suite name or "
                            "a suite file ending in .txt)")
    test_suite: str = _opt("course-test", "held-out layouts of the evaluation (never trained on)")
    time_limit: float = _opt(30.0, "episode length in simulated seconds (10 steps per second)",
                             lo=0, lo_open=True, algos=MAZE)
    expert: str = _opt("demo", "who labels every state (expert_action): 'demo' (pi_t, the "
                       "layout's one demonstration and, off it, the way to its nearest cell: "
                       "seed 000) or 'geodesic' (the shortest path to the goal from anywhere: "
                       "seed 001's expert, full map knowledge)", choices=("demo", "geodesic"),
                       algos=IMITATION)
    speed_action: bool = _opt(False, "drive at the softmax probability of the chosen action "
                              "(seed 000 section 4)", algos=IMITATION)
    random_spawn: bool = _opt(True, "spawn on a random cell with a random heading (DMLab's "
                              "nav_maze_static); false: the layout's spawn", algos=MAZE_RL)
    spawn_anywhere: float = _opt(0.5, "share of the nodes' episodes that start on a random safe "
                                 "cell with a random heading instead of the layout's spawn "
                                 "(pi_t labels from anywhere: the safe way back to its "
                                 "demonstration); the evaluation always starts at the spawn",
                                 algos=MAZE_IMITATION, lo=0, hi=1)
    reward: str = _opt("sparse", "'sparse': goal, death and apple rewards; 'progress': plus "
                       "progress_scale per metre of geodesic progress (seed 002's arc-length "
                       "reward)", choices=("sparse", "progress"), algos=MAZE_RL)
    progress_scale: float = _opt(1.0, "reward per metre of geodesic progress (reward=progress)",
                                 algos=MAZE_RL)
    goal_reward: float = _opt(10.0, "reward for reaching the goal (ends the episode)", algos=MAZE_RL)
    death_reward: float = _opt(-10.0, "reward for entering lava or water (ends the episode)",
                               algos=MAZE_RL)
    apple_reward: float = _opt(1.0, "reward per apple, each once per episode", algos=MAZE_RL)
    collisions: str = _opt("end", "what a wall contact does to a training episode of the "
                           "target scenes: 'end' (seed 001's collision-avoiding training) or "
                           "'ignore' (collision-indifferent); the evaluation always counts a "
                           "contact as a failure", choices=("end", "ignore"), algos=TARGET)


@dataclass
class Nodes:
    """The agent nodes: collector worker processes, each driving its own world."""

    count: int = _opt(1, "agent-node worker processes (on 2 CPUs one imitation node leaves "
                      "the learner a core)", lo=1)
    frames_per_batch: int = _opt(32, "env steps per worker batch (PPO/A3C: the unroll length)",
                                 algos=RL, lo=1)
    nice: int = _opt(5, "CPU niceness of the node processes (0-19): while an evaluation runs, "
                     "the nodes share their CPU with it and the learner keeps its own",
                     lo=0, hi=19)
    collect_fraction: float = _opt(0.8, "share of the budget the nodes collect for; after it "
                                   "the learner trains on the aggregated dataset alone",
                                   algos=IMITATION, lo=0, hi=1, lo_open=True)
    updates_per_turn: int = _opt(5, "deterministic=true: learner updates per turn of the nodes "
                                 "(32 env steps of each; free-running, one node takes 32 "
                                 "steps in about 5 updates)", algos=IMITATION, lo=1)
    no_reversal: bool = _opt(True, "the network never turns left right after turning right (or "
                             "the reverse), in the nodes and in evaluation: it removes two-step "
                             "left/right cycles (pi_t does it in 3 of 3,840 steps)",
                             algos=IMITATION)
    backend: str = _opt("local", "where the nodes run: 'local' (worker processes of this machine) "
                        "or 'ray' (TorchRL RayCollector workers on a Ray cluster; ray.* options)",
                        choices=("local", "ray"))
    restart: bool = _opt(False, "nodes.backend=ray: a node whose Ray actor died (killed, out of "
                         "memory, its machine lost) is replaced by a new one with a new env "
                         "seed and the run goes on (at most 5 times per node); without it the "
                         "run stops with the node's error")
    stall_seconds: float = _opt(60.0, "a node that takes no env step for this long while it has "
                                "work is reported as hung (its id, layout and last step) and "
                                "stopped; the run ends and can be resumed", lo=0, lo_open=True)


@dataclass
class Schedule:
    """Who drives the agent nodes: pi_t or the learner (collectors.schedules)."""

    alpha_decay: float = _opt(0.975, "alpha = alpha_decay ** t, t = passes through the "
                              "training mazes", algos=ALPHA, lo=0, hi=1)
    alpha_pass_runs: int = _opt(20, "agent runs (all nodes) per step of t (seed 000: its 20 "
                                "training mazes); 0 = t counts each node's own runs",
                                algos=ALPHA, lo=0)
    beta0: float = _opt(0.9, "initial beta (probability that pi_t drives)", algos=BETA,
                        lo=0, hi=1)
    beta_decay: float = _opt(0.95, "beta = beta0 * beta_decay ** k after k agent runs of "
                             "the node (seed 001's gamma)", algos=BETA, lo=0, hi=1)
    beta_pass_runs: int = _opt(0, "seed 001's T: beta restarts at beta0 every T agent runs of "
                               "a node (an iteration), so k counts within it; 0 = never "
                               "restarts", algos=BETA, lo=0)
    entropy_threshold: float = _opt(0.9, "entropy (nats) above which pi_t takes over and the "
                                    "state is kept", algos=("active-dagger",), lo=0)


@dataclass
class Net:
    """The learner's network and its data augmentation."""

    dropout: float = _opt(0.1, "spatial dropout of the seed-000 network", algos=IMITATION,
                          lo=0, hi=1, hi_open=True)
    mirror: bool = _opt(True, "mirror half of each batch left-right, swapping the turn labels "
                        "(the worlds are mirror-symmetric)", algos=IMITATION)
    shift: int = _opt(0, "shift each view of a batch by up to this many pixels (border "
                      "repeated; 0 = off)", algos=IMITATION, lo=0, hi=8)
    shared_head: bool = _opt(False, "the siamese network's one head for every scene instead of "
                             "one per training scene (seed 001, Zhu et al.); needed to evaluate "
                             "on scenes never trained on", algos=SIAMESE)
    embed: int = _opt(512, "width of the siamese, fusion and head layers (seed 001: 512)",
                      algos=SIAMESE, lo=8)
    compass: bool = _opt(True, "the network also reads a heading sensor, the (cos, sin) of "
                         "the agent's heading (losses.Compass); false: seed 000's network, "
                         "which sees pixels only", algos=MAZE_IMITATION)
    input_norm: str = _opt("batch", "how the seed-000 network normalises its input frame: "
                           "'batch' (batch norm, seed 000) or 'image' (each frame standardised "
                           "per channel on its own first, then the batch norm)",
                           choices=("batch", "image"), algos=MAZE_IMITATION)
    jitter: float = _opt(0.0, "random brightness, contrast and channel gain of each view of a "
                         "batch, factors in [1 - jitter, 1 + jitter] (0 = off; textures=random runs: "
                         "pipeline.config.algorithms.RANDOM_TEXTURES)",
                         algos=IMITATION, lo=0, hi=1, hi_open=True)


@dataclass
class Optim:
    """The learner's optimiser."""

    optimiser: str = _opt("adam", "optimiser", choices=("adam", "sgd", "rmsprop"))
    lr: float = _opt(1e-3, "learning rate at the start", lo=0, lo_open=True)
    lr_final: float = _opt(0.1, "learning rate at the end of the budget as a fraction of lr "
                           "(cosine decay over the budget; 1 = constant)", lo=0, hi=1)
    weight_decay: float = _opt(0.0, "L2 weight decay", lo=0)
    max_grad_norm: float = _opt(40.0, "gradient norm clip", algos=RL, lo=0, lo_open=True)
    batch_size: int = _opt(64, "states per learner update", algos=IMITATION + DQN, lo=1)
    updates_per_push: int = _opt(25, "learner updates between two weight pushes to the nodes",
                                 algos=IMITATION, lo=1)
    threads: int = _opt(1, "torch threads of the learner process", lo=1, hi=256)
    nonfinite: str = _opt("stop", "a batch whose loss or gradient norm is NaN or infinite: "
                          "'stop' ends the run before the step (last.pt keeps finite weights), "
                          "'skip' drops the batch and counts it (nonfinite_skips)",
                          choices=("stop", "skip"))


@dataclass
class Replay:
    """The central dataset (imitation: the write-filtered MinDagger dataset; DQN: its replay)."""

    capacity: int = _opt(200_000, "states kept (memmap under the run directory, oldest "
                         "overwritten)", algos=IMITATION + DQN, lo=1)
    min_size: int = _opt(64, "states stored before the learner starts", algos=IMITATION + DQN,
                         lo=1)
    keep_margin: float = _opt(0.0, "MinDagger's write filter also keeps the states where the "
                              "learner agrees with pi_t but gives pi_t's action a probability "
                              "below this (0 = seed 000: disagreements only)",
                              algos=DISAGREEMENT, lo=0, hi=1)
    keep_agreeing: float = _opt(0.0, "MinDagger's write filter also keeps this share of the "
                                "states where learner and pi_t agree, drawn at random with the "
                                "run's seed (0 = seed 000: disagreements only)",
                                algos=DISAGREEMENT, lo=0, hi=1)
    updates_per_batch: int = _opt(4, "learner updates per collected worker batch", algos=DQN,
                                  lo=1)
    disk_check: str = _opt("refuse", "before a run starts: 'refuse' it when its dataset or "
                           "replay (capacity x bytes per state) and 64 MiB for checkpoints "
                           "exceed the free space in its folder, 'warn' only warns",
                           choices=("refuse", "warn"))


@dataclass
class Loss:
    """The loss terms: DQN's TD error, clipped PPO / A2C with the depth auxiliaries."""

    gamma: float = _opt(0.99, "discount factor (seed 002's DQN: 0.4)", algos=RL, lo=0, hi=1)
    double_dqn: bool = _opt(False, "double DQN: online argmax, target value", algos=DQN)
    n_steps: int = _opt(1, "n-step returns (1 = TD(0))", algos=DQN, lo=1, hi=100)
    function: str = _opt("l2", "TD error loss", choices=("l2", "smooth_l1", "l1"), algos=DQN)
    clip_epsilon: float = _opt(0.2, "PPO clip range epsilon", algos=("ppo",), lo=0, hi=1,
                               lo_open=True, hi_open=True)
    entropy_coef: float = _opt(0.01, "entropy bonus weight", algos=AC, lo=0)
    critic_coef: float = _opt(0.5, "value loss weight", algos=AC, lo=0)
    depth_coef: float = _opt(1.0, "weight of both depth losses (seed 003's D1/D2); 0 is the "
                             "no-depth ablation (no depth is rendered)", algos=AC, lo=0)
    gae_lambda: float = _opt(0.95, "GAE lambda (1 = n-step returns over the unroll)",
                             algos=AC, lo=0, hi=1)
    normalize_advantage: bool = _opt(True, "standardise the advantage per update", algos=AC)


@dataclass
class Explore:
    """DQN's epsilon-greedy exploration, decayed linearly with the frames collected."""

    eps_init: float = _opt(1.0, "epsilon at frame 0", algos=DQN, lo=0, hi=1)
    eps_end: float = _opt(1e-4, "epsilon after eps_frames (seed 002: 1.0 -> 1e-4)", algos=DQN,
                          lo=0, hi=1)
    eps_frames: int = _opt(100_000, "frames over which epsilon falls linearly", algos=DQN, lo=1)


@dataclass
class TargetNet:
    """DQN's target network."""

    mode: str = _opt("hard", "'hard' copy every interval updates or 'soft' Polyak averaging",
                     choices=("hard", "soft"), algos=DQN)
    interval: int = _opt(100, "learner updates between hard copies (seed 002: 100)", algos=DQN,
                         lo=1)
    tau: float = _opt(0.005, "soft update rate", algos=DQN, lo=0, hi=1, lo_open=True)


@dataclass
class OnPolicy:
    """PPO / A3C updates: worker unrolls stacked into one [batches, frames_per_batch] batch."""

    batches: int = _opt(4, "worker unrolls per learner update", algos=AC, lo=1)
    epochs: int = _opt(3, "optimisation passes over each update's batch", algos=AC, lo=1)


@dataclass
class Eval:
    """Held-out evaluation, in its own process on the weights of the moment."""

    every_minutes: float = _opt(2.5, "minutes between two evaluations", lo=0, lo_open=True)
    every_updates: int = _opt(0, "learner updates between two evaluations instead (0: by "
                              "minutes); deterministic=true evaluates on this count only", lo=0)
    layouts: int = _opt(0, "evaluate on the first N test layouts (0 = all)", lo=0)
    episodes: int = _opt(1, "seeded episodes per layout", lo=1)
    greedy: bool = _opt(False, "argmax actions; false samples the policy with a fixed seed",
                        algos=AC)
    epsilon: float = _opt(0.0, "share of the evaluation's steps that take a uniformly random "
                          "action instead of the network's argmax, drawn from the seeded "
                          "episode's generator (0 = greedy; Nature DQN evaluates at 0.05)",
                          algos=IMITATION + DQN, lo=0, hi=1)
    video: bool = _opt(True, "write an H.264 MP4 of the first episode of each evaluation")
    nice: int = _opt(5, "CPU niceness of the evaluation process (0-19): at nodes.nice it shares "
                     "the nodes' CPU, higher leaves more of it to them", lo=0, hi=19)
    keep_weights: bool = _opt(False, "keep each in-run evaluation's weights as weights/eval-"
                              "NNN.pt, scored after the run by make study's curves")


@dataclass
class Log:
    """Run directory, logger and progress bar."""

    logger: str = _opt("csv", "TorchRL logger", choices=("csv", "tensorboard", "wandb", "mlflow"))
    every_updates: int = _opt(200, "learner updates between two logged training-scalar rows",
                              lo=1)
    runs_dir: str = _opt("runs", "parent folder of run directories")
    run_name: str = _opt("", "run directory name (default: <algo>-<time>)")
    progress: bool = _opt(True, "show a tqdm progress bar")


@dataclass
class Ray:
    """The Ray cluster of nodes.backend=ray (collectors.ray_nodes)."""

    address: str = _opt("local", "'local' (start Ray on this machine), 'auto' (the cluster "
                        "`ray start` made) or host:port of its head")
    num_cpus_per_node: float = _opt(1.0, "CPUs Ray reserves for each agent node", lo=0,
                                    lo_open=True)
    num_gpus_learner: int = _opt(0, "GPUs the learner reserves in the cluster on its own "
                                 "machine (it trains on the first; the nodes reserve none)",
                                 lo=0)


GROUPS = {"budget": Budget, "world": World, "buzzwire": BuzzWire, "noise": Noise, "nodes": Nodes, "schedule": Schedule, "net": Net,
          "optim": Optim, "replay": Replay, "loss": Loss, "explore": Explore,
          "target_net": TargetNet, "onpolicy": OnPolicy, "eval": Eval, "log": Log, "ray": Ray}


@dataclass
class Config:
    """Every option of a run (see each leaf's help); build it with
    :func:`pipeline.config.resolve.make_config`."""

    algo: str = _opt("mindagger", "algorithm (see pipeline.config.algorithms)",
                     choices=tuple(ALGORITHMS))
    seed: int = _opt(0, "run seed: nodes, sampling, network initialisation, evaluation")
    device: str = _opt("auto", "learner device: auto (cuda when available), cpu or cuda",
                       choices=("auto", "cpu", "cuda"))
    deterministic: bool = _opt(False, "reproducible mode: the nodes take turns in the learner's "
                               "process (TorchRL's synchronous Collector) at fixed update "
                               "counts, evaluations run in line, rows hold no clock columns; "
                               "one seed gives identical datasets and metrics.csv")
    budget: Budget = field(default_factory=Budget)
    world: World = field(default_factory=World)
    buzzwire: BuzzWire = field(default_factory=BuzzWire)
    noise: Noise = field(default_factory=Noise)
    nodes: Nodes = field(default_factory=Nodes)
    schedule: Schedule = field(default_factory=Schedule)
    net: Net = field(default_factory=Net)
    optim: Optim = field(default_factory=Optim)
    replay: Replay = field(default_factory=Replay)
    loss: Loss = field(default_factory=Loss)
    explore: Explore = field(default_factory=Explore)
    target_net: TargetNet = field(default_factory=TargetNet)
    onpolicy: OnPolicy = field(default_factory=OnPolicy)
    eval: Eval = field(default_factory=Eval)
    log: Log = field(default_factory=Log)
    ray: Ray = field(default_factory=Ray)

    @property
    def family(self) -> str:
        return algorithm(self.algo).family

    @property
    def observed_size(self) -> tuple[int, int]:
        """(H, W) of the pixels the network sees: ``world.image_size`` after the crop (the
        mazes' only)."""
        h, w = self.world.image_size
        return (h - h // 2 if self.world.crop_bottom and self.algo in MAZE else h), w

    def get(self, key: str):
        group, _, leaf = key.rpartition(".")
        return getattr(getattr(self, group) if group else self, leaf)

    def to_dict(self) -> dict:
        """The options that apply to ``algo``, nested by group (what ``config.json`` holds)."""
        out: dict = {}
        for key, (_, _, algos) in options().items():
            if self.algo in algos:
                group, _, leaf = key.rpartition(".")
                (out.setdefault(group, {}) if group else out)[leaf] = self.get(key)
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


# -- keys ------------------------------------------------------------------------------------
def options() -> dict[str, tuple[type, dataclasses.Field, tuple]]:
    """Every key: ``{"loss.depth_coef": (Loss, its Field, algorithms it applies to)}``."""
    out = {}
    for f in dataclasses.fields(Config):
        cls = GROUPS.get(f.name)
        if cls is None:
            out[f.name] = (Config, f, f.metadata["algos"])
            continue
        for leaf in dataclasses.fields(cls):
            out[f"{f.name}.{leaf.name}"] = (cls, leaf, leaf.metadata["algos"])
    return out
