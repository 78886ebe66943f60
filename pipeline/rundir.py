"""Run directories: ``runs/<algo>-<time>/`` with the effective config, metrics, checkpoints.

Layout::

    config.json          the effective configuration of the run
    metrics.csv          one row per evaluation (see pipeline.reporting.figures)
    logs/                TorchRL logger output (CSV or TensorBoard)
    checkpoints/last.pt  network, optimiser, schedules, node run counters, counters
    dataset/             the memmap MinDagger dataset (collectors.make_dataset)
    replay/, episodes.csv  DQN's replay memory; RL training episodes (reinforcement learning)
    videos/, figures/    one MP4 per evaluation, PNG learning curves
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch

from pipeline.config import ConfigError, TrainConfig, make_config
from pipeline.rl_config import RL_ALGOS, RLConfig, reopen_rl_config

#: Options a resumed run may change (budgets and reporting); the rest fix the run's data.
RESUMABLE = ("minutes", "agent_runs", "learner_updates", "eval_every_minutes", "video",
             "progress", "logger", "learner_threads", "eval_layouts")


class RunDir:
    """One run's folder. Create it with :meth:`create`, reopen it with :meth:`open`."""

    def __init__(self, path: str | Path, config: TrainConfig | RLConfig):
        self.path, self.config = Path(path), config
        for sub in ("checkpoints", "videos", "figures", "logs"):
            (self.path / sub).mkdir(parents=True, exist_ok=True)

    @classmethod
    def create(cls, config: TrainConfig) -> "RunDir":
        name = config.run_name or f"{config.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
        path = Path(config.runs_dir) / name
        if (path / "config.json").exists():
            raise ConfigError(f"run directory {path} already holds a run; resume it with "
                              f"RESUME={path} or choose another run_name")
        path.mkdir(parents=True, exist_ok=True)
        (path / "config.json").write_text(config.to_json())
        return cls(path, config)

    @classmethod
    def open(cls, path: str | Path, overrides: dict | None = None) -> "RunDir":
        """Reopen a run; ``overrides`` may change only the options in :data:`RESUMABLE`
        (reinforcement-learning runs: :data:`pipeline.rl_config.RESUMABLE`)."""
        path = Path(path)
        if not (path / "config.json").exists():
            raise ConfigError(f"RESUME={path}: no config.json there; give a run directory "
                              "made by 'make train'")
        saved = json.loads((path / "config.json").read_text())
        if saved.get("algo") in RL_ALGOS:  # the reinforcement-learning family's own config
            config = reopen_rl_config(saved, overrides)
            (path / "config.json").write_text(config.to_json())
            return cls(path, config)
        for key in overrides or {}:
            if key not in RESUMABLE and key in saved:
                raise ConfigError(f"option {key!r} cannot change on resume (it fixes the run's "
                                  f"data); resumable options: {', '.join(RESUMABLE)}")
        algo = saved.pop("algo")
        values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in saved.items()}
        config = make_config(algo, {**values, **(overrides or {})})
        (path / "config.json").write_text(config.to_json())
        return cls(path, config)

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoints" / "last.pt"

    @property
    def metrics_csv(self) -> Path:
        return self.path / "metrics.csv"

    def save_checkpoint(self, state: dict) -> None:
        """Write atomically: a crash mid-write leaves the previous checkpoint intact."""
        tmp = self.checkpoint_path.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, self.checkpoint_path)

    def load_checkpoint(self) -> dict | None:
        if not self.checkpoint_path.exists():
            return None
        return torch.load(self.checkpoint_path, weights_only=False)

    def make_logger(self):
        """The TorchRL logger chosen by ``config.logger``, writing under ``logs/``."""
        if self.config.logger == "tensorboard":
            try:
                from torchrl.record.loggers.tensorboard import TensorboardLogger
                return TensorboardLogger(exp_name="train", log_dir=str(self.path / "logs"))
            except ImportError as exc:
                raise ConfigError("logger=tensorboard needs the tensorboard package: "
                                  ".venv/bin/pip install tensorboard") from exc
        from torchrl.record.loggers.csv import CSVLogger
        return CSVLogger(exp_name="train", log_dir=str(self.path / "logs"))

