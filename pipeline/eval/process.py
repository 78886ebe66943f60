"""Held-out evaluation in its own process: :class:`Evaluator` runs
:class:`pipeline.eval.session.EvalSession` in a spawned, low-priority process off the learner's
path, one evaluation at a time, on snapshots of the learner's weights.
"""

from __future__ import annotations

import io
import math
import os
import pickle
import queue
import signal
import time
import traceback
from collections.abc import Mapping

import torch

from collectors._worker import die_with_parent
from collectors.start import child_environment, mp_context
from pipeline.eval.session import EvalSession, EvalSpec
from pipeline.eval.weights import snapshot_weights


class EvaluationError(RuntimeError):
    """An evaluation failed in the :class:`Evaluator`'s process: ``tag`` (the submission's),
    ``child_traceback`` (empty if the process died without one)."""

    def __init__(self, message: str, tag: dict | None = None, child_traceback: str = ""):
        super().__init__(message + (f"\n--- evaluator process traceback ---\n{child_traceback}"
                                    if child_traceback else ""))
        self.tag, self.child_traceback = tag, child_traceback


def _child_main(spec: EvalSpec, jobs, results, parent: int, nice: int, threads: int) -> None:
    """The evaluator process: build the env once, then evaluate each job until ``None``."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle
    torch.set_num_threads(threads)
    if nice:
        os.nice(nice)
    try:
        session = EvalSession(spec)
    except Exception:
        results.put(("error", None, traceback.format_exc()))
        return
    while (job := jobs.get()) is not None:
        job_id, payload, video_path = job
        try:
            weights = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
            results.put(("result", job_id, session.run(weights, video_path)))
        except Exception:
            results.put(("error", job_id, traceback.format_exc()))


class Evaluator:
    """Evaluations of ``spec`` in one spawned process at lower CPU priority, one at a time.

    ``submit(weights, tag)`` snapshots the weights and returns at once (False, sending
    nothing, while an evaluation is in flight: skip that one); ``poll()`` returns the
    finished ``(tag, metrics)`` pairs, ``wait()`` blocks for the in-flight one. A failure in
    the process (while building or evaluating), or its death, is raised by ``poll``/``wait``
    as :class:`EvaluationError`; a dead process is started again by the next ``submit``.
    The process dies with this one (``die_with_parent``), uses ``threads`` torch
    threads and ``os.nice(nice)``. Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, spec: EvalSpec, nice: int = 10, threads: int = 1):
        if not isinstance(spec, EvalSpec):
            raise TypeError(f"spec must be an EvalSpec, got {type(spec).__name__}")
        if int(nice) < 0:
            raise ValueError(f"nice={nice} must be >= 0 (an unprivileged process cannot raise "
                             "its priority)")
        self.spec, self.nice, self.threads = spec, int(nice), max(1, int(threads))
        self._process = self._jobs = self._results = None
        self._in_flight: tuple[int, dict] | None = None
        self._done: list[tuple[dict, dict]] = []
        self._errors: list[EvaluationError] = []
        self._job_id = 0

    def start(self) -> "Evaluator":
        """Start the process (it builds the env at once); a no-op while it runs."""
        if self._process is not None and self._process.is_alive():
            return self
        self._discard_process()
        try:
            pickle.dumps(self.spec)
        except Exception as err:
            raise TypeError(f"the EvalSpec cannot be pickled for the evaluator process ({err}); "
                            "make env_factory and policy_factory importable top-level classes "
                            "or functions (or functools.partial of them)") from err
        ctx = mp_context()
        self._jobs, self._results = ctx.Queue(), ctx.Queue()
        self._process = ctx.Process(
            target=_child_main, name="mindagger-evaluator", daemon=True,
            args=(self.spec, self._jobs, self._results, os.getpid(), self.nice, self.threads))
        with child_environment(self.threads):
            self._process.start()
        return self

    @property
    def pid(self) -> int | None:
        """The evaluator process id (None before :meth:`start`)."""
        return getattr(self._process, "pid", None)

    def _discard_process(self) -> None:
        if self._jobs is not None:
            self._jobs.cancel_join_thread()
            self._jobs.close()
        if self._results is not None:
            self._results.close()
        self._process = self._jobs = self._results = None

    def submit(self, weights, tag: dict, video_path=None) -> bool:
        """Send a snapshot of ``weights`` for evaluation under ``tag``; returns at once.

        False (nothing sent) while an evaluation is in flight."""
        if not isinstance(tag, Mapping):
            raise TypeError(f"tag must be a dict (e.g. {{'frames': 1000}}), got "
                            f"{type(tag).__name__}")
        self._drain()
        if self._in_flight is not None:
            return False
        payload = snapshot_weights(weights)
        self.start()
        self._job_id += 1
        self._jobs.put((self._job_id, payload, None if video_path is None else str(video_path)))
        self._in_flight = (self._job_id, dict(tag))
        return True

    @property
    def busy(self) -> bool:
        """True while a submitted evaluation has not finished (or failed)."""
        self._drain()
        return self._in_flight is not None

    def poll(self) -> list[tuple[dict, dict]]:
        """Finished ``(tag, metrics)`` pairs, without blocking; raises a failure."""
        self._drain()
        if self._errors:
            raise self._errors.pop(0)
        done, self._done = self._done, []
        return done

    def wait(self, timeout: float | None = None) -> tuple[dict, dict]:
        """Block until the in-flight evaluation finishes: its ``(tag, metrics)``.

        Raises :class:`EvaluationError` on a failure, ``TimeoutError`` after ``timeout``
        seconds, ``RuntimeError`` when nothing was submitted."""
        deadline = None if timeout is None else time.monotonic() + float(timeout)
        while True:
            self._drain()
            if self._errors:
                raise self._errors.pop(0)
            if self._done:
                return self._done.pop(0)
            if self._in_flight is None:
                raise RuntimeError("no evaluation in flight: submit() one before wait()")
            left = math.inf if deadline is None else deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"the evaluation {self._in_flight[1]} did not finish within "
                                   f"{timeout} s (it goes on; poll() or wait() again)")
            self._receive(min(0.25, left))

    def _receive(self, timeout: float) -> bool:
        try:
            self._handle(self._results.get(timeout=timeout))
            return True
        except queue.Empty:
            return False

    def _drain(self) -> None:
        if self._process is None:
            return
        while self._receive(0.0):
            pass
        if self._in_flight is not None and not self._process.is_alive():
            if not self._receive(0.2) and self._in_flight is not None:
                tag = self._in_flight[1]
                self._in_flight = None
                self._errors.append(EvaluationError(
                    f"the evaluator process (pid {self._process.pid}) died with exit code "
                    f"{self._process.exitcode} without reporting, during the evaluation {tag} "
                    "(killed? out of memory?); the next submit() starts a new one", tag))

    def _handle(self, message: tuple) -> None:
        kind, job, payload = message
        tag = None
        if self._in_flight is not None and job in (None, self._in_flight[0]):
            tag, self._in_flight = self._in_flight[1], None
        if kind == "result":
            self._done.append((tag, payload))
        else:
            stage = "building the env or policy" if job is None else f"evaluating {tag}"
            self._errors.append(EvaluationError(
                f"the evaluator process failed while {stage}", tag, payload))

    def close(self, timeout: float = 5.0) -> None:
        """Stop the process: ask it to finish (an in-flight evaluation is abandoned), join
        with ``timeout``, then terminate, then kill; returns within about ``timeout + 2`` s."""
        process = self._process
        if process is None:
            return
        if process.is_alive():
            try:
                self._jobs.put(None)
            except (ValueError, OSError):
                pass
            process.join(0.0 if self._in_flight is not None else timeout)
            for stop in (process.terminate, process.kill):
                if process.is_alive():
                    stop()
                    process.join(1.0)
        self._in_flight = None
        self._discard_process()

    def __enter__(self) -> "Evaluator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
