"""A tqdm progress bar for training: agent runs, frames/s, dataset size, updates, last success."""

from __future__ import annotations

import time

from tqdm import tqdm


class Progress:
    """Shows the trainer's state; refreshed at most twice a second."""

    def __init__(self, harness, enabled: bool = True):
        self.trainer, self.enabled = harness, enabled
        total = harness.config.budget.minutes * 60 or None
        self.bar = tqdm(total=total, unit="s", desc=harness.config.algo, disable=not enabled,
                        bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}")
        self._last, self._shown = 0.0, 0.0
        self._frames0, self._t0 = None, time.monotonic()

    def update(self, nodes, last_eval: dict) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < 0.5:
            return
        self._last = now
        stats = nodes.stats()
        frames = sum(stats["states_seen"] or [0])
        if self._frames0 is None:
            self._frames0 = frames
        fps = (frames - self._frames0) / max(now - self._t0, 1e-6)
        success = last_eval.get("success")
        self.bar.set_postfix_str(
            f"runs={sum(stats['runs'])} fps={fps:.0f} dataset={stats['dataset_size']} "
            f"updates={self.trainer.counters['learner_updates']} "
            f"success={'-' if success is None else f'{success:.2f}'}", refresh=False)
        elapsed = self.trainer.elapsed()
        self.bar.update(max(0.0, elapsed - self._shown))
        self._shown = elapsed

    def close(self) -> None:
        self.bar.close()
