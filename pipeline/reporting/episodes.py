"""Training episodes of the reinforcement-learning nodes: ``episodes.csv`` and its summaries."""

from __future__ import annotations

import math

import numpy as np

from pipeline.runs.files import read_metrics, write_metrics_row


class EpisodeLog:
    """Training episodes from worker batches: returns, lengths, success; ``episodes.csv``.

    Sums rewards per worker across its batches; every finished episode appends a row
    (``frames`` collected so far, ``node``, ``return``, ``length``, ``success``). ``window()``
    summarises the episodes since its last call; ``curve_std()`` is the standard deviation
    of the whole episode-reward curve (seed 003 Table 2).
    """

    def __init__(self, path):
        self.path = path
        self.returns: list[float] = []
        self._window: list[tuple[float, int, bool]] = []
        self._partial: dict[int, list[float]] = {}
        if path.exists():  # a resumed run: the curve so far is on disk
            self.returns = [float(r) for r in read_metrics(path).get("return", [])]

    def add(self, batch, frames_before: int) -> None:
        node = int(batch.get("node_id")[0])
        reward = batch.get(("next", "reward")).reshape(-1).tolist()
        done = batch.get(("next", "done")).reshape(-1).tolist()
        success = batch.get(("next", "success")).reshape(-1).tolist()
        total, length = self._partial.get(node, [0.0, 0])
        for t, (r, d, s) in enumerate(zip(reward, done, success)):
            total, length = total + r, length + 1
            if d:
                self._finish(frames_before + t + 1, node, total, length, bool(s))
                total, length = 0.0, 0
        self._partial[node] = [total, length]

    def _finish(self, frames, node, total, length, success) -> None:
        self.returns.append(total)
        self._window.append((total, length, success))
        write_metrics_row(self.path, {"frames": frames, "node": node, "return": total,
                                              "length": length, "success": int(success)})

    def window(self) -> dict:
        """Mean return, success and length of the episodes finished since the last call."""
        rows, self._window = self._window, []
        mean = (lambda i: float(np.mean([r[i] for r in rows]))) if rows else (lambda i: math.nan)
        return {"train_episodes_window": len(rows), "train_return": mean(0),
                "train_success": mean(2), "train_episode_length": mean(1)}

    def curve_std(self) -> float:
        return float(np.std(self.returns)) if self.returns else math.nan

    def reset_partials(self) -> None:
        """Workers restart their episodes on resume: drop the unfinished sums."""
        self._partial = {}
