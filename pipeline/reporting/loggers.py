"""Experiment loggers as the ecosystem has them: TorchRL's csv / tensorboard / wandb / mlflow.

:func:`make_logger` builds one (on :func:`torchrl.record.loggers.get_logger`), refusing with
:class:`LoggerUnavailable` where its package is missing; :func:`logger_available` checks that
without importing anything, so an option check can refuse a choice before a run starts.
:func:`log_hparams`, :func:`log_scalars` and :func:`log_video` log to any of them and never
crash on odd values; a video that cannot be logged only warns.

Videos: TorchRL's ``log_video`` takes uint8 ``(N, T, C, H, W)`` (:func:`torchrl_video`), but
its backends need more than their own package: tensorboard's ``add_video`` needs moviepy < 2
(``moviepy.editor``; with moviepy 2 it prints a line and logs an empty image), wandb's needs
moviepy, mlflow's and csv's ("mp4" format, as ``get_logger`` makes it) need torchcodec. So
:func:`log_video` encodes with the ffmpeg of ``imageio-ffmpeg`` (a dependency already, see
:mod:`pipeline.reporting.video`): an animated GIF image summary for tensorboard (what
``add_video`` writes), an H.264 MP4 for wandb (``wandb.Video(path)``) and mlflow (an artifact
under ``videos/``), and nothing for csv, whose record is the MP4 the evaluation writes.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import numbers
import os
import re
import subprocess
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from pipeline.reporting.mp4 import ffmpeg_exe, read_clip, write_mp4

LOGGERS = ("csv", "tensorboard", "wandb", "mlflow")
"""The logger kinds :func:`make_logger` builds."""

REQUIRES = {"csv": (), "tensorboard": ("tensorboard",), "wandb": ("wandb",),
            "mlflow": ("mlflow",)}
"""The packages each kind needs (import name = pip name here)."""


class LoggerUnavailable(ValueError):
    """The chosen logger's package is not installed (the message names the pip command)."""


def _check_kind(kind) -> str:
    if kind not in LOGGERS:
        raise ValueError(f"unknown logger {kind!r}; choose one of: {', '.join(LOGGERS)}")
    return kind


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def missing_packages(kind: str) -> list[str]:
    """The packages ``kind`` needs that are not installed (ValueError for an unknown kind)."""
    return [name for name in REQUIRES[_check_kind(kind)] if not _installed(name)]


def logger_available(kind: str) -> bool:
    """Whether ``kind``'s packages are installed; imports nothing. ValueError if unknown."""
    return not missing_packages(kind)


def _unavailable(kind: str, packages) -> LoggerUnavailable:
    names = " ".join(packages)
    return LoggerUnavailable(f"logger {kind!r} needs {names}, which is not installed: run "
                             f"`.venv/bin/pip install {names}` (or pip install '.[logging]')")


def check_logger(kind: str) -> str:
    """``kind`` if it is known and installed, else ValueError / :class:`LoggerUnavailable`."""
    missing = missing_packages(kind)
    if missing:
        raise _unavailable(kind, missing)
    return kind


def make_logger(kind: str, log_dir, exp_name: str = "train", **kwargs):
    """A TorchRL logger of ``kind`` (one of :data:`LOGGERS`) writing under ``log_dir``.

    - csv: ``log_dir/exp_name/scalars/<name>.csv`` and ``texts/hparams0.txt``.
    - tensorboard: event files in ``log_dir/exp_name``.
    - wandb: offline by default (``offline=True``, ``mode="offline"``: no network, no login;
      ``wandb sync`` uploads later), files in ``log_dir/wandb``; ``kwargs`` go to
      ``wandb.init`` (``project`` defaults to "mindagger"; ``offline=False`` to go online).
    - mlflow: a local store, ``sqlite:///log_dir/mlflow.db`` (MLflow 3.10+ no longer takes
      a plain-folder store) with artifacts in ``log_dir/mlartifacts``; ``tracking_uri`` and
      the other ``kwargs`` go to :class:`torchrl.record.loggers.MLFlowLogger`.

    Raises:
        ValueError: unknown ``kind`` (the message lists the allowed ones).
        LoggerUnavailable: its package is missing (the message names the pip command).
    """
    check_logger(kind)
    from torchrl.record.loggers import MLFlowLogger, get_logger

    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    try:
        if kind == "wandb":
            options = {"offline": True, "project": "mindagger", **kwargs}
            if options["offline"]:
                options.setdefault("mode", "offline")
            return get_logger("wandb", str(log_dir), exp_name, wandb_kwargs=options)
        if kind == "mlflow":
            # get_logger("mlflow") would point MLflow at a file:// folder store: refused by
            # MLflow >= 3.10, so the logger is built here with a local SQLite store.
            uri = (kwargs.pop("tracking_uri", None)
                   or f"sqlite:///{(log_dir / 'mlflow.db').resolve()}")
            kwargs.setdefault("artifact_location", (log_dir / "mlartifacts").resolve().as_uri())
            return MLFlowLogger(exp_name=exp_name, tracking_uri=uri, **kwargs)
        return get_logger(kind, str(log_dir), exp_name, **kwargs)
    except ImportError as err:  # installed but broken (e.g. a dependency of it is missing)
        raise LoggerUnavailable(f"logger {kind!r} could not start ({err}); reinstall it: "
                                f"`.venv/bin/pip install {' '.join(REQUIRES[kind])}`") from err


def close_logger(logger) -> None:
    """Close the files the csv logger keeps open (it reopens them on its next write); a flush
    that fails there (a full disk) is dropped, not retried when the process exits."""
    files = getattr(getattr(logger, "experiment", None), "files", None)
    if not isinstance(files, dict):
        return
    while files:
        _, f = files.popitem()
        try:
            f.close()
        except OSError:
            pass


def _kind_of(logger) -> str | None:
    from torchrl.record.loggers import CSVLogger, MLFlowLogger, TensorboardLogger, WandbLogger

    for kind, cls in (("csv", CSVLogger), ("tensorboard", TensorboardLogger),
                      ("wandb", WandbLogger), ("mlflow", MLFlowLogger)):
        if isinstance(logger, cls):
            return kind
    return None


# ---------------------------------------------------------------------------------- values

def _plain(value):
    """``value`` as bool / int / float / str: what every backend takes as a parameter."""
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    elif isinstance(value, np.ndarray) and value.size == 1:
        value = value.item()
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return str(value)  # tuples, lists, None, paths, enums ...


def flatten(config, prefix: str = "") -> dict:
    """Nested mappings (or a dataclass) as one dict with dotted keys and plain values."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        config = dataclasses.asdict(config)
    out = {}
    for key, value in config.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            value = dataclasses.asdict(value)
        if isinstance(value, Mapping) and value:
            out.update(flatten(value, name))
        else:
            out[name] = _plain(value)
    return out


def _number(value) -> float | None:
    """``value`` as a float if it is one number (NaN and inf kept), else None."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        if value.size != 1 or value.dtype.kind not in "biuf":
            return None
        value = value.reshape(()).item()
    if isinstance(value, (bool, np.bool_, numbers.Real)):
        return float(value)
    return None


def log_hparams(logger, config) -> dict:
    """Log the run's options once: ``config`` (nested dict or dataclass) flattened to dotted
    keys, values bool/int/float/str (tuples, None ... as their str). Returns what was logged."""
    params = flatten(config)
    kind = _kind_of(logger)
    if kind == "mlflow":
        # TorchRL's MLFlowLogger.log_hparams imports omegaconf, which mlflow does not need.
        import mlflow

        mlflow.log_params({k: v if not isinstance(v, str) else v[:6000]
                           for k, v in params.items()},
                          run_id=logger.experiment.info.run_id)
    else:
        logger.log_hparams(params)
    return params


def log_scalars(logger, prefix: str, scalars: Mapping, step: int) -> dict:
    """Log each number of ``scalars`` as ``prefix/key`` at ``step``; NaN / inf are logged as
    they are, non-numbers (str, None, arrays of several values ...) skipped. Returns what was
    logged."""
    values = {}
    for key, value in scalars.items():
        number = _number(value)
        if number is not None:
            values[f"{prefix}/{key}" if prefix else str(key)] = number
    if values:
        if hasattr(logger, "log_metrics"):
            logger.log_metrics(values, step=step)  # one row / call where the backend batches
        else:
            for name, value in values.items():
                logger.log_scalar(name, value, step=step)
    return values


# ---------------------------------------------------------------------------------- videos

def _frames(frames) -> np.ndarray:
    video = np.asarray(frames)
    if video.ndim != 4 or video.shape[-1] != 3 or video.dtype != np.uint8 or not len(video):
        raise ValueError(f"expected uint8 frames (T, H, W, 3), T > 0; got {video.dtype} "
                         f"{video.shape}")
    return video


def torchrl_video(frames) -> torch.Tensor:
    """uint8 (T, H, W, 3) frames as TorchRL's ``log_video`` takes them: (1, T, 3, H, W)."""
    return torch.from_numpy(np.ascontiguousarray(_frames(frames))).permute(0, 3, 1, 2)[None]


def encode_gif(frames, fps: float) -> bytes:
    """Animated GIF (palette per clip, looping) of uint8 (T, H, W, 3) frames, via ffmpeg."""
    video = _frames(frames)
    height, width = video.shape[1:3]
    command = [ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-f", "rawvideo",
               "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{float(fps):g}",
               "-i", "-", "-filter_complex", "split[a][b];[a]palettegen[p];[b][p]paletteuse",
               "-loop", "0", "-f", "gif", "-"]
    # run() kills and reaps ffmpeg on a timeout; input goes in while output is read
    done = subprocess.run(command, input=np.ascontiguousarray(video).tobytes(),
                          capture_output=True, timeout=120)
    if done.returncode != 0 or not done.stdout:
        message = done.stderr.decode(errors="replace").strip().splitlines()[:2]
        raise RuntimeError(f"ffmpeg could not encode the GIF (status {done.returncode}): "
                           + " | ".join(message))
    return done.stdout


def _tensorboard_video(logger, name: str, video: np.ndarray, step: int, fps: float) -> None:
    from tensorboard.compat.proto.summary_pb2 import Summary

    height, width = video.shape[1:3]
    image = Summary.Image(height=height, width=width, colorspace=3,
                          encoded_image_string=encode_gif(video, fps))
    writer = logger.experiment  # torch's SummaryWriter; add_video writes the same summary
    writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=name, image=image)]),
                                          step)
    writer.flush()


def _safe(name: str) -> str:
    return re.sub(r"[^\w.-]+", "_", name).strip("_") or "video"


def _wandb_video(logger, name: str, video: np.ndarray, step: int, fps: float) -> None:
    import wandb

    with tempfile.TemporaryDirectory() as folder:  # wandb copies it into the run's media
        path = write_mp4(video, Path(folder) / f"{_safe(name)}_{step}.mp4", fps)
        clip = wandb.Video(str(path))
        if hasattr(logger, "_log_payload"):  # TorchRL's per-prefix step bookkeeping
            logger._log_payload({name: clip}, step=step)
        else:
            logger.experiment.log({name: clip})


def _mlflow_video(logger, name: str, video: np.ndarray, step: int, fps: float) -> None:
    import mlflow

    with tempfile.TemporaryDirectory() as folder:
        path = write_mp4(video, Path(folder) / f"{_safe(name)}_step_{step:06d}.mp4", fps)
        mlflow.log_artifact(str(path), artifact_path="videos",
                            run_id=logger.experiment.info.run_id)


def log_video(logger, name: str, frames, step: int, fps: float | None = None, *,
              max_frames: int = 200) -> bool:
    """Hand an episode video to ``logger``; True if it was logged.

    Args:
        frames: uint8 RGB (T, H, W, 3), or the path of a video file (e.g. the evaluation's
            MP4), decoded here to at most ``max_frames`` evenly spaced frames.
        fps: its rate; default: the file's (divided by the sampling stride) for a path,
            10 (the env's control rate) for frames.

    tensorboard: an animated GIF image summary; wandb: an H.264 ``wandb.Video``; mlflow: an
    H.264 artifact ``videos/<name>_step_<step>.mp4``; csv: nothing (False: the MP4 on disk
    is the record). Any failure (an unreadable file included) warns (RuntimeWarning) and
    returns False, never raises.
    """
    try:
        kind = _kind_of(logger)
        if kind == "csv":
            return False
        if isinstance(frames, (str, os.PathLike)):
            frames, file_fps = read_clip(frames, max_frames)
            fps = file_fps if fps is None else fps
        fps = 10.0 if fps is None else fps
        video = _frames(frames)
        if not (math.isfinite(float(fps)) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps}")
        if kind in ("tensorboard", "wandb", "mlflow"):
            {"tensorboard": _tensorboard_video, "wandb": _wandb_video,
             "mlflow": _mlflow_video}[kind](logger, name, video, int(step), float(fps))
        else:  # another TorchRL logger: its own log_video, in the layout TorchRL uses
            logger.log_video(name, torchrl_video(video), step=int(step), fps=fps)
        return True
    except Exception as err:  # noqa: BLE001 - a video must never stop training
        warnings.warn(f"video {name!r} was not logged to {type(logger).__name__}: {err}",
                      RuntimeWarning, stacklevel=2)
        return False
