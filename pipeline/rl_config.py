"""Reinforcement-learning options: grouped dataclasses, one preset per algorithm, checked keys.

A key is ``group.name`` (``loss.depth_coef=0``, ``replay.capacity=50000``) or, for the
top-level options, a plain name (``minutes=30``); a group's leaf name alone is accepted when
no other option has it (``depth_coef=0`` means ``loss.depth_coef=0``). Every option is
documented in its field's ``help``; ``python -m pipeline train --algo dqn --help`` lists the
options of one algorithm with that algorithm's defaults. Unknown keys, options of another
algorithm and bad values raise :class:`~pipeline.config.ConfigError` naming the key before
any work starts.

Defaults are sized for 2 CPU cores: two collector workers with one thread each, a learner
with one torch thread, small frames (48x64 rendered; DQN keeps the bottom half like seed
000) and small batches.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import typing
from dataclasses import dataclass, field

from pipeline.config import ConfigError, _coerce

RL_ALGOS = ("dqn", "ppo", "a3c")
DQN, AC = ("dqn",), ("ppo", "a3c")


def _opt(default, help: str, choices=None, algos=RL_ALGOS):
    return field(default=default, metadata={"help": help, "choices": choices, "algos": algos})


def _group(cls, algos=RL_ALGOS):
    return field(default_factory=cls, metadata={"group": True, "algos": algos})


@dataclass
class WorldOptions:
    """The maze the collectors train in and the held-out evaluation drives."""

    image_size: tuple = _opt((48, 64), "rendered egocentric view (H, W) before the crop")
    crop_bottom: bool = _opt(False, "keep the bottom half of the view (seed 000)")
    textures: str = _opt("static", "'static' or 'random' wall/floor textures", ("static", "random"))
    train_suite: str = _opt("labmaze-static", "layouts the collectors train on")
    test_suite: str = _opt("labmaze-static", "layouts of the evaluation (labmaze-static: the "
                           "same fixed layout from fixed random spawns)")
    random_spawn: bool = _opt(True, "spawn on a random cell with a random heading (DMLab's "
                              "nav_maze_static); false: the layout's spawn")
    time_limit: float = _opt(30.0, "episode length in simulated seconds (10 steps per second)")
    reward: str = _opt("sparse", "'sparse': goal, death and apple rewards only; 'progress': "
                       "plus progress_scale per metre of geodesic progress to the goal (seed "
                       "002's arc-length reward)", ("sparse", "progress"))
    progress_scale: float = _opt(1.0, "reward per metre of geodesic progress (reward=progress)")
    goal_reward: float = _opt(10.0, "reward for reaching the goal (ends the episode)")
    death_reward: float = _opt(-10.0, "reward for entering lava or water (ends the episode)")
    apple_reward: float = _opt(1.0, "reward per apple, each once per episode")


@dataclass
class LossOptions:
    """The loss: DQN's TD error, or clipped PPO / A2C with the depth auxiliaries."""

    gamma: float = _opt(0.99, "discount factor (seed 002's DQN: 0.4)")
    double_dqn: bool = _opt(False, "double DQN: online argmax, target value", algos=DQN)
    n_steps: int = _opt(1, "n-step returns (1 = TD(0)), read from the replay's frame chain",
                        algos=DQN)
    function: str = _opt("l2", "TD error loss", ("l2", "smooth_l1", "l1"), algos=DQN)
    clip_epsilon: float = _opt(0.2, "PPO clip range epsilon", algos=("ppo",))
    entropy_coef: float = _opt(0.01, "entropy bonus weight", algos=AC)
    critic_coef: float = _opt(0.5, "value loss weight", algos=AC)
    depth_coef: float = _opt(1.0, "weight of both depth losses (lambda1 = lambda2, seed 003's "
                             "D1/D2); 0 is the no-depth ablation (no depth is rendered)",
                             algos=AC)
    gae_lambda: float = _opt(0.95, "GAE lambda (1 = n-step returns over the unroll)", algos=AC)
    normalize_advantage: bool = _opt(True, "standardise the advantage per update", algos=AC)


@dataclass
class ReplayOptions:
    """DQN's replay memory: every frame stored once, uint8 (collectors.frame_replay)."""

    capacity: int = _opt(100_000, "frames kept (memmap under the run directory; oldest "
                         "overwritten)", algos=DQN)
    batch_size: int = _opt(64, "transitions per learner update (seed 002 end-to-end: 64)",
                           algos=DQN)
    min_size: int = _opt(2_000, "transitions collected before the first update", algos=DQN)
    updates_per_batch: int = _opt(4, "learner updates per collected worker batch", algos=DQN)


@dataclass
class ExploreOptions:
    """DQN's epsilon-greedy exploration, decayed linearly with the frames collected."""

    eps_init: float = _opt(1.0, "epsilon at frame 0", algos=DQN)
    eps_end: float = _opt(1e-4, "epsilon after eps_frames (seed 002: 1.0 -> 1e-4)", algos=DQN)
    eps_frames: int = _opt(100_000, "frames over which epsilon falls linearly", algos=DQN)


@dataclass
class TargetOptions:
    """DQN's target network."""

    mode: str = _opt("hard", "'hard' copy every interval updates or 'soft' Polyak averaging",
                     ("hard", "soft"), algos=DQN)
    interval: int = _opt(100, "learner updates between hard copies (seed 002: 100)", algos=DQN)
    tau: float = _opt(0.005, "soft update rate", algos=DQN)


@dataclass
class OnPolicyOptions:
    """PPO / A3C updates: worker unrolls stacked into one [batches, frames_per_batch] batch."""

    batches: int = _opt(4, "worker unrolls per learner update", algos=AC)
    epochs: int = _opt(3, "optimisation passes over each update's batch (PPO; A3C: 1)",
                       algos=AC)


@dataclass
class EvalOptions:
    """Held-out evaluation: the learner alone drives, every every_minutes."""

    every_minutes: float = _opt(2.5, "minutes between two evaluations")
    layouts: int = _opt(0, "evaluate on the first N test layouts (0 = all)")
    episodes: int = _opt(8, "episodes per layout, each from its own fixed seed (random spawns)")
    greedy: bool = _opt(False, "argmax actions; false samples the policy with a fixed seed")
    video: bool = _opt(True, "write an MP4 of the first evaluation episode")


@dataclass
class RLConfig:
    """All options of a reinforcement-learning run (see each field's help)."""

    algo: str = _opt("ppo", "algorithm preset", RL_ALGOS)
    seed: int = _opt(0, "run seed: workers, sampling, network initialisation")
    nodes: int = _opt(2, "collector worker processes (asynchronous)")
    frames_per_batch: int = _opt(32, "env steps per worker batch (PPO/A3C: the unroll length)")
    lr: float = _opt(2.5e-4, "learning rate")
    optimizer: str = _opt("adam", "'adam' or 'rmsprop'", ("adam", "rmsprop"))
    max_grad_norm: float = _opt(40.0, "gradient norm clip")
    learner_threads: int = _opt(1, "torch threads of the learner process")
    minutes: float = _opt(15.0, "wall-clock budget in minutes (0 = no limit)")
    frames: int = _opt(0, "budget in env frames collected (0 = no limit)")
    learner_updates: int = _opt(0, "budget in learner updates (0 = no limit)")
    logger: str = _opt("csv", "TorchRL logger: 'csv' or 'tensorboard'", ("csv", "tensorboard"))
    runs_dir: str = _opt("runs", "parent folder of run directories")
    run_name: str = _opt("", "run directory name (default: <algo>-<time>)")
    progress: bool = _opt(True, "show a tqdm progress bar")
    world: WorldOptions = _group(WorldOptions)
    loss: LossOptions = _group(LossOptions)
    replay: ReplayOptions = _group(ReplayOptions, DQN)
    explore: ExploreOptions = _group(ExploreOptions, DQN)
    target: TargetOptions = _group(TargetOptions, DQN)
    onpolicy: OnPolicyOptions = _group(OnPolicyOptions, AC)
    eval: EvalOptions = _group(EvalOptions)

    @property
    def observed_size(self) -> tuple[int, int]:
        """(H, W) of the pixels the network sees (after the crop)."""
        h, w = self.world.image_size
        return (h - h // 2 if self.world.crop_bottom else h), w

    @property
    def uses_depth(self) -> bool:
        return self.algo in AC and self.loss.depth_coef > 0

    def env_options(self) -> dict:
        """NavConfig options of the training and evaluation worlds (suite/textures apart)."""
        w = self.world
        return {"image_size": tuple(w.image_size), "crop_bottom": w.crop_bottom,
                "depth": self.uses_depth, "time_limit": w.time_limit,
                "random_spawn": w.random_spawn, "goal_reward": w.goal_reward,
                "death_reward": w.death_reward, "apple_reward": w.apple_reward,
                "progress_reward": w.progress_scale if w.reward == "progress" else 0.0}

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)


#: Per-algorithm values that differ from the dataclass defaults (which are PPO's).
PRESETS: dict[str, dict] = {
    "ppo": {},
    "a3c": {"onpolicy.batches": 1, "onpolicy.epochs": 1, "loss.gae_lambda": 1.0,
            "lr": 1e-4},
    "dqn": {"world.train_suite": "course-train", "world.test_suite": "course-test",
            "world.crop_bottom": True, "world.random_spawn": False, "world.reward": "progress",
            "loss.gamma": 0.4, "lr": 1e-3, "max_grad_norm": 10.0, "eval.episodes": 1,
            "eval.greedy": True},
}
#: Options a resumed run may change (budgets and reporting); the rest fix the run's data.
RESUMABLE = ("minutes", "frames", "learner_updates", "progress", "logger", "learner_threads",
             "eval.every_minutes", "eval.video", "eval.layouts", "eval.episodes")


# -- keys ----------------------------------------------------------------------------------
def options() -> dict[str, tuple[type, dataclasses.Field, tuple]]:
    """Every key: ``{"loss.depth_coef": (LossOptions, its Field, algos it applies to)}``."""
    out = {}
    for f in dataclasses.fields(RLConfig):
        if f.metadata.get("group"):
            cls = f.default_factory
            for leaf in dataclasses.fields(cls):
                algos = tuple(a for a in leaf.metadata["algos"] if a in f.metadata["algos"])
                out[f"{f.name}.{leaf.name}"] = (cls, leaf, algos)
        else:
            out[f.name] = (RLConfig, f, f.metadata["algos"])
    return out


def resolve(key: str, algo: str) -> str:
    """The full key for ``key`` (a plain leaf name is looked up among the groups)."""
    known = options()
    if key not in known:
        matches = [k for k in known if k.split(".")[-1] == key]
        if len(matches) > 1:
            raise ConfigError(f"option {key!r} is ambiguous; write one of {', '.join(matches)}")
        if not matches:
            close = difflib.get_close_matches(key, list(known), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"unknown option {key!r}; {hint}run 'python -m pipeline train "
                              f"--algo {algo} --help' for the list")
        key = matches[0]
    algos = known[key][2]
    if algo not in algos:
        raise ConfigError(f"option {key!r} applies to algo {'/'.join(algos)} only, not "
                          f"{algo}; drop it")
    return key


def _set(config: RLConfig, key: str, raw) -> None:
    cls, f, _ = options()[key]
    kind = typing.get_type_hints(cls)[f.name]
    kind = getattr(kind, "__origin__", kind)
    value = tuple(raw) if kind is tuple and isinstance(raw, list) else _coerce(key, raw, kind)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ConfigError(f"option {key}={raw!r}: expected {kind.__name__}")
    target = getattr(config, key.split(".")[0]) if "." in key else config
    setattr(target, f.name, value)


def make_rl_config(algo: str = "ppo", overrides: dict | None = None) -> RLConfig:
    """The preset of ``algo`` with ``overrides`` (strings are parsed to the option's type)."""
    if algo not in PRESETS:
        raise ConfigError(f"algo={algo!r} is not a reinforcement-learning preset; use one of "
                          f"{', '.join(RL_ALGOS)}")
    config = RLConfig(algo=algo)
    for key, value in PRESETS[algo].items():
        _set(config, key, value)
    for key, raw in (overrides or {}).items():
        if key == "algo":
            continue
        _set(config, resolve(key, algo), raw)
    validate(config)
    return config


def reopen_rl_config(saved: dict, overrides: dict | None = None) -> RLConfig:
    """The config of a saved run (``config.json``) with resumable ``overrides`` applied."""
    algo = saved.get("algo")
    if algo not in RL_ALGOS:
        raise ConfigError(f"config.json has algo={algo!r}, not one of {', '.join(RL_ALGOS)}")
    for key in overrides or {}:
        if resolve(key, algo) not in RESUMABLE:
            raise ConfigError(f"option {key!r} cannot change on resume (it fixes the run's "
                              f"data); resumable options: {', '.join(RESUMABLE)}")
    values = {}
    for name, value in saved.items():
        if isinstance(value, dict):
            values.update({f"{name}.{leaf}": v for leaf, v in value.items()})
        elif name != "algo":
            values[name] = value
    config = RLConfig(algo=algo)
    for key, value in values.items():
        if key in options() and algo in options()[key][2]:
            _set(config, key, value)
    for key, raw in (overrides or {}).items():
        _set(config, resolve(key, algo), raw)
    validate(config)
    return config


# -- checks --------------------------------------------------------------------------------
def _get(config: RLConfig, key: str):
    group, _, leaf = key.rpartition(".")
    return getattr(getattr(config, group) if group else config, leaf)


def _check(config: RLConfig, key: str, ok: bool, need: str) -> None:
    if not ok:
        raise ConfigError(f"option {key}={_get(config, key)!r}: {need}")


def validate(config: RLConfig) -> None:
    """Check choices and ranges of the options that apply to ``config.algo``."""
    algo = config.algo
    for key, (_, f, algos) in options().items():
        choices = f.metadata.get("choices")
        if algo in algos and choices and _get(config, key) not in choices:
            raise ConfigError(f"option {key}={_get(config, key)!r}: use one of {choices}")
    at_least_one = ["nodes", "frames_per_batch", "learner_threads", "eval.episodes"]
    at_least_one += (["replay.capacity", "replay.batch_size", "replay.updates_per_batch",
                      "explore.eps_frames", "target.interval", "loss.n_steps"] if algo in DQN
                     else ["onpolicy.batches", "onpolicy.epochs"])
    for key in at_least_one:
        _check(config, key, _get(config, key) >= 1, "must be at least 1")
    for key in ("minutes", "frames", "learner_updates", "eval.layouts"):
        _check(config, key, _get(config, key) >= 0, "must be >= 0 (0 = no limit / all)")
    if not (config.minutes or config.frames or config.learner_updates):
        raise ConfigError("no budget: set minutes, frames or learner_updates above 0")
    for key in ("lr", "max_grad_norm", "eval.every_minutes", "world.time_limit"):
        _check(config, key, _get(config, key) > 0, "must be positive")
    _check(config, "loss.gamma", 0 <= config.loss.gamma <= 1, "must be in [0, 1]")
    _check_world(config)
    (_check_dqn if algo in DQN else _check_actor_critic)(config)


def _check_world(config: RLConfig) -> None:
    from envs.suites import SUITES

    size = config.world.image_size
    _check(config, "world.image_size", len(size) == 2 and min(size) >= 8,
           "give H,W of at least 8, e.g. 48,64")
    for key in ("world.train_suite", "world.test_suite"):
        name = _get(config, key)
        _check(config, key, name in SUITES or name.endswith(".txt"),
               f"use one of {', '.join(SUITES)} or a suite file path ending in .txt")


def _check_dqn(config: RLConfig) -> None:
    r, e = config.replay, config.explore
    _check(config, "replay.min_size", r.batch_size <= r.min_size <= r.capacity,
           f"must lie between replay.batch_size={r.batch_size} and replay.capacity="
           f"{r.capacity}")
    _check(config, "explore.eps_end", 0 <= e.eps_end <= e.eps_init <= 1,
           "need 0 <= explore.eps_end <= explore.eps_init <= 1")
    _check(config, "target.tau", 0 < config.target.tau <= 1, "must be in (0, 1]")


def _check_actor_critic(config: RLConfig) -> None:
    loss = config.loss
    h, w = config.observed_size
    _check(config, "world.image_size", min(h, w) >= 20, "NavA3C+D1D2 needs frames of at "
           "least 20x20 after the crop, e.g. image_size=24,32")
    _check(config, "loss.clip_epsilon", 0 < loss.clip_epsilon < 1, "must be in (0, 1)")
    _check(config, "loss.gae_lambda", 0 <= loss.gae_lambda <= 1, "must be in [0, 1]")
    for key in ("loss.entropy_coef", "loss.critic_coef", "loss.depth_coef"):
        _check(config, key, _get(config, key) >= 0, "must be >= 0")


def rl_help_text(algo: str) -> str:
    """One line per option of ``algo`` with that algorithm's preset default."""
    preset = _preset(algo)
    lines = []
    for key, (_, f, algos) in options().items():
        if algo not in algos or key == "algo":
            continue
        choices = f.metadata.get("choices")
        extra = f" (one of {', '.join(choices)})" if choices else ""
        lines.append(f"  {key}={_get(preset, key)!r}: {f.metadata['help']}{extra}")
    return "\n".join(lines)


def _preset(algo: str) -> RLConfig:
    config = RLConfig(algo=algo)
    for key, value in PRESETS[algo].items():
        _set(config, key, value)
    return config
