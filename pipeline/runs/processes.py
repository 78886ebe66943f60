"""Jobs each in a process of its own, a few at a time: the evaluations of a robustness table
or of a study's curve use both cores once training is done."""

from __future__ import annotations

import queue
import traceback

from collectors.start import mp_context
from pipeline.runs import stop


def _job(fn, index: int, job, results) -> None:
    try:
        results.put((index, fn(job), None))
    except Exception:  # noqa: BLE001 - the parent re-raises it with the child's traceback
        results.put((index, None, traceback.format_exc()))


def in_processes(fn, jobs: list, workers: int) -> list:
    """``[fn(job) for job in jobs]``, at most ``workers`` at a time, each job in a process of
    its own. A Ctrl-C or SIGTERM (looked at between two results) or a job's error terminates
    the processes still running at once."""
    ctx = mp_context()
    results, running, out = ctx.Queue(), {}, [None] * len(jobs)
    pending = list(enumerate(jobs))
    try:
        with stop.deferring():  # a signal is taken here, never inside a process's start
            while pending or running:
                stop.raise_if_asked()
                while pending and len(running) < max(1, workers):
                    index, job = pending.pop(0)
                    process = ctx.Process(target=_job, args=(fn, index, job, results))
                    process.start()
                    running[index] = process
                try:
                    index, value, error = results.get(timeout=0.5)
                except queue.Empty:
                    continue
                if error is not None:
                    raise RuntimeError(f"job {index} ({fn.__name__}) failed:\n{error}")
                out[index] = value
                running.pop(index).join()
    finally:
        for process in running.values():
            process.terminate()
            process.join(2.0)
    return out
