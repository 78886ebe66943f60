"""Run directories: ``runs/<algo>-<time>/`` with the effective config, metrics, checkpoints.

Layout::

    config.json          the effective options of the run (pipeline.options)
    metrics.csv          one row per evaluation (pipeline.reporting.figures)
    policy.pt            the network: state dict + what rebuilds it (torch.load weights_only)
    checkpoints/last.pt  one layout for every family: policy, optimiser, counters, family state
    logs/                the TorchRL logger's output (csv, tensorboard, wandb, mlflow)
    dataset/ | replay/   the MinDagger dataset (imitation) | DQN's frame replay
    episodes.csv         reinforcement learning: one row per training episode
    nodes/, videos/, figures/

:meth:`RunDir.create` starts a run, :meth:`RunDir.resume` continues one (only
:data:`~pipeline.options.RESUMABLE` options may change; ``config.json`` is rewritten with the
effective values), :meth:`RunDir.read` opens one read-only (evaluation: nothing is written).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch

from pipeline.errors import ConfigError
from pipeline.config import reopen_config
from pipeline.options import EVAL_OVERRIDES, RESUMABLE, Config

POLICY_FORMAT = "mindagger-policy/1"


class RunDir:
    """One run's folder and its files."""

    def __init__(self, path: str | Path, config: Config, writable: bool = True):
        self.path, self.config, self.writable = Path(path), config, writable
        if writable:
            for sub in ("checkpoints", "videos", "figures", "logs"):
                (self.path / sub).mkdir(parents=True, exist_ok=True)

    @classmethod
    def create(cls, config: Config) -> "RunDir":
        name = config.log.run_name or f"{config.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
        path = Path(config.log.runs_dir) / name
        if (path / "config.json").exists():
            raise ConfigError(f"run directory {path} already holds a run; resume it with "
                              f"RESUME={path} or choose another log.run_name")
        path.mkdir(parents=True, exist_ok=True)
        (path / "config.json").write_text(config.to_json())
        return cls(path, config)

    @classmethod
    def resume(cls, path: str | Path, overrides: dict | None = None) -> "RunDir":
        config = reopen_config(read_config(path), overrides, RESUMABLE,
                               source=str(Path(path) / "config.json"))
        (Path(path) / "config.json").write_text(config.to_json())
        return cls(path, config)

    @classmethod
    def read(cls, path: str | Path, overrides: dict | None = None) -> "RunDir":
        """Open a run read-only: ``overrides`` among :data:`~pipeline.options.EVAL_OVERRIDES`."""
        config = reopen_config(read_config(path), overrides, EVAL_OVERRIDES,
                               source=str(Path(path) / "config.json"))
        return cls(path, config, writable=False)

    # -- files ------------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoints" / "last.pt"

    @property
    def policy_path(self) -> Path:
        return self.path / "policy.pt"

    @property
    def metrics_csv(self) -> Path:
        return self.path / "metrics.csv"

    def save_checkpoint(self, state: dict) -> None:
        """Write atomically: a crash mid-write leaves the previous checkpoint intact."""
        _atomic_save(state, self.checkpoint_path)

    def load_checkpoint(self) -> dict | None:
        """The last checkpoint, loaded with ``weights_only=True`` (tensors and plain data)."""
        if not self.checkpoint_path.exists():
            return None
        return _load(self.checkpoint_path, "RESUME")

    def save_policy(self, kind: str, options: dict, state_dict: dict, extra: dict) -> None:
        """``policy.pt``: the network's state dict and what rebuilds it (plain data only)."""
        _atomic_save({"format": POLICY_FORMAT, "algo": self.config.algo, "network": kind,
                      "network_options": options, "state_dict": state_dict,
                      "config": self.config.to_dict(), **extra}, self.policy_path)

    def load_policy(self) -> dict:
        if not self.policy_path.exists():
            raise ConfigError(f"{self.policy_path} does not exist: the run saved no policy yet "
                              "(it is written at each evaluation and at the end)")
        payload = _load(self.policy_path, "RUN")
        if payload.get("format") != POLICY_FORMAT:
            raise ConfigError(f"{self.policy_path} is not a {POLICY_FORMAT} file")
        return payload


def read_config(path: str | Path) -> dict:
    file = Path(path) / "config.json"
    if not file.exists():
        raise ConfigError(f"{Path(path)}: no config.json there; give a run directory made by "
                          "'make train'")
    try:
        return json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{file} is not valid JSON ({err}); the run directory is damaged") \
            from None


def _atomic_save(obj, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _load(path: Path, what: str):
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as err:  # truncated, corrupt or crafted: never unpickle code
        raise ConfigError(f"{what}: {path} cannot be loaded as plain tensors and data "
                          f"({type(err).__name__}); it is damaged or not written by mindagger") \
            from None
