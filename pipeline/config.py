"""Training configuration: one flat dataclass, presets per algorithm, ``key=value`` overrides.

Every option is documented in its field's ``help`` (``python -m pipeline train --help`` lists
them). Overrides are checked before any work starts: an unknown key or a value of the wrong
type raises ``ConfigError`` naming the key.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field


class ConfigError(ValueError):
    """A bad option: the message names the key and what to do."""


def _opt(default, help: str, choices=None):
    return field(default=default, metadata={"help": help, "choices": choices})


IMITATION_ALGOS = ("mindagger", "dagger", "active-dagger", "expert-mindagger", "bc")


@dataclass
class TrainConfig:
    """All options of an imitation training run (see each field's help)."""

    algo: str = _opt("mindagger", "algorithm preset", IMITATION_ALGOS)
    seed: int = _opt(0, "run seed: nodes, sampling, network initialisation")
    # -- world ------------------------------------------------------------------------------
    image_size: tuple = _opt((48, 64), "rendered egocentric view (H, W) before the crop")
    crop_bottom: bool = _opt(True, "keep the bottom half of the view (seed 000: 60x160 of 120x160)")
    textures: str = _opt("static", "'static' or 'random' wall/floor textures (training and eval)",
                         ("static", "random"))
    train_suite: str = _opt("course-train-200", "layouts the agent nodes train on (seed 000 "
                            "used 20: 'course-train')")
    test_suite: str = _opt("course-test", "held-out layouts for evaluation (never trained on)")
    speed_action: bool = _opt(False, "drive at the softmax probability of the chosen action")
    no_reversal: bool = _opt(True, "the network never turns left right after turning right "
                             "(or the reverse), in the nodes and in evaluation: pi_t does so "
                             "in 3 of 3,840 steps; it removes two-step left/right cycles")
    # -- agent nodes and dataset ----------------------------------------------------------------
    nodes: int = _opt(1, "agent-node worker processes (on 2 CPUs one node leaves the learner "
                      "a core; raise it with more cores)")
    capacity: int = _opt(200_000, "maximum states in the dataset (memmap, oldest overwritten)")
    alpha_decay: float = _opt(0.975, "MinDagger: alpha = alpha_decay ** t, t = passes "
                              "through the training mazes (see alpha_pass_runs)")
    alpha_pass_runs: int = _opt(20, "MinDagger: agent runs (all nodes) per pass, i.e. per step "
                                "of t (seed 000: its 20 training mazes); 0 = t counts each "
                                "node's own runs")
    beta0: float = _opt(0.9, "DAgger: initial beta")
    beta_decay: float = _opt(0.95, "DAgger: beta = beta0 * beta_decay ** trajectories")
    entropy_threshold: float = _opt(0.9, "Deep Active DAgger: entropy (nats) above which pi_t "
                                    "takes over and the state is kept")
    # -- learner ----------------------------------------------------------------------------
    batch_size: int = _opt(64, "states per learner update")
    lr: float = _opt(1e-3, "learning rate at the start")
    lr_final: float = _opt(0.1, "learning rate at the end of the budget, as a fraction of lr "
                           "(cosine decay over the budget; 1 = constant)")
    optimizer: str = _opt("adam", "'adam' or 'sgd'", ("adam", "sgd"))
    weight_decay: float = _opt(0.0, "L2 weight decay")
    dropout: float = _opt(0.1, "spatial dropout of the network")
    mirror: bool = _opt(True, "augment: mirror half of each batch left-right, swapping the "
                        "turn labels (the worlds are mirror-symmetric)")
    updates_per_push: int = _opt(25, "learner updates between two weight pushes to the nodes")
    min_dataset: int = _opt(64, "states needed before the learner starts")
    learner_threads: int = _opt(1, "torch threads of the learner process")
    # -- budget (the first one reached ends the run) -------------------------------------------
    minutes: float = _opt(17.0, "wall-clock budget in minutes (0 = no limit)")
    agent_runs: int = _opt(0, "budget in finished agent runs over all nodes (0 = no limit)")
    learner_updates: int = _opt(0, "budget in learner updates (0 = no limit)")
    # -- evaluation, logs, checkpoints ----------------------------------------------------------
    eval_every_minutes: float = _opt(2.5, "minutes between two held-out evaluations")
    eval_layouts: int = _opt(0, "evaluate on the first N test layouts (0 = all)")
    video: bool = _opt(True, "write an MP4 of one evaluation episode per evaluation")
    logger: str = _opt("csv", "TorchRL logger: 'csv' or 'tensorboard'", ("csv", "tensorboard"))
    runs_dir: str = _opt("runs", "parent folder of run directories")
    run_name: str = _opt("", "run directory name (default: <algo>-<time>)")
    progress: bool = _opt(True, "show a tqdm progress bar")

    def env_options(self) -> dict:
        """Options of the env every node and the evaluation build (``envs.core.NavConfig``)."""
        return {"image_size": tuple(self.image_size), "crop_bottom": self.crop_bottom,
                "depth": False, "speed_action": self.speed_action}

    @property
    def observed_size(self) -> tuple[int, int]:
        """(H, W) of the pixels the network sees (after the crop)."""
        h, w = self.image_size
        return (h - h // 2 if self.crop_bottom else h), w

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)


PRESETS: dict[str, dict] = {name: {} for name in IMITATION_ALGOS}


def options() -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(TrainConfig)}


def _coerce(key: str, raw, kind):
    if not isinstance(raw, str):
        return raw
    try:
        if kind is bool:
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return raw.lower() in ("true", "1", "yes")
        if kind is tuple:
            return tuple(int(v) for v in raw.replace("x", ",").split(","))
        return kind(raw)
    except ValueError:
        raise ConfigError(f"option {key}={raw!r}: expected {kind.__name__}"
                          + (" like 60,80 or 60x80" if kind is tuple else "")) from None


def _kind(f: dataclasses.Field):
    kind = typing.get_type_hints(TrainConfig)[f.name]
    return getattr(kind, "__origin__", kind)


def make_config(algo: str = "mindagger", overrides: dict | None = None) -> TrainConfig:
    """The preset of ``algo`` with ``overrides`` (strings are parsed to the field's type)."""
    if algo not in PRESETS:
        raise ConfigError(f"algo={algo!r} is unknown; use one of {', '.join(PRESETS)}")
    values = {"algo": algo, **PRESETS[algo]}
    fields = options()
    for key, raw in (overrides or {}).items():
        if key not in fields:
            raise ConfigError(f"unknown option {key!r}; run 'python -m pipeline train --help' "
                              "for the list")
        values[key] = _coerce(key, raw, _kind(fields[key]))
    config = TrainConfig(**values)
    validate(config)
    return config


def validate(config: TrainConfig) -> None:
    """Check choices and ranges; raise ``ConfigError`` naming the key."""
    for name, f in options().items():
        choices = f.metadata.get("choices")
        if choices and getattr(config, name) not in choices:
            raise ConfigError(f"option {name}={getattr(config, name)!r}: use one of {choices}")
    positive = ("nodes", "batch_size", "capacity", "updates_per_push", "min_dataset",
                "learner_threads")
    for name in positive:
        if getattr(config, name) < 1:
            raise ConfigError(f"option {name}={getattr(config, name)} must be at least 1")
    for name in ("alpha_pass_runs", "minutes", "agent_runs", "learner_updates", "eval_layouts"):
        if getattr(config, name) < 0:
            raise ConfigError(f"option {name}={getattr(config, name)} must be >= 0 (0 = no limit)")
    if not (config.minutes or config.agent_runs or config.learner_updates):
        raise ConfigError("no budget: set minutes, agent_runs or learner_updates above 0")
    if not 0.0 <= config.lr_final <= 1.0:
        raise ConfigError(f"option lr_final={config.lr_final} must be in [0, 1] (a fraction of lr)")
    if config.lr <= 0 or config.eval_every_minutes <= 0:
        raise ConfigError("options lr and eval_every_minutes must be positive")
    if len(config.image_size) != 2 or min(config.image_size) < 8:
        raise ConfigError(f"option image_size={config.image_size}: give H,W of at least 8")


def parse_overrides(pairs: list[str]) -> dict:
    """``["key=value", ...]`` to a dict; a pair without '=' raises ``ConfigError``."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ConfigError(f"argument {pair!r} is not key=value (e.g. minutes=5)")
        out[key.strip()] = value.strip()
    return out


def help_text() -> str:
    lines = []
    for name, f in options().items():
        choices = f.metadata.get("choices")
        extra = f" (one of {', '.join(choices)})" if choices else ""
        lines.append(f"  {name}={f.default!r}: {f.metadata['help']}{extra}")
    return "\n".join(lines)
