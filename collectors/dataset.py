"""The central MinDagger dataset: a TorchRL ``ReplayBuffer`` on ``LazyMemmapStorage``.

Layout under a run directory ``root``::

    root/dataset/storage/     memory-mapped columns (one file per key), written in place
    root/dataset/state.json   committed length, write cursor, filter counters, finished runs
    root/dataset/lock         the lock file every reader and writer takes (collectors.store)

A stored state (one row) holds only what imitation needs:

============================  ===========  =============================================
key                           dtype/shape  meaning
============================  ===========  =============================================
``"pixels"``                  uint8 H×W×3  the observation the label belongs to
``"expert_action"``           int64 ()     π_t's label
``"depth"`` (``depth=True``)  float32 H×W  metres
``"target"`` (``target=True``) uint8 H×W×3 the target view of the state's episode (seed 001)
``"scene_id"`` (``target=True``) int64 ()  the scene of that episode (picks a siamese head)
``"compass"`` (``compass=True``) float32 2 (cos, sin) of the heading (``net.compass``)
``"node_id"``                 int64 ()     agent node that saw the state
``"episode_id"``              int64 ()     run index on that node
``"layout_id"``               int64 ()     maze layout (-1 when the env has none)
``"policy_version"``          int64 ()     version of the weights that acted (-1 unknown)
``("next","policy_version")`` int64 ()     TorchRL's ``track_policy_version`` stamp
============================  ===========  =============================================

No next observation is stored. ``("next", "policy_version")`` is kept because TorchRL's
multi-process collectors refuse an initialised storage without it when
``track_policy_version=True``. The schema itself — these keys, one zero row of it and the
write-path projection onto it — lives in :mod:`collectors.record`.
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, ReplayBuffer
from torchrl.envs.transforms import Compose

from collectors.filters import FILTERED_ON_NODE, WriteFilter
from collectors.record import (ID_KEYS, LABEL_KEY, OPTIONAL_COLUMNS, VERSION_KEYS,  # noqa: F401
                               ImitationRecord, check_size, example_record, stored_flags)
from collectors.store import (STATE_FILE, DatasetLock, DatasetStateError, Ledger, LedgerStorage,
                              LedgerWriter, open_columns, read_state, write_state)

log = logging.getLogger(__name__)

class ImitationBuffer(ReplayBuffer):
    """A TorchRL ``ReplayBuffer`` on memmap whose writes are all or nothing
    (:mod:`collectors.store`).

    TorchRL 0.14.1's storage raises its length before it copies the rows in, so a learner
    sampling while an agent node writes could draw rows that are not written yet. Here
    ``extend`` and the reads (``sample``, indexing, :func:`save_dataset`) take one
    :class:`~collectors.store.DatasetLock`, shared with the workers' copies of the buffer, which
    the kernel releases when a holder dies. ``extend`` commits the new length, cursor, filter
    counters and finished runs (memory and ``state.json``) once its rows are written; the next
    holder after a writer that died mid-write rolls its rows back. ``len()`` counts committed
    rows only.

    Args:
        directory: the dataset directory (``root/dataset``).
        capacity: rows of the memmap columns.
        slots: per-node counter slots (those of the write filter).
        **kwargs: ``transform``, ``batch_size``, ``generator`` as for ``ReplayBuffer``.
    """

    def __init__(self, directory: str | Path, capacity: int, slots: int, **kwargs):
        self.directory = Path(directory)
        self.ledger = Ledger(slots)
        self.read_write_lock = DatasetLock(self.directory / "lock")
        storage = LedgerStorage(self.ledger, int(capacity), scratch_dir=self.directory / "storage",
                                existsok=True)
        super().__init__(storage=storage, writer=LedgerWriter(self.ledger), shared=True, **kwargs)

    def share(self, shared: bool = True):
        super().share(shared)
        self._write_lock = contextlib.nullcontext()  # read_write_lock guards every access
        return self

    def extend(self, data, **kwargs):
        with self.read_write_lock:
            self._recover()
            self.ledger.writer[0] = os.getpid()  # the write-intent record
            try:
                index = super().extend(data, **kwargs)
            except BaseException:
                self.ledger.rollback(write_filter_of(self))
                raise
            self.ledger.commit(write_filter_of(self), finished_runs(data, self.ledger.slots))
            self.ledger.writer.zero_()
            self.save_state()
            return index

    def _extend(self, data, **kwargs):
        """The rows the write path kept: before they overwrite the oldest committed rows,
        commit that those are gone (a writer that dies mid-write leaves none half-written)."""
        overlap = self.ledger.length + len(data) - self._storage.max_size
        if overlap > 0:
            self.ledger.drop_oldest(overlap)
            self.save_state()
        return super()._extend(data, **kwargs)

    def sample(self, *args, **kwargs):
        with self.read_write_lock:
            self._recover()
            return super().sample(*args, **kwargs)

    def __getitem__(self, index):
        with self.read_write_lock:
            self._recover()
            return super().__getitem__(index)

    def __len__(self) -> int:
        return self.ledger.length

    def column(self, key) -> torch.Tensor:
        """One stored column over the committed rows, oldest first (reads that column only)."""
        with self.read_write_lock:
            self._recover()
            offsets = torch.arange(self.ledger.length)
            positions = self.ledger.window(offsets, self._storage.max_size)
            return self._storage._storage.get(key)[positions]

    def save_state(self) -> None:
        """Write the committed state to ``state.json`` (call with the lock held)."""
        write_state(self.directory / STATE_FILE, self.ledger.to_json(self._storage.max_size))

    def _recover(self) -> None:
        """Roll back the write of a holder that died mid-write (its lock went with it), if
        any; a write of this process in flight (a nested call) is left alone."""
        pid = int(self.ledger.writer[0])
        if pid and self.read_write_lock.depth == 1:
            log.warning("The dataset in %s: a write by process %d did not finish; its rows "
                        "are dropped.", self.directory, pid)
            self.ledger.rollback(write_filter_of(self))
            self.save_state()


def finished_runs(data, slots: int) -> torch.Tensor:
    """Runs ending in ``data`` per node slot: ``("next", "done")`` or a remote node's counts."""
    get = data.get if isinstance(data, TensorDictBase) else (lambda key, default: None)
    counted, done = get((FILTERED_ON_NODE, "runs"), None), get(("next", "done"), None)
    if counted is None and done is None:
        return torch.zeros(slots, dtype=torch.int64)
    rows = data.numel()
    per_row = counted.reshape(-1) if counted is not None else done.reshape(rows, -1).any(-1)
    node = data.get("node_id", torch.zeros(rows)).reshape(-1).to(torch.int64).clamp(0, slots - 1)
    return torch.bincount(node, weights=per_row.double(), minlength=slots).long()


def make_dataset(root: str | Path, image_size: tuple[int, int], *,
                 write_filter: WriteFilter | None = None, capacity: int = 1_000_000,
                 depth: bool = False, target: bool = False, compass: bool = False,
                 batch_size: int | None = None, seed: int | None = None,
                 expected_size: int = 0) -> ImitationBuffer:
    """Create the dataset under ``root/dataset``, or reopen it if one was saved there.

    Args:
        root: the run directory.
        image_size: ``(H, W)`` of the env's pixels.
        write_filter: which states to keep (:mod:`collectors.filters`); ``None`` keeps all.
        capacity: maximum number of states; the memmap files are sized for it up front
            (sparse on disk until written). When full, the oldest states are overwritten.
        depth: also store depth maps.
        target: also store each state's target view and scene id (``world='target'``).
        compass: also store each state's ``"compass"`` (:class:`losses.transforms.Compass`).
        batch_size: default ``sample()`` batch size (``None``: pass it to ``sample(n)``).
        seed: seed of the sampling generator (``None``: the global torch RNG).
        expected_size: states the caller knows were saved (a run's checkpoint): with no saved
            state to reopen, :class:`~collectors.store.DatasetStateError` instead of an empty
            dataset.

    Returns:
        A shared :class:`ImitationBuffer` (a TorchRL ``ReplayBuffer``) whose write path is
        ``Compose(ImitationRecord, filter)``. Reopening restores the committed states, the
        write cursor, the filter counters and the finished runs (:func:`dataset_runs`) from
        ``state.json`` and the memmap columns (plain data: nothing is unpickled); the image
        size and depth flag must match the saved ones. A missing or damaged state raises
        :class:`~collectors.store.DatasetStateError` naming the file.
    """
    directory = Path(root) / "dataset"
    write_filter = write_filter if write_filter is not None else _keep_all()
    record = ImitationRecord(image_size, depth, target, compass)
    transform = Compose(record, write_filter)
    generator = None if seed is None else torch.Generator().manual_seed(int(seed))
    state = read_state(directory, int(capacity))
    buffer = ImitationBuffer(directory, capacity, write_filter.seen.numel(), transform=transform,
                             batch_size=batch_size, generator=generator)
    if state is not None and (state["length"] or (directory / "storage").exists()):
        _reopen(buffer, state, record, capacity)
        return buffer
    if (directory / "storage" / "meta.json").exists() or expected_size:
        raise DatasetStateError(
            f"{directory / STATE_FILE} is missing, but "
            + (f"the run's checkpoint counts {expected_size} states"
               if expected_size else f"{directory / 'storage'} holds a dataset")
            + ": its length and write cursor cannot be recovered; restore the file from a copy "
            "or start a new run")
    directory.mkdir(parents=True, exist_ok=True)
    with buffer.read_write_lock:
        buffer.save_state()  # first: a crash while the columns are made leaves an empty state
        _initialise(buffer, buffer.storage, record.example())
        buffer.save_state()
    return buffer


def _reopen(buffer: ImitationBuffer, state: dict, record: ImitationRecord, capacity) -> None:
    directory = buffer.directory
    columns = _columns(directory)
    _check_schema(directory, columns, record, capacity)
    buffer.storage._storage, buffer.storage.initialized = columns, True
    with buffer.read_write_lock:
        buffer.ledger.load(state, write_filter_of(buffer))
        if not (directory / STATE_FILE).exists():  # a dataset saved by TorchRL's dumps
            log.warning("%s: converted TorchRL's saved state to %s; the filter counters "
                        "restart from 0.", directory, STATE_FILE)
            buffer.save_state()


def save_dataset(buffer: ReplayBuffer) -> Path:
    """Persist the committed length, cursor, filter counters and finished runs of a
    :func:`make_dataset` buffer (``state.json``, plain JSON). Every completed write already
    did; this is cheap (the states themselves are on disk). Returns the dataset directory.
    """
    directory = dataset_dir(buffer)
    with buffer.read_write_lock:
        buffer._recover()
        buffer.save_state()
    return directory


def dataset_runs(buffer: ImitationBuffer) -> torch.Tensor:
    """Runs finished per node slot whose states are in the dataset (committed, over sessions)."""
    return buffer.ledger.runs


def dataset_dir(buffer: ReplayBuffer) -> Path:
    """The ``root/dataset`` directory of a buffer made by :func:`make_dataset`."""
    scratch = getattr(buffer.storage, "scratch_dir", None)
    if scratch is None:
        raise ValueError("This replay buffer was not made by collectors.make_dataset (its "
                         "storage has no scratch_dir); build it with make_dataset(root, ...).")
    return Path(scratch).parent


def write_filter_of(buffer: ReplayBuffer) -> WriteFilter | None:
    """The :class:`~collectors.filters.WriteFilter` on a buffer's write path, if any."""
    pending = [buffer.transform]
    while pending:
        t = pending.pop(0)
        if isinstance(t, WriteFilter):
            return t
        if isinstance(t, Compose):
            pending.extend(t)
    return None


def stored_bytes_per_state(buffer: ReplayBuffer) -> int:
    """Bytes one stored state occupies (sum over the stored columns of one row)."""
    return row_bytes(buffer.storage._storage)


def row_bytes(rows: TensorDictBase) -> int:
    """Bytes of one row of ``rows`` (e.g. :func:`example_record`: what a dataset will store
    per state before it is made)."""
    return sum(t[0].numel() * t.element_size() for t in rows.values(True, True))


def _keep_all() -> WriteFilter:
    from collectors.filters import KeepAll
    return KeepAll()


def _initialise(buffer: ReplayBuffer, storage: LazyMemmapStorage, example: TensorDict) -> None:
    # Initialise the memmap columns from a schema row, then empty the buffer: a storage that
    # is initialised before the collector starts needs no fake start-up batch (TorchRL's
    # multi-process collectors extend a buffer once with a zero-filled batch otherwise).
    ReplayBuffer(storage=storage).extend(example)
    buffer.empty()


def _columns(directory: Path) -> TensorDict:
    """The stored columns, memory-mapped (nothing is read): shapes ``(capacity, ...)``."""
    return open_columns(directory / "storage")


def _check_schema(directory: Path, columns: TensorDict, record: ImitationRecord,
                  capacity) -> None:
    """The saved columns must be the schema ``record`` writes, with ``capacity`` rows."""
    have = tuple(columns.get("pixels").shape)
    stored = stored_flags(columns)
    wanted = {flag: flag in record.flags for flag in OPTIONAL_COLUMNS}
    if have[1:] != (*record.image_size, 3) or stored != wanted:
        flags = ", ".join(f"{key}={value}" for key, value in stored.items())
        raise ValueError(f"The dataset in {directory} stores pixels {have[1:]}, {flags}; "
                         f"reopen it with the same image_size, {', '.join(OPTIONAL_COLUMNS)}, or "
                         "use another run directory.")
    if have[0] != capacity:
        raise ValueError(f"The dataset in {directory} has capacity {have[0]}, not {capacity}; "
                         "reopen it with that capacity.")


def label_shares(buffer: ReplayBuffer) -> dict[str, float]:
    """Share of each of pi_t's labels among the stored states: ``{"label_forward": ...}``
    (names from :data:`envs.actions.ACTION_NAMES`, spaces as ``_``; NaN while empty).

    Reads only the label column (the storage's memory-mapped columns are not loaded).
    """
    from envs.actions import ACTION_NAMES

    names = [f"label_{name.replace(' ', '_')}" for name in ACTION_NAMES]
    labels = buffer.column(LABEL_KEY).reshape(-1)
    n = labels.numel()
    if n == 0:
        return dict.fromkeys(names, float("nan"))
    counts = torch.bincount(labels.to(torch.int64), minlength=len(names))[:len(names)]
    return {name: float(c) / n for name, c in zip(names, counts.tolist())}
