"""What the agent nodes' watchdog (:class:`collectors.nodes.AgentNodes`) tells about a node that
failed: a Python error, a death (by signal: SIGBUS from a memmap write on a full disk, SIGKILL),
or a hang.

* :class:`AgentNodeError` — the one error the learner gets: node id, status (layout, seed,
  episode), reason, worker traceback.
* :class:`Heartbeat` — per-node progress counters in a memory-mapped file every process
  shares, bumped by the node's env stamp at each env step and reset
  (:class:`collectors._worker.NodeStamp`: one tensor add in memory, no write call). The
  watchdog remembers when each counter last moved; a node that owes steps and has not moved
  for ``stall_seconds`` (a GL deadlock, SIGSTOP) is stalled.
* :func:`death_reason` — the words for a node whose process ended without a traceback.
"""

from __future__ import annotations

import shutil
import signal
import time
from pathlib import Path

from collectors._worker import MOVED_NS, RESETS, RUN_STEP, STEPS, heartbeat_counts

#: A node's first step may come this late (spawn, imports, GL set-up on a busy machine) even
#: when ``stall_seconds`` is smaller.
FIRST_STEP_GRACE = 60.0
#: Below this much free space, a node's death is reported with "the disk may be full".
LOW_DISK_BYTES = 64 * 2 ** 20


class AgentNodeError(RuntimeError):
    """An agent node failed. ``node``, ``status`` (layout/seed) and ``worker_traceback``."""

    def __init__(self, node: int, reason: str, status: dict | None, worker_traceback: str = ""):
        self.node, self.status, self.worker_traceback = node, status or {}, worker_traceback
        where = ("on an unknown layout (it failed before its first reset)" if not status else
                 f"on layout {status.get('layout_id')} (env seed {status.get('seed')}, "
                 f"episode {status.get('episode')} of this worker)")
        text = f"Agent node {node} {reason} {where}."
        if worker_traceback:
            text += f"\n\nWorker traceback:\n{worker_traceback}"
        super().__init__(text)


class Heartbeat:
    """Progress counters of ``num_nodes`` nodes (module docstring).

    Args:
        path: the counters' file (made anew; the nodes' env stamps get its path).
        num_nodes: node rows.
        stall_seconds: seconds without progress, while a node owes steps, that make it stalled.
    """

    def __init__(self, path: str | Path, num_nodes: int, stall_seconds: float = 60.0):
        if not stall_seconds > 0:
            raise ValueError(f"stall_seconds must be positive, got {stall_seconds}")
        self.path, self.stall_seconds = str(path), float(stall_seconds)
        self.counts = heartbeat_counts(self.path, num_nodes)
        now = time.monotonic()
        self._seen = [-1] * int(num_nodes)
        self._since = [now] * int(num_nodes)

    def steps(self, node: int) -> int:
        """Env steps node ``node`` has taken in all."""
        return int(self.counts[node, STEPS])

    def run_step(self, node: int) -> int:
        """Steps into the node's current run."""
        return int(self.counts[node, RUN_STEP])

    def stalled_since(self, node: int, owes: bool, now: float | None = None) -> float | None:
        """When node ``node`` last made progress, if it has been stalled since; else ``None``.

        ``owes``: the node is expected to step now (a node waiting for the learner is not:
        its clock restarts).
        """
        now = time.monotonic() if now is None else now
        progress = int(self.counts[node, STEPS] + self.counts[node, RESETS])
        if progress != self._seen[node] or not owes:
            self._seen[node], self._since[node] = progress, now
            return None
        limit = self.stall_seconds if progress else max(self.stall_seconds, FIRST_STEP_GRACE)
        return self._since[node] if now - self._since[node] > limit else None

    def longest_stalled(self, owes, now: float | None = None) -> int | None:
        """The stalled node (``owes(node)``: see :meth:`stalled_since`) whose last move came
        first, or ``None``. Nodes blocked behind a hung one (on the lock it holds) stall too,
        and the watchdog may first see them all still at one poll; the time each node stamped
        at its last move, not the poll that saw it, tells which stopped first."""
        now = time.monotonic() if now is None else now
        stalled = [node for node in range(len(self._seen))
                   if self.stalled_since(node, owes(node), now) is not None]
        return min(stalled, key=lambda node: (int(self.counts[node, MOVED_NS]), node),
                   default=None)

    def reason(self, node: int) -> str:
        return (f"made no progress for {self.stall_seconds:g} s (hung after step "
                f"{self.run_step(node)} of its run, {self.steps(node)} env steps in all; it was "
                "killed)")


def death_reason(exitcode: int | None, directory: str | Path | None) -> str:
    """Why a node's process ended without a Python traceback, in words, with the fix where
    one is known (``directory``: the dataset or run directory it wrote)."""
    code = exitcode if exitcode is not None else 0
    if code == -signal.SIGBUS:
        return (f"was killed by SIGBUS writing a memory-mapped file (the disk holding "
                f"{directory} may be full: free space, then resume the run with RUN=<run dir>)")
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        reason = f"was killed by {name} (exit code {code}, no Python traceback)"
    else:
        reason = (f"died with exit code {code} (no Python traceback: killed by a signal or "
                  "os._exit)")
    return reason + _disk_hint(directory)


def _disk_hint(directory) -> str:
    if directory is None:
        return ""
    try:
        free = shutil.disk_usage(directory).free
    except OSError:
        return ""
    if free >= LOW_DISK_BYTES:
        return ""
    return (f"; only {free // 2 ** 20} MiB are free on the disk holding {directory}: the disk "
            "may be full: free space, then resume the run with RUN=<run dir>")
