"""Run directories: ``runs/<algo>-<time>/`` with the effective config, metrics, checkpoints.

Layout::

    config.json          the effective options of the run (pipeline.config.options)
    metrics.csv          one row per evaluation (pipeline.reporting.figures)
    policy.pt            the network: state dict + what rebuilds it (torch.load weights_only)
    checkpoints/last.pt  one layout for every family: policy, optimiser, counters, loop_state
    checkpoints/previous.pt  the checkpoint before (kept when last.pt is replaced)
    logs/                the TorchRL logger's output (csv, tensorboard, wandb, mlflow)
    dataset/ | replay/   the MinDagger dataset (imitation) | DQN's frame replay
    episodes.csv         reinforcement learning: one row per training episode
    nodes/, videos/, figures/
    .lock                held (flock) by the one process training the run; holds its pid

:meth:`RunDir.create` starts a run, :meth:`RunDir.resume` continues one (only
:data:`~pipeline.config.reopening.RESUMABLE` options may change; ``config.json`` is rewritten with the
effective values), :meth:`RunDir.read` opens one read-only (evaluation: nothing is written,
nothing is locked, so it works while the run trains).

Fail-safe: both writers lock the directory for the life of the process (a second one is refused
with the holder's pid; the kernel drops the lock of a killed process) and check rendering and
free space first (:func:`pipeline.runs.safety.preflight`); ``config.json``, checkpoints and
``policy.pt`` are written to a temporary file, fsynced and renamed; a resume drops a
half-written last line of ``metrics.csv`` / ``episodes.csv``; a damaged, foreign or crafted file
is refused with one :class:`ConfigError` line naming it and the fix.
"""

from __future__ import annotations

import fcntl
import io
import json
import os
import sys
import time
from pathlib import Path

import torch

from pipeline.config.errors import ConfigError
from pipeline.config.resolve import reopen_config
from pipeline.config.options import Config
from pipeline.config.reopening import EVAL_OVERRIDES, RESUMABLE
from pipeline.runs.files import repair_csv, write_atomic
from pipeline.worlds import hooks

POLICY_FORMAT = "mindagger-policy/1"
CHECKPOINT_KEYS = ("policy", "optimiser", "counters", "loop_state")
#: Checkpoint keys renamed since 0.1.0, old -> new: a checkpoint written with the old key loads.
CHECKPOINT_RENAMED = {"family": "loop_state"}
#: Files a resume repairs when their last line was cut short (a kill or a full disk mid-write).
CSV_FILES = ("metrics.csv", "episodes.csv")
#: Lock files this process holds: resolved run directory -> open descriptor.
_HELD: dict[str, int] = {}


class RunDir:
    """One run's folder and its files."""

    def __init__(self, path: str | Path, config: Config, writable: bool = True):
        self.path, self.config, self.writable = Path(path), config, writable
        hooks(config).resolve_paths(config, self.path)  # e.g. the buzz wire's <run>/fenet.pt
        if writable:
            hold_lock(self.path)
            for sub in ("checkpoints", "videos", "figures", "logs"):
                (self.path / sub).mkdir(parents=True, exist_ok=True)

    @classmethod
    def create(cls, config: Config) -> "RunDir":
        from pipeline.runs.safety import preflight, stops_on_full_disk

        preflight(config, config.log.runs_dir)  # before any folder is made
        path = _new_folder(config)
        with stops_on_full_disk(path):
            hold_lock(path)
            if (path / "config.json").exists():
                raise ConfigError(f"run directory {path} already holds a run; resume it with "
                                  f"RUN={path} or choose another log.run_name")
            write_atomic(path / "config.json", config.to_json().encode())
            return cls(path, config)

    @classmethod
    def resume(cls, path: str | Path, overrides: dict | None = None,
               algo: str | None = None) -> "RunDir":
        """Continue the run at ``path``; ``algo`` (the command line's ``--algo``, if given)
        must be the run's."""
        from pipeline.runs.safety import preflight, stops_on_full_disk

        path = Path(path)
        saved = read_config(path)
        if algo and isinstance(saved, dict) and saved.get("algo") not in (None, algo):
            raise ConfigError(f"{path / 'config.json'} is a run of --algo {saved['algo']}, not "
                              f"--algo {algo}; drop --algo or give --algo {saved['algo']} (make "
                              f"train ALGO={saved['algo']} RUN={path}) to resume it")
        config = reopen_config(saved, overrides, RESUMABLE, source=str(path / "config.json"))
        preflight(config, path, resuming=True)
        hold_lock(path)  # before anything is written
        with stops_on_full_disk(path):
            for name in CSV_FILES:
                repair_csv(path / name)
            write_atomic(path / "config.json", config.to_json().encode())
            return cls(path, config)

    @classmethod
    def read(cls, path: str | Path, overrides: dict | None = None) -> "RunDir":
        """Open a run read-only: ``overrides`` among :data:`~pipeline.config.reopening.EVAL_OVERRIDES`."""
        config = reopen_config(read_config(path), overrides, EVAL_OVERRIDES,
                               source=str(Path(path) / "config.json"))
        return cls(path, config, writable=False)

    # -- files ------------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoints" / "last.pt"

    @property
    def previous_path(self) -> Path:
        return self.path / "checkpoints" / "previous.pt"

    @property
    def policy_path(self) -> Path:
        return self.path / "policy.pt"

    @property
    def metrics_csv(self) -> Path:
        return self.path / "metrics.csv"

    def save_checkpoint(self, state: dict) -> None:
        """Write atomically; the checkpoint it replaces becomes ``previous.pt``."""
        write_atomic(self.checkpoint_path, _serialise(state), keep=self.previous_path)

    def load_checkpoint(self) -> dict | None:
        """The last checkpoint, loaded with ``weights_only=True`` (tensors and plain data);
        ``previous.pt`` where a crash came between its two renames and left no ``last.pt``. A
        key saved under an old name (:data:`CHECKPOINT_RENAMED`: 0.1.0's ``"family"``) is read
        as its new one."""
        path = self.checkpoint_path
        if not path.exists():
            if not self.previous_path.exists():
                return None
            path = self.previous_path
        state = _load(path, "resume", f"replace it with {self.previous_path.name} (the "
                      f"checkpoint before: mv {self.previous_path} {path}) or remove it")
        if isinstance(state, dict):
            for old, new in CHECKPOINT_RENAMED.items():
                if old in state and new not in state:
                    state[new] = state.pop(old)
        if not isinstance(state, dict) or not set(CHECKPOINT_KEYS) <= set(state):
            raise ConfigError(f"resume: {path} is not a mindagger checkpoint (it lacks "
                              f"{', '.join(CHECKPOINT_KEYS)}); remove it or restore the file")
        return state

    def save_policy(self, kind: str, options: dict, state_dict: dict, extra: dict) -> None:
        """``policy.pt``: the network's state dict and what rebuilds it (plain data only)."""
        write_atomic(self.policy_path, _serialise(
            {"format": POLICY_FORMAT, "algo": self.config.algo, "network": kind,
             "network_options": options, "state_dict": state_dict,
             "config": self.config.to_dict(), **extra}))

    def keep_policy(self, index: int) -> Path:
        """A copy of ``policy.pt`` as ``weights/eval-<index>.pt`` (``eval.keep_weights``)."""
        out = self.path / "weights" / f"eval-{index:03d}.pt"
        out.parent.mkdir(exist_ok=True)
        write_atomic(out, self.policy_path.read_bytes())
        return out

    def kept_policies(self) -> dict[int, Path]:
        """``{evaluation index: weights file}`` of the weights ``eval.keep_weights`` kept."""
        return {int(p.stem.split("-")[1]): p
                for p in sorted((self.path / "weights").glob("eval-[0-9][0-9][0-9].pt"))}

    def load_policy(self, path: Path | None = None) -> dict:
        """``policy.pt`` (or a kept ``weights/eval-NNN.pt``), checked to be one."""
        path = Path(path) if path is not None else self.policy_path
        if not path.exists():
            raise ConfigError(f"{path} does not exist: the run saved no policy yet "
                              "(it is written at each evaluation and at the end)")
        payload = _load(path, "RUN", "resume the run to write it again")
        if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
            raise ConfigError(f"{path} is not a {POLICY_FORMAT} file; resume the "
                              "run to write it again")
        return payload


def read_config(path: str | Path) -> dict:
    file = Path(path) / "config.json"
    if not file.exists():
        raise ConfigError(f"{Path(path)}: no config.json there; give a run directory made by "
                          "'make train'")
    try:
        return json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{file} is not valid JSON ({err}); the run directory is damaged: "
                          "restore config.json or start a new run") from None


# -- locking ----------------------------------------------------------------------------------
def hold_lock(path: Path) -> None:
    """Hold ``path/.lock`` exclusively for the life of this process (again: a no-op); a
    :class:`ConfigError` naming the holder's pid when another process holds it."""
    key = str(Path(path).resolve())
    if key in _HELD:
        return
    fd = os.open(Path(path) / ".lock", os.O_RDWR | os.O_CREAT, 0o644)  # not inherited
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise ConfigError(f"run directory {path} is in use by process {holder} (a train or "
                          "resume of this run); wait for it to end or stop it, then try again; "
                          "pipeline eval works meanwhile") from None
    except OSError as err:  # a file system without locks (some network mounts)
        print(f"warning: {Path(path) / '.lock'} cannot be locked here ({err.strerror}); make "
              "sure no other process trains this run", file=sys.stderr)
    try:
        os.pwrite(fd, f"{os.getpid():>10}\n".encode(), 0)  # fixed width: never truncated
    except OSError:
        pass  # a full disk: the lock holds without the pid
    _HELD[key] = fd


def release_lock(path: Path) -> None:
    """Let another process train the run at ``path`` (the lock is otherwise held to exit)."""
    fd = _HELD.pop(str(Path(path).resolve()), None)
    if fd is not None:
        os.close(fd)


def _new_folder(config: Config) -> Path:
    """``log.run_name`` under ``log.runs_dir``, or a fresh ``<algo>-<time>[-k]`` folder
    (made exclusively, so two runs started in one second get two folders)."""
    parent = Path(config.log.runs_dir)
    if config.log.run_name:
        path = parent / config.log.run_name
        path.mkdir(parents=True, exist_ok=True)
        return path
    base = f"{config.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
    parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        path = parent / (base if k == 1 else f"{base}-{k}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise ConfigError(f"{parent} holds {base} to {base}-999; set log.run_name")


def _serialise(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def _load(path: Path, what: str, fix: str):
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as err:  # truncated, corrupt or crafted: never unpickle code
        raise ConfigError(f"{what}: {path} cannot be loaded as plain tensors and data "
                          f"({type(err).__name__}): it is damaged or not written by mindagger; "
                          f"{fix}") from None
