"""Fail-safe checks of a run: before it starts, at each update and at each write.

* :func:`preflight` — before a run directory is made or reopened: off-screen rendering works
  (:func:`check_rendering`) and the disk holds the dataset / replay the run will fill
  (:func:`check_disk`; ``replay.disk_check=warn`` only warns);
* :func:`guarded_step` — one optimiser step that is taken only when the loss and the total
  gradient norm are finite (one check of both per update; ``optim.nonfinite``: ``stop`` ends
  the run, ``skip`` drops the batch and counts it);
* :func:`all_finite` — what a checkpoint is checked with before it is written;
* :func:`stops_on_full_disk` — a full disk (ENOSPC) anywhere in a run becomes one
  :class:`~pipeline.config.errors.RunStopped` line naming the run directory.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import math
import os
import shutil
import sys
from pathlib import Path

import torch

from pipeline.config.errors import ConfigError, RunStopped

#: Free space a run needs besides its dataset / replay: checkpoints (last, previous and the
#: temporary one), policy.pt, metrics, figures and videos.
MARGIN_BYTES = 64 * 2**20
#: Non-finite batches in a row after which ``optim.nonfinite=skip`` stops all the same: the
#: weights themselves are then likely broken.
SKIP_LIMIT = 100


# -- before the run ---------------------------------------------------------------------------
def preflight(config, path, resuming: bool = False) -> None:
    """Rendering and free space, before anything is written: ``path`` is the run directory
    (a resume) or the folder it will be made in."""
    check_rendering()
    check_disk(config, path, resuming)


@functools.cache
def _rendering_problem() -> str | None:
    """None when this process can render one tiny off-screen frame, else what failed."""
    try:
        from envs import gl

        gl.select_backend()
        from dm_control import mujoco

        mujoco.Physics.from_xml_string("<mujoco/>").render(8, 8)
    except Exception as err:  # GL set-ups fail with many exception types
        lines = str(err).strip().splitlines()
        return f"{type(err).__name__}: {lines[0] if lines else ''}"
    return None


def check_rendering() -> None:
    """A :class:`ConfigError` naming ``MUJOCO_GL`` and the fix when off-screen rendering fails."""
    problem = _rendering_problem()
    if problem:
        from envs.gl import FIX

        raise ConfigError(f"off-screen rendering fails with MUJOCO_GL="
                          f"{os.environ.get('MUJOCO_GL', '')!r} ({problem}); {FIX}")


def bytes_per_row(config) -> int:
    """Disk bytes of one row of the run's store: a dataset state (imitation), a replay frame
    (DQN); 0 for PPO / A3C, which keep no store."""
    if config.family == "imitation":
        from collectors.dataset import example_record, row_bytes

        from pipeline.build.parts import dataset_columns

        return row_bytes(example_record(config.observed_size, **dataset_columns(config)))
    from pipeline.config.algorithms import DQN

    if config.algo in DQN:
        from collectors.frame_replay import SCALARS
        from pipeline.build.networks import observation_spec

        _, shape, dtype = observation_spec(config)
        size = torch.empty((), dtype=dtype).element_size()
        for n in shape:
            size *= n
        return size + sum(torch.empty((), dtype=d).element_size() for d in SCALARS.values())
    return 0


def check_disk(config, path, resuming: bool = False) -> None:
    """Refuse (or with ``replay.disk_check=warn`` warn about) a run whose store and
    :data:`MARGIN_BYTES` do not fit in the free space at ``path`` (a resumed run: what its
    store does not occupy yet)."""
    path, per_row = Path(path), bytes_per_row(config)
    rows = config.replay.capacity if per_row else 0
    store = path / ("dataset" if config.family == "imitation" else "replay")
    need = max(rows * per_row - _allocated(store), 0) + MARGIN_BYTES
    free = shutil.disk_usage(_existing(path)).free
    if need <= free:
        return
    what = (f"replay.capacity={rows} needs about {_size(need)} free ({rows} rows x {per_row} "
            f"bytes + {_size(MARGIN_BYTES)} for checkpoints and reports)" if rows else
            f"the run needs about {_size(need)} free for its checkpoints and reports")
    fix = "lower replay.capacity, free space" if rows and not resuming else "free space"
    message = (f"{what} in {path}, and {_size(free)} is free there; {fix} there, or set "
               "replay.disk_check=warn to start anyway")
    if config.replay.disk_check == "warn":
        print(f"warning: {message}", file=sys.stderr)
        return
    raise ConfigError(message)


def _allocated(folder: Path) -> int:
    """Bytes the files under ``folder`` already occupy (memmaps are sparse until written)."""
    if not folder.exists():
        return 0
    return sum(p.stat().st_blocks * 512 for p in folder.rglob("*") if p.is_file())


def _existing(path: Path) -> Path:
    """``path`` or its nearest existing parent (the folder of a run not made yet)."""
    path = path.absolute()
    while not path.exists():
        path = path.parent
    return path


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if abs(n) < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


# -- at each update ---------------------------------------------------------------------------
class NonFinite:
    """What ``optim.nonfinite`` does with a batch whose loss or gradient norm is NaN or
    infinite: ``stop`` raises :class:`RunStopped` before the step, so the weights stay as they
    were; ``skip`` counts it in ``counters["nonfinite_skips"]`` and drops it. A step that makes
    the weights themselves overflow stops the run in either mode and marks them ``tainted``:
    no checkpoint is written from them (:meth:`pipeline.loops.harness.Harness.checkpoint`)."""

    def __init__(self, mode: str, counters: dict, run_path):
        self.mode, self.counters, self.in_a_row = mode, counters, 0
        self.run_path, self.tainted = Path(run_path), False
        counters.setdefault("nonfinite_skips", 0)

    def allows(self, loss: float, norm: float) -> bool:
        """Whether the batch may step; False: skipped and counted."""
        if math.isfinite(loss) and math.isfinite(norm):
            self.in_a_row = 0
            return True
        seen = f"loss={loss:.3g}, gradient norm={norm:.3g} at learner update {self._next()}"
        if self.mode == "skip" and self.in_a_row + 1 < SKIP_LIMIT:
            self.in_a_row += 1
            self.counters["nonfinite_skips"] += 1
            return False
        raise self.stopped(f"{SKIP_LIMIT} batches in a row were non-finite (the last: {seen})"
                           if self.mode == "skip" else f"a non-finite loss or gradient ({seen})",
                           "the run stopped before applying it")

    def check_weights(self, norm: float) -> None:
        """After a step: the total norm of the weights must be finite."""
        if not math.isfinite(norm):
            self.tainted = True
            raise self.stopped(f"the step of learner update {self._next()} made the weights "
                               f"overflow (weight norm={norm:.3g})", "no checkpoint was "
                               "written from them", "start a new run with a lower optim.lr")

    def stopped(self, why: str, what: str = "the run stopped", fix: str = "") -> RunStopped:
        fix = fix or ("lower optim.lr in a new run, or resume with optim.nonfinite=skip to drop "
                      "non-finite batches")
        return RunStopped(f"{why}: {what} and {kept(self.run_path)}; {fix}")

    def _next(self) -> int:
        return self.counters["learner_updates"] + 1


def guarded_step(guard: NonFinite, optimiser, parameters, loss: torch.Tensor,
                 max_norm: float | None = None) -> float | None:
    """Backward, the total gradient norm (clipped to ``max_norm`` when given), then the step
    if ``guard`` allows it, and the weights' total norm after it; the gradient norm before
    clipping, or None for a skipped batch. One fused norm and one device sync per check."""
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    params = [p for p in parameters if p.grad is not None]
    if max_norm:
        norm = torch.nn.utils.clip_grad_norm_(params, max_norm)
    else:
        norm = torch.nn.utils.get_total_norm([p.grad for p in params])
    values = torch.stack([loss.detach().float(), norm.float().to(loss.device)]).tolist()
    if not guard.allows(*values):
        optimiser.zero_grad(set_to_none=True)
        return None
    optimiser.step()
    with torch.no_grad():
        guard.check_weights(float(torch.nn.utils.get_total_norm(params)))
    return values[1]


def all_finite(*states) -> bool:
    """Whether every floating-point tensor in ``states`` (nested dicts / lists) is finite."""
    pending = list(states)
    while pending:
        item = pending.pop()
        if isinstance(item, dict):
            pending.extend(item.values())
        elif isinstance(item, (list, tuple)):
            pending.extend(item)
        elif torch.is_tensor(item) and item.is_floating_point() and not bool(
                torch.isfinite(item).all()):
            return False
    return True


# -- at each write ----------------------------------------------------------------------------
def is_disk_full(err: BaseException, path=None) -> bool:
    """An ENOSPC / EDQUOT, raised as it is or by a writer that hides the errno (``torch.save``
    says ``unexpected pos``): then a write error while ``path``'s disk has under 1 MiB free."""
    if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    text = str(err)
    if "No space left on device" in text or "Disk quota exceeded" in text:
        return True
    writing = any(word in text for word in ("write", "inline_container", "unexpected pos"))
    return bool(path) and writing and shutil.disk_usage(_existing(Path(path))).free < 2**20


def disk_full(path, doing: str = "") -> RunStopped:
    """The one line of a run stopped by a full disk at ``path``."""
    path = Path(path)
    free = shutil.disk_usage(_existing(path)).free
    return RunStopped(f"no space left on the device of {path} ({_size(free)} free"
                      f"{', ' + doing if doing else ''}): the run stopped and {kept(path)}; "
                      f"free space there, then resume with RUN={path}")


def kept(run_path) -> str:
    """What a stopped run keeps to resume from (for its one line)."""
    folder = Path(run_path) / "checkpoints"
    if (folder / "last.pt").exists():
        if (folder / "previous.pt").exists():
            return f"{folder / 'last.pt'} and previous.pt (the checkpoint before) are kept"
        return f"{folder / 'last.pt'} (the last checkpoint) is kept"
    return "no checkpoint was written yet"


def check_space(path, need: int, doing: str) -> None:
    """:func:`disk_full` before ``need`` bytes are written at ``path`` without room."""
    if shutil.disk_usage(_existing(Path(path))).free < need:
        raise disk_full(path, doing)


@contextlib.contextmanager
def stops_on_full_disk(path):
    """Inside: a full disk ends the run with :func:`disk_full` instead of a traceback."""
    try:
        yield
    except (OSError, RuntimeError) as err:
        if not is_disk_full(err, path):
            raise
        raise disk_full(path) from err
