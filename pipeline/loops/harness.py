"""The run harness every family's loop is written on.

A loop builds its parts, then hands the harness what it needs and calls :meth:`Harness.step`
once per iteration::

    h = Harness(run)                                      # seeding, threads, device, counters
    loop_state = h.restore(network, optimiser)            # None for a new run
    with h.session(nodes, policy, network, optimiser, state=..., columns=...):
        while not h.done():
            ...collect / update...                        # the family's own region
            h.step(train_scalars)

The harness owns what the loops used to repeat: the budget (minutes, agent runs, frames,
updates), the cosine learning rate, one checkpoint layout (``policy`` + ``optimiser`` +
``counters`` + ``loop_state``) and ``policy.pt``, training scalars to the logger every
``log.every_updates`` updates, evaluation in its own process on a snapshot of the weights
(:class:`pipeline.eval.process.Evaluator`: the learner never waits for it), the metrics rows,
figures and videos, and the progress bar. Fail-safe (:mod:`pipeline.runs.safety`): the loops step
through :func:`~pipeline.runs.safety.guarded_step` with ``h.nonfinite`` (a finite loss and gradient
norm only, ``optim.nonfinite``), a checkpoint holding NaN or infinity is never written, and a
full disk stops the run with one line while the last checkpoint stays intact.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time

import torch

from pipeline.build import networks
from pipeline.runs import safety, stop
from pipeline.config.errors import ConfigError
from pipeline.reporting import figures
from pipeline.reporting.progress import Progress
from pipeline.runs.files import write_metrics_row
from pipeline.runs.rundir import RunDir
from pipeline.eval.spec import evaluation_spec


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def learner_device(cfg) -> tuple[torch.device, object]:
    """The learner's device and, with ``ray.num_gpus_learner``, the Ray reservation of its
    GPUs (collectors.ray_learner.LearnerGpus; it trains on the first)."""
    count = cfg.ray.num_gpus_learner if cfg.nodes.backend == "ray" else 0
    if not count:
        return resolve_device(cfg.device), None
    from collectors.ray_learner import LearnerGpus

    gpus = LearnerGpus(count, address=cfg.ray.address)
    return torch.device("cuda", gpus.devices[0]), gpus


def budget_fraction(config, counters: dict, elapsed: float) -> float:
    """How much of ``config``'s budget ``counters`` (and ``elapsed`` seconds) spent, in [0, 1]:
    the largest share over the budgets set."""
    b, c = config.budget, counters
    shares = [elapsed / (60 * b.minutes) if b.minutes else 0.0,
              c["learner_updates"] / b.learner_updates if b.learner_updates else 0.0]
    if config.family == "imitation" and b.agent_runs:
        shares.append(c["agent_runs"] / b.agent_runs)
    if config.family == "rl" and b.frames:
        shares.append(c["frames"] / b.frames)
    return min(1.0, max(shares))


class RunningMeans:
    """Means of scalars since the last :meth:`take` (what a row or a log line reports)."""

    def __init__(self):
        self.sums: dict[str, float] = {}
        self.n = 0

    def add(self, scalars: dict) -> None:
        for key, value in scalars.items():
            value = float(value.detach().float().mean()) if torch.is_tensor(value) else float(value)
            self.sums[key] = self.sums.get(key, 0.0) + value
        self.n += 1

    def take(self, keys=(), prefix: str = "train_") -> dict:
        """The means (NaN for a key of ``keys`` not seen), then start again."""
        sums = {**{k: math.nan for k in keys}, **self.sums}
        out = {f"{prefix}{k}": v / max(self.n, 1) for k, v in sums.items()}
        self.sums, self.n = {}, 0
        return out


class Harness:
    """Budget, counters, checkpoints, logging, evaluation and progress of one run."""

    def __init__(self, run: RunDir):
        self.run, self.config = run, run.config
        cfg = self.config
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(cfg.optim.threads)
        self.device, self._gpus = learner_device(cfg)
        if cfg.deterministic:  # CPU kernels are; cuDNN must be told
            torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = True, False
        self.counters = {"learner_updates": 0, "wall_seconds": 0.0, "evaluations": 0,
                         "weight_pushes": 0, "frames": 0, "agent_runs": 0,
                         "frames_to_50pct": math.nan, "updates_to_50pct": math.nan,
                         "nonfinite_skips": 0}
        self.nonfinite = safety.NonFinite(cfg.optim.nonfinite, self.counters, run.path)
        self._row_means, self._log_means = RunningMeans(), RunningMeans()
        self._session_start = time.monotonic()
        self._logger = None

    # -- devices --------------------------------------------------------------------------------
    def acting_copy(self, network: torch.nn.Module) -> torch.nn.Module:
        """The network the nodes act with: ``network`` itself on CPU, else a CPU copy that
        :meth:`sync` refreshes before each weight push."""
        if self.device.type == "cpu":
            return network
        return copy.deepcopy(network).cpu()

    @staticmethod
    def sync(acting: torch.nn.Module, network: torch.nn.Module) -> None:
        if acting is not network:
            acting.load_state_dict({k: v.cpu() for k, v in network.state_dict().items()})

    # -- checkpoints ----------------------------------------------------------------------------
    def restore(self, network: torch.nn.Module, optimiser) -> dict | None:
        """Load the last checkpoint into ``network`` and ``optimiser``; the loop's own state."""
        state = self.run.load_checkpoint()
        if state is None:
            return None
        try:
            network.load_state_dict(state["policy"])
            optimiser.load_state_dict(state["optimiser"])
        except (RuntimeError, ValueError, KeyError, TypeError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ConfigError(f"resume: {self.run.checkpoint_path} does not fit this run's "
                              f"network and optimiser ({first}); it belongs to another run: "
                              "restore the run's own checkpoint or remove it") from None
        self.counters.update(state["counters"])
        return state["loop_state"]

    def checkpoint(self) -> bool:
        """``checkpoints/last.pt`` (one layout for every family; the one it replaces becomes
        ``previous.pt``) and ``policy.pt``. False, and only the stores' cursors written, when
        the weights or the optimiser hold NaN or infinity or a step made them overflow;
        :class:`RunStopped` when the disk lacks room."""
        s = self._session
        self.counters["wall_seconds"] = self.elapsed()
        self._session_start = time.monotonic()
        room = sum(p.stat().st_size for p in (self.run.checkpoint_path, self.run.policy_path)
                   if p.exists())
        safety.check_space(self.run.path, room + 2**20, "before writing a checkpoint")
        loop_state = s["state"]()  # the stores' cursors in any case: what was collected is kept
        weights = {k: v.detach().cpu() for k, v in s["network"].state_dict().items()}
        optimiser = s["optimiser"].state_dict()
        if self.nonfinite.tainted or not safety.all_finite(weights, optimiser["state"]):
            self.nonfinite.tainted = True
            return False
        self.run.save_checkpoint({"policy": weights, "optimiser": optimiser,
                                  "counters": dict(self.counters), "loop_state": loop_state})
        kind, options = networks.network_spec(self.config)
        self.run.save_policy(kind, options, weights, {"counters": dict(self.counters)})
        return True

    def _checkpoint_or_stop(self) -> None:
        if not self.checkpoint():
            raise self.nonfinite.stopped(
                f"the weights or their statistics hold NaN or infinity at learner update "
                f"{self.counters['learner_updates']}", "no checkpoint was written from them",
                "start a new run with a lower optim.lr")

    # -- budget ---------------------------------------------------------------------------------
    def elapsed(self) -> float:
        return self.counters["wall_seconds"] + time.monotonic() - self._session_start

    def budget_fraction(self) -> float:
        """How much of the budget is spent, in [0, 1]: the largest share over those set."""
        return budget_fraction(self.config, self.counters, self.elapsed())

    def done(self) -> bool:
        """The budget is spent, or a stop was asked (SIGINT, SIGTERM: :mod:`pipeline.runs.stop`)."""
        return self.budget_fraction() >= 1.0 or stop.asked()

    def learning_rate(self) -> float:
        """Cosine decay from ``optim.lr`` to ``optim.lr * optim.lr_final`` over the budget."""
        o = self.config.optim
        cosine = 0.5 * (1.0 + math.cos(math.pi * self.budget_fraction()))
        return o.lr * (o.lr_final + (1.0 - o.lr_final) * cosine)

    def apply_learning_rate(self, optimiser) -> float:
        lr = self.learning_rate()
        for group in optimiser.param_groups:
            group["lr"] = lr
        return lr

    # -- the session ----------------------------------------------------------------------------
    @contextlib.contextmanager
    def session(self, nodes, policy, network, optimiser, *, state, columns, train_keys=()):
        """Run the loop inside: evaluation process, logger and progress around it; at the end
        (budget, Ctrl-C or a failure) the final evaluation, node shutdown and checkpoint.

        ``policy``: the nodes' policy module (its ``state_dict()`` is what the evaluation
        loads); ``network``/``optimiser``: what the checkpoint holds; ``state()``: the loop's
        own checkpoint state (plain data: ``loop_state``); ``columns()``: the family's metrics
        columns; ``train_keys``: the training scalars every row reports (their means since the
        last).
        """
        from pipeline.eval.process import Evaluator

        self._session = {"nodes": nodes, "policy": policy, "network": network,
                         "optimiser": optimiser, "state": state, "columns": columns,
                         "train_keys": tuple(train_keys)}
        self._spec = evaluation_spec(self.config)
        self._evaluator = None if self.config.deterministic else Evaluator(
            self._spec, nice=self.config.eval.nice)
        self._progress = Progress(self, enabled=self.config.log.progress)
        self._session_start = self._last_eval = time.monotonic()
        self._last_eval_updates = self.counters["learner_updates"]
        self.last_row: dict = {}
        self._logged_at = self.counters["learner_updates"]
        self._start_logger()
        with stop.deferring():  # a signal from here on asks the loop to stop
            finished = False
            try:
                nodes.start()
                yield self
                finished = True
            finally:
                self._end(finished)

    def _end(self, finished: bool) -> None:
        """The session's end, each step even if one before it failed: the final evaluation
        (not after a stop asked), the nodes, the evaluation process, the checkpoint, the logger."""
        self._progress.close()
        try:
            if finished and not stop.asked():
                self._final_evaluation()
        finally:
            self._session["nodes"].shutdown()
            self._release_gpus()
            if self._evaluator is not None:
                self._evaluator.close()
            try:
                if finished:
                    self._checkpoint_or_stop()
                else:  # the exception on its way out says why
                    self.checkpoint()
            finally:
                self._close_logger()

    def _release_gpus(self) -> None:
        if self._gpus is not None:
            self._gpus.release()  # and leaves the Ray it started, which the nodes joined

    def step(self, train: dict | None = None) -> None:
        """Once per loop iteration: log, collect finished evaluations, start a due one."""
        if train:
            self._row_means.add(train)
            self._log_means.add(train)
            if self.counters["learner_updates"] - self._logged_at >= self.config.log.every_updates:
                self._logged_at = self.counters["learner_updates"]
                self._log_train()
        for tag, metrics in self._evaluator.poll() if self._evaluator is not None else ():
            self._write_row(tag, metrics)
        if self._evaluation_due():
            self._submit_evaluation()
        self._progress.update(self._session["nodes"], self.last_row)

    def pushed(self) -> None:
        self.counters["weight_pushes"] += 1

    # -- evaluation -----------------------------------------------------------------------------
    def _evaluation_due(self) -> bool:
        """Every ``eval.every_updates`` learner updates when set (always in the reproducible
        mode, where 0 means the final evaluation only), else every ``eval.every_minutes``."""
        e = self.config.eval
        if e.every_updates or self.config.deterministic:
            done = self.counters["learner_updates"] - self._last_eval_updates
            return bool(e.every_updates) and done >= e.every_updates
        return time.monotonic() - self._last_eval >= 60 * e.every_minutes

    def _next_evaluation(self) -> tuple[dict, object]:
        """The tag (counters and family columns of this moment) and video path of the next
        evaluation; counts it and checkpoints the weights it evaluates."""
        index = self.counters["evaluations"]
        video = self.run.path / "videos" / f"eval-{index:03d}.mp4" if self.config.eval.video else None
        tag = {"evaluation": index, "learner_updates": self.counters["learner_updates"],
               "weight_pushes": self.counters["weight_pushes"],
               "wall_seconds": round(self.elapsed(), 1), **self._session["columns"]()}
        self.counters["evaluations"] = index + 1
        self._last_eval = self._submitted = time.monotonic()
        self._last_eval_updates = self.counters["learner_updates"]
        self._checkpoint_or_stop()  # policy.pt now holds the weights this evaluation scores
        if self.config.eval.keep_weights:
            self.run.keep_policy(index)
        return tag, video

    def _submit_evaluation(self) -> bool:
        """Start an evaluation in the evaluation process; False (skipped, not queued) while
        the previous one is still running. The reproducible mode evaluates in line."""
        if self._evaluator is None:
            self._evaluate_here()
            return True
        if self._evaluator.busy:
            return False
        weights = self._session["policy"].state_dict()
        tag, video = self._next_evaluation()
        return self._evaluator.submit(weights, tag, video)

    def _evaluate_here(self) -> None:
        from pipeline.eval.session import evaluate_policy

        weights = self._session["policy"].state_dict()
        tag, video = self._next_evaluation()
        self._write_row(tag, evaluate_policy(self._spec, weights, video_path=video))

    def _final_evaluation(self) -> None:
        """After the budget: the in-flight evaluation, then the final one in this process
        (nothing is left to train, so nothing waits for it)."""
        if self._evaluator is not None and self._evaluator.busy:
            self._write_row(*self._evaluator.wait())
        self._evaluate_here()

    def _write_row(self, tag: dict, metrics: dict) -> None:
        c = self.counters
        if metrics.get("success", 0.0) >= 0.5:
            for key in ("frames", "learner_updates"):
                name = f"{key.split('_')[-1]}_to_50pct"
                if math.isnan(c[name]) and key in tag:
                    c[name] = float(tag[key])
        row = {**tag, "eval_seconds": round(time.monotonic() - self._submitted, 1),
               "eval_lag_updates": c["learner_updates"] - tag["learner_updates"],
               "frames_to_50pct": c["frames_to_50pct"],
               "updates_to_50pct": c["updates_to_50pct"], "nonfinite_skips": c["nonfinite_skips"],
               **self._row_means.take(self._session["train_keys"]),
               **{k: float(v) for k, v in metrics.items()}}
        if self.config.family == "imitation":
            row.pop("frames_to_50pct")
        if self.config.deterministic:  # the clock differs between two runs of one seed
            for key in CLOCK_COLUMNS:
                row.pop(key, None)
        write_metrics_row(self.run.metrics_csv, row)
        self._log_row(row)
        figures.draw_family_figures(self.run.path, self.config.family)
        self.last_row = row

    # -- logging --------------------------------------------------------------------------------
    def _start_logger(self) -> None:
        from pipeline.reporting import loggers

        self._logger = loggers.make_logger(self.config.log.logger, self.run.path / "logs")
        loggers.log_hparams(self._logger, self.config.to_dict())

    def _close_logger(self) -> None:
        """Its files closed: a write that failed (a full disk) is not retried at exit."""
        from pipeline.reporting import loggers

        loggers.close_logger(self._logger)

    def _log_train(self) -> None:
        from pipeline.reporting import loggers

        scalars = self._log_means.take(prefix="")
        scalars["lr"] = self.learning_rate()
        scalars["updates_per_second"] = self.counters["learner_updates"] / max(self.elapsed(), 1e-6)
        stats = self._session["nodes"].stats()  # not columns(): those are per metrics row
        scalars.update(dataset_size=stats["dataset_size"], frames=self.counters["frames"],
                       agent_runs=self.counters["agent_runs"],
                       weight_pushes=self.counters["weight_pushes"])
        loggers.log_scalars(self._logger, "train", scalars, self.counters["learner_updates"])

    def _log_row(self, row: dict) -> None:
        from pipeline.reporting import loggers

        step = int(row.get("learner_updates", 0))
        loggers.log_scalars(self._logger, "eval", row, step)
        video = self.run.path / "videos" / f"eval-{int(row['evaluation']):03d}.mp4"
        if self.config.eval.video and video.exists():
            loggers.log_video(self._logger, "eval/video", video, step)


#: Columns of a metrics row read off the clock (left out by the reproducible mode).
CLOCK_COLUMNS = ("wall_seconds", "eval_seconds", "frames_per_second")
