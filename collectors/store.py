"""What keeps the central dataset consistent whatever process dies when, and how it is saved.

The dataset (:mod:`collectors.dataset`) is written by agent-node processes and read by the
learner. Three pieces make a write all-or-nothing:

* :class:`DatasetLock` — ``fcntl.flock`` on ``root/dataset/lock`` plus a thread lock: the
  kernel releases it when its holder dies (``kill -9``, SIGBUS, a node killed after a stall),
  where a ``multiprocessing.Lock`` would stay taken and block the learner in ``sample()``.
* :class:`Ledger` — shared-memory counters: the storage's length and the writer's cursor as
  TorchRL moves them (*live*: :class:`LedgerStorage` and :class:`LedgerWriter` keep them there,
  not in ``multiprocessing.Value`` objects, whose own locks a dying process could keep), the
  values the last completed write *committed* (with the filter counters and the runs
  finished per node), and the pid of a write in flight. Whoever takes the lock next and finds
  that pid rolls the live values back: a half-written run is never counted.
* ``state.json`` — the committed values on disk, rewritten atomically after every completed
  write (and before a write that overwrites the oldest rows of a full dataset), so a ``kill -9``
  of everything keeps every run a node finished. Nothing in it, or anywhere under the run
  directory, is unpickled: the columns are raw memmap files opened with tensordict's memmap
  loading (``allow_pickle=False``).

The committed rows are the ``length`` rows that end at the cursor (a window on the ring): a
write that dies after overwriting the oldest rows leaves them out of the window, and
:class:`LedgerStorage` samples inside it.
"""

from __future__ import annotations

import fcntl
import json
import os
import threading
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import LazyMemmapStorage
from torchrl.data.replay_buffers.writers import RoundRobinWriter

from collectors._worker import write_json

STATE_FILE = "state.json"
STATE_FORMAT = "mindagger-dataset/1"
LENGTH, CURSOR, WRITES = 0, 1, 2


class DatasetStateError(ValueError):
    """A dataset's state file or columns are missing or damaged; the message names the file."""


class DatasetLock:
    """An exclusive, reentrant lock on a file that the kernel releases when its holder dies.

    Pickles as its path: each process (and a forked child) opens the file for itself, so the
    holders exclude each other; threads of one process take the thread lock first.
    """

    def __init__(self, path: str | Path):
        self.path = str(path)
        self._open_here()

    def _open_here(self) -> None:
        self._thread, self._fd, self._depth, self._pid = threading.RLock(), None, 0, os.getpid()

    def __getstate__(self) -> dict:
        return {"path": self.path}

    def __setstate__(self, state: dict) -> None:
        self.path = state["path"]
        self._open_here()

    @property
    def depth(self) -> int:
        """How many times this process holds the lock now (0: not at all)."""
        return self._depth if self._pid == os.getpid() else 0

    def __enter__(self) -> DatasetLock:
        if self._pid != os.getpid():  # a forked copy: the file description is the parent's
            self._open_here()
        self._thread.acquire()
        try:
            if self._depth == 0:
                if self._fd is None:
                    self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
                fcntl.flock(self._fd, fcntl.LOCK_EX)
        except BaseException:
            self._thread.release()
            raise
        self._depth += 1
        return self

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth == 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        self._thread.release()

    def acquire(self) -> bool:
        """As ``threading.Lock.acquire`` (blocking)."""
        self.__enter__()
        return True

    def release(self) -> None:
        self.__exit__()


class Ledger:
    """The dataset's shared-memory counters (module docstring); ``slots``: per-node counters.

    ``committed`` holds two rows ``[length, cursor, writes, seen[slots], kept[slots],
    runs[slots]]`` and ``current`` says which one is valid: a commit fills the other row, then
    flips ``current`` (one element), so a process killed mid-commit leaves the old row whole.
    """

    def __init__(self, slots: int):
        self.slots = int(slots)
        self.live = torch.zeros(3, dtype=torch.int64).share_memory_()
        self.committed = torch.zeros(2, 3 + 3 * self.slots, dtype=torch.int64).share_memory_()
        self.current = torch.zeros(1, dtype=torch.int64).share_memory_()
        self.writer = torch.zeros(1, dtype=torch.int64).share_memory_()

    @property
    def row(self) -> torch.Tensor:
        """The valid committed row (a view)."""
        return self.committed[int(self.current[0])]

    @property
    def length(self) -> int:
        return int(self.row[LENGTH])

    @property
    def runs(self) -> torch.Tensor:
        """Runs finished per node whose states are committed (a copy)."""
        return self.row[3 + 2 * self.slots:].clone()

    def _put(self, row: torch.Tensor) -> None:
        spare = 1 - int(self.current[0])
        self.committed[spare] = row
        self.current[0] = spare

    def commit(self, write_filter, runs: torch.Tensor | None = None) -> None:
        """Commit the live length/cursor, the filter's counters and ``runs`` more finished runs."""
        row = self.row.clone()
        row[:3] = self.live
        s = self.slots
        if write_filter is not None:
            row[3:3 + s], row[3 + s:3 + 2 * s] = write_filter.seen, write_filter.kept
        if runs is not None:
            row[3 + 2 * s:] += runs
        self._put(row)

    def drop_oldest(self, rows: int) -> None:
        """Commit that the ``rows`` oldest committed rows are gone (about to be overwritten)."""
        row = self.row.clone()
        row[LENGTH] -= min(int(rows), int(row[LENGTH]))
        self._put(row)

    def rollback(self, write_filter) -> None:
        """Undo a write that did not finish: live values and filter counters as committed."""
        row, s = self.row, self.slots
        self.live.copy_(row[:3])
        if write_filter is not None:
            write_filter.seen.copy_(row[3:3 + s])
            write_filter.kept.copy_(row[3 + s:3 + 2 * s])
        self.writer.zero_()

    def to_json(self, capacity: int) -> dict:
        row, s = self.row.tolist(), self.slots
        return {"format": STATE_FORMAT, "capacity": int(capacity), "length": row[LENGTH],
                "cursor": row[CURSOR], "writes": row[WRITES], "states_seen": row[3:3 + s],
                "states_kept": row[3 + s:3 + 2 * s], "runs": row[3 + 2 * s:]}

    def load(self, state: dict, write_filter) -> None:
        """Set the committed and live values from a :func:`read_state` dict."""
        row = torch.zeros(3 + 3 * self.slots, dtype=torch.int64)
        row[:3] = torch.tensor([state["length"], state["cursor"], state["writes"]])
        for i, key in enumerate(("states_seen", "states_kept", "runs")):
            values = torch.as_tensor(state[key], dtype=torch.int64)[:self.slots]
            row[3 + i * self.slots:3 + i * self.slots + values.numel()] = values
        self.committed[:] = row
        self.rollback(write_filter)

    def first(self, capacity: int) -> int:
        """Ring position of the oldest row."""
        return (int(self.live[CURSOR]) - int(self.live[LENGTH])) % capacity

    def wrapped(self, capacity: int) -> bool:
        """Whether the rows are not ``[0, length)`` though the ring is not full (after a cut
        write that had overwritten the oldest rows): TorchRL's slicing would miss them."""
        return int(self.live[LENGTH]) < capacity and self.first(capacity) != 0

    def window(self, index: torch.Tensor, capacity: int) -> torch.Tensor:
        """Ring positions of the rows at offsets ``0 <= index < length``, oldest first."""
        return (index + self.first(capacity)) % capacity


class LedgerStorage(LazyMemmapStorage):
    """``LazyMemmapStorage`` whose length lives in a :class:`Ledger` and whose random indices
    fall in the committed window. Args: the ledger, then those of ``LazyMemmapStorage``."""

    def __init__(self, ledger: Ledger, max_size: int, **kwargs):
        self.ledger = ledger
        self._len_value = None  # TorchRL's pickling drops this slot; the ledger holds the length
        super().__init__(max_size, **kwargs)

    @property
    def _len(self) -> int:
        return int(self.ledger.live[LENGTH])

    @_len.setter
    def _len(self, value: int) -> None:
        self.ledger.live[LENGTH] = int(value)

    def _rand_given_ndim(self, batch_size):
        index = super()._rand_given_ndim(batch_size)  # uniform over [0, length)
        return self.ledger.window(index, self.max_size) if self.ledger.wrapped(self.max_size) \
            else index

    def get(self, index):
        if self.initialized and self.ledger.wrapped(self.max_size):  # positions on the ring
            return self._storage[index]
        return super().get(index)


class LedgerWriter(RoundRobinWriter):
    """``RoundRobinWriter`` whose cursor and write count live in a :class:`Ledger`."""

    def __init__(self, ledger: Ledger):
        self.ledger = ledger
        self._cursor_value = self._write_count_value = None  # dropped by TorchRL's pickling
        super().__init__()

    @property
    def _cursor(self) -> int:
        return int(self.ledger.live[CURSOR])

    @_cursor.setter
    def _cursor(self, value: int) -> None:
        self.ledger.live[CURSOR] = int(value)

    @property
    def _write_count(self) -> int:
        return int(self.ledger.live[WRITES])

    @_write_count.setter
    def _write_count(self, value: int) -> None:
        self.ledger.live[WRITES] = int(value)


# -- files -------------------------------------------------------------------------------------
def write_state(path: Path, payload: dict) -> None:
    """Write JSON atomically (temp file, rename); an ``OSError`` names the file and the fix."""
    try:
        write_json(path, payload)
    except OSError as err:
        raise OSError(err.errno, f"cannot write {path} ({err.strerror}): the disk may be full; "
                      "free space, then resume the run with RUN=<run dir>") from None


def read_state(directory: Path, capacity: int) -> dict | None:
    """The committed state saved in ``directory`` (``None`` when there is none); a damaged one
    raises :class:`DatasetStateError`. Datasets saved by TorchRL's ``dumps`` (before this
    format) are read from its JSON files only."""
    path = directory / STATE_FILE
    if not path.exists():
        return _legacy_state(directory)
    try:
        state = json.loads(path.read_text())
        fields = [state[k] for k in ("capacity", "length", "cursor", "writes")]
        lists = [state[k] for k in ("states_seen", "states_kept", "runs")]
        ok = (state.get("format") == STATE_FORMAT and all(type(v) is int for v in fields)
              and all(isinstance(v, list) and all(type(x) is int for x in v) for v in lists))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        ok = False
    if ok and state["capacity"] != capacity:
        raise ValueError(f"The dataset in {directory} has capacity {state['capacity']}, not "
                         f"{capacity}; reopen it with that capacity.")
    if not ok or not (0 <= state["length"] <= capacity and 0 <= state["cursor"] < capacity):
        raise DatasetStateError(f"{path} is damaged (not a {STATE_FORMAT} state with length and "
                                "cursor within the capacity); restore it from a copy or start "
                                "a new run")
    return state


def _legacy_state(directory: Path) -> dict | None:
    try:
        storage = json.loads((directory / "storage" / "storage_metadata.json").read_text())
        writer = json.loads((directory / "writer" / "metadata.json").read_text())
        length, cursor = int(storage["len"]), int(writer["cursor"])
        writes = int(writer.get("write_count") or length)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return {"length": length, "cursor": cursor, "writes": writes, "states_seen": [],
            "states_kept": [], "runs": []}  # the filter counters were pickled: they restart


def open_columns(directory: Path) -> TensorDict:
    """The memmap columns under ``directory`` (shapes ``(capacity, ...)``), read as raw files.

    Raises :class:`DatasetStateError` naming a column file that is missing or shorter than its
    shape (opening it would silently zero-fill it).
    """
    _check_column_files(directory)
    try:
        return TensorDict.load_memmap(directory, allow_pickle=False)
    except Exception as err:  # a damaged meta.json or a column that is not plain tensor data
        raise DatasetStateError(f"{directory} does not hold readable dataset columns "
                                f"({type(err).__name__}: {err}); start a new run") from None


def _check_column_files(directory: Path) -> None:
    try:
        meta = json.loads((directory / "meta.json").read_text())
    except (OSError, ValueError) as err:
        raise DatasetStateError(f"{directory / 'meta.json'} is missing or damaged "
                                f"({type(err).__name__}); start a new run") from None
    for key, entry in meta.items():
        if not isinstance(entry, dict):
            continue
        if "type" in entry:
            _check_column_files(directory / key)
            continue
        if "dtype" not in entry or "shape" not in entry:
            continue
        file = directory / f"{key}.memmap"
        dtype = getattr(torch, str(entry["dtype"]).replace("torch.", ""), None)
        if not isinstance(dtype, torch.dtype):
            raise DatasetStateError(f"{directory / 'meta.json'} names an unknown dtype "
                                    f"{entry['dtype']!r}; start a new run")
        need = torch.Size(entry["shape"]).numel() * torch.empty((), dtype=dtype).element_size()
        have = file.stat().st_size if file.exists() else -1
        if have < need:
            raise DatasetStateError(f"{file} is {'missing' if have < 0 else 'truncated'} "
                                    f"({max(have, 0)} of {need} bytes; was the disk full?); "
                                    "start a new run")
