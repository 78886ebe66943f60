"""DQN's replay memory: every frame stored once, uint8, in a TorchRL ReplayBuffer on memmap.

The observation is ``pixels`` by default; ``key``/``dtype`` store another one the same way
(the buzz-wire feature DQN stores its 46 ``features``, float32).

Seed 002 (§4.4.1) could keep only 20,000 image transitions in 16 GB because each stored its
observation twice (s and s'). Here a row of a :class:`~torchrl.data.LazyMemmapStorage` holds one
*frame* and the step that led into it:

==============  ===========  ==============================================================
key             dtype/shape  meaning
==============  ===========  ==============================================================
``pixels``      uint8 H×W×3  the frame
``action``      int64 ()     the action that led into this frame (-1: an episode's first)
``reward``      float32 ()   the reward of that step
``terminated``  bool ()      that step ended the episode (goal, death)
``truncated``   bool ()      that step hit the time limit
``prev``        int64 ()     absolute write index of the episode's previous frame (-1: none)
==============  ===========  ==============================================================

A transition (s, a, r, s') is row ``j`` (a, r, flags, s') and the row at ``prev[j]`` (s). A
worker batch of T steps (one env, consecutive in time) writes T rows plus one for each episode
that starts in it (its reset frame): 1 + 1/episode-length frames per transition, instead of 2.
A step that continues an episode from the worker's previous batch points back into it. Successor
pointers live in RAM and are rebuilt from ``prev`` on reopen; a transition is sampled only while
both its frames are in the ring. n-step targets follow the successor chain up to ``n`` steps and
stop at an episode end or at the newest frame of an episode in progress.

Layout under ``directory``: ``storage/`` (memmap columns) and ``state.json`` (the counters).
Both are plain data: a reopen reads the JSON and opens the columns as raw memmap files (the
RAM copy of the scalar columns is read back from them); nothing is unpickled.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, ReplayBuffer

from collectors.store import DatasetStateError, open_columns, write_state

STATE_FORMAT = "mindagger-replay/1"
SCALARS = {"action": torch.int64, "reward": torch.float32, "terminated": torch.bool,
           "truncated": torch.bool, "prev": torch.int64}


class FrameReplay:
    """A frame-once replay memory for DQN (module docstring).

    Args:
        directory: where the memmap storage and its index live (reopened if saved there).
        frame_shape: ``(H, W)`` of the uint8 RGB frames (or, with ``key``, the observation's
            full shape).
        capacity: frames kept; the oldest are overwritten.
        seed: seed of the sampling generator.
        key, dtype: the observation entry stored (default ``pixels``, uint8).
    """

    def __init__(self, directory, frame_shape: tuple[int, ...], capacity: int, *, seed: int = 0,
                 key: str = "pixels", dtype: torch.dtype = torch.uint8):
        self.directory, self.capacity = Path(directory), int(capacity)
        self.key, self.dtype = key, dtype
        shape = tuple(int(v) for v in frame_shape)
        self.frame_shape = shape + (3,) if key == "pixels" and len(shape) == 2 else shape
        storage = LazyMemmapStorage(self.capacity, scratch_dir=self.directory / "storage",
                                    existsok=True)
        self.buffer = ReplayBuffer(storage=storage)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.written = 0
        """Rows (frames) written since the memory was created: the next row's absolute index."""
        self.transitions = 0
        """Transitions written since the memory was created."""
        self.scalars = TensorDict({k: torch.zeros(self.capacity, dtype=d)
                                   for k, d in SCALARS.items()}, [self.capacity])
        self.successor = torch.full((self.capacity,), -1, dtype=torch.int64)
        self._complete = 0  # rows with a successor: the transitions that can be sampled
        self._open: dict[int, tuple[int, int]] = {}  # node -> (abs row of last frame, traj id)
        state = self._read_state()
        if state is not None:
            self._reopen(state)

    # -- writing ---------------------------------------------------------------------------
    def extend(self, batch: TensorDictBase) -> int:
        """Write one worker batch ``[T]`` (consecutive steps of one env); returns rows written.

        Needs ``pixels`` (the ``key``), ``action``, ``("next", pixels/reward/terminated/truncated/done)``,
        and ``("collector", "traj_ids")``; ``node_id`` tells workers' streams apart.
        """
        batch = batch.reshape(-1)
        steps = batch.numel()
        self._check(batch, steps)
        node = int(batch.get("node_id", torch.zeros(steps, dtype=torch.int64))[0])
        traj = batch.get(("collector", "traj_ids")).reshape(steps)
        done = batch.get(("next", "done")).reshape(steps)
        starts = torch.ones(steps, dtype=torch.bool)  # pixels[t] is a new episode's first frame
        starts[1:] = done[:-1] | (traj[1:] != traj[:-1])
        last_row, last_traj = self._open.get(node, (-1, -1))
        continues = last_traj == int(traj[0]) and last_row >= self.written - self.capacity
        starts[0] = not continues
        offsets = torch.arange(steps) + torch.cumsum(starts.long(), 0)  # row of s'_t in write
        rows = self._rows(batch, starts, offsets, steps)
        base = self.written
        rows["prev"][offsets] = base + offsets - 1  # s_t is the row just before s'_t ...
        if continues:
            rows["prev"][offsets[0]] = last_row     # ... or the stream's frame of last batch
        self._write(rows)
        self._open[node] = (base + int(offsets[-1]), int(traj[-1]))
        if bool(done[-1]):
            del self._open[node]
        self.transitions += steps
        return rows.numel()

    def _check(self, batch: TensorDictBase, steps: int) -> None:
        pixels = batch.get(self.key)
        if pixels.dtype != self.dtype or tuple(pixels.shape[1:]) != self.frame_shape:
            raise ValueError(f"FrameReplay stores {self.key!r} as {self.dtype} "
                             f"{self.frame_shape}, the batch has {pixels.dtype} "
                             f"{tuple(pixels.shape[1:])}; build it with the observed image "
                             "size (after any crop)")
        if 2 * steps > self.capacity:
            raise ValueError(f"a batch of {steps} steps needs a capacity of at least "
                             f"{2 * steps} frames; raise replay.capacity")

    def _rows(self, batch, starts, offsets, steps) -> TensorDict:
        count = steps + int(starts.sum())
        key = self.key
        rows = TensorDict({key: torch.empty(count, *self.frame_shape, dtype=self.dtype),
                           **{k: torch.zeros(count, dtype=d) for k, d in SCALARS.items()}},
                          [count])
        rows[key][offsets] = batch.get(("next", key))
        rows[key][offsets[starts] - 1] = batch.get(key)[starts]
        rows["action"].fill_(-1)
        rows["prev"].fill_(-1)
        rows["action"][offsets] = batch.get("action").reshape(steps).long()
        for key in ("reward", "terminated", "truncated"):
            rows[key][offsets] = batch.get(("next", key)).reshape(steps).to(SCALARS[key])
        return rows

    def _write(self, rows: TensorDict) -> None:
        count, base = rows.numel(), self.written
        index = self.buffer.extend(rows)
        positions = (base + torch.arange(count)) % self.capacity
        if not torch.equal(torch.as_tensor(index).reshape(-1), positions):
            raise RuntimeError("FrameReplay: the storage's write cursor moved under it; write "
                               "only through FrameReplay.extend")
        self.scalars[positions] = rows.exclude(self.key)
        self.written += count
        self._complete -= int((self.successor[positions] >= 0).sum())
        self.successor[positions] = -1
        self._link(rows["prev"], base + torch.arange(count))

    def _link(self, prev: torch.Tensor, absolute: torch.Tensor) -> None:
        """Point each kept predecessor at its successor (absolute indices)."""
        kept = prev >= max(self.written - self.capacity, 0)
        rows = prev[kept] % self.capacity
        self._complete += int((self.successor[rows] < 0).sum())
        self.successor[rows] = absolute[kept]

    # -- reading ---------------------------------------------------------------------------
    def __len__(self) -> int:
        """Transitions that can be sampled now (both frames in the ring)."""
        return self._complete

    def sample(self, batch_size: int, *, gamma: float = 1.0, n_steps: int = 1) -> TensorDict:
        """``batch_size`` uniform transitions as TorchRL DQN input.

        Keys: ``pixels``, ``action``, ``("next", pixels/reward/done/terminated/truncated)``
        and ``steps_to_next_obs`` (the n of each n-step target; rewards are summed with
        ``gamma``).
        """
        if self._complete == 0:
            raise RuntimeError("FrameReplay.sample: no complete transition stored yet")
        start = self._uniform_starts(batch_size)
        end, reward, steps = self._follow(start, gamma, n_steps)
        first = self.successor[start] % self.capacity
        frames = self.buffer.storage.get(torch.cat([start, end]))[self.key]
        s = self.scalars[end]
        return TensorDict({
            self.key: frames[:batch_size], "action": self.scalars["action"][first],
            "steps_to_next_obs": steps.unsqueeze(-1),
            "next": {self.key: frames[batch_size:], "reward": reward.unsqueeze(-1),
                     "terminated": s["terminated"].unsqueeze(-1),
                     "truncated": s["truncated"].unsqueeze(-1),
                     "done": (s["terminated"] | s["truncated"]).unsqueeze(-1)},
        }, [batch_size])

    def _uniform_starts(self, batch_size: int, tries: int = 8) -> torch.Tensor:
        """Rows drawn uniformly among those with a successor: rows drawn uniformly from the
        stored ones, the few without a successor (an episode's last frame, the newest frame of
        an episode in progress) drawn again; after ``tries`` rounds, the complete list."""
        stored = min(self.written, self.capacity)
        start = torch.randint(stored, (batch_size,), generator=self.generator)
        for _ in range(tries):
            bad = self.successor[start] < 0
            if not bool(bad.any()):
                return start
            start[bad] = torch.randint(stored, (int(bad.sum()),), generator=self.generator)
        starts = (self.successor >= 0).nonzero().squeeze(-1)
        return starts[torch.randint(starts.numel(), (batch_size,), generator=self.generator)]

    def _follow(self, start: torch.Tensor, gamma: float, n_steps: int):
        """Walk up to ``n_steps`` successors: end positions, discounted rewards, step counts."""
        current, end = start.clone(), start.clone()
        reward = torch.zeros(start.shape, dtype=torch.float32)
        steps = torch.zeros(start.shape, dtype=torch.int64)
        alive = torch.ones(start.shape, dtype=torch.bool)
        for k in range(n_steps):
            nxt = self.successor[current] % self.capacity
            s = self.scalars[nxt]
            reward += alive * (gamma ** k) * s["reward"]
            steps += alive.long()
            end = torch.where(alive, nxt, end)
            alive &= ~(s["terminated"] | s["truncated"] | (self.successor[nxt] < 0))
            current = torch.where(alive, nxt, current)
        return end, reward, steps

    # -- size ------------------------------------------------------------------------------
    def storage_bytes(self) -> int:
        """Bytes of the memmap files (allocated for the full capacity at the first write)."""
        return sum(p.stat().st_size for p in (self.directory / "storage").rglob("*.memmap"))

    def bytes_per_transition(self) -> float:
        """Stored bytes per transition written: bytes per row x rows per transition."""
        if not self.transitions:
            return float("nan")
        return self.storage_bytes() / self.capacity * self.written / self.transitions

    @property
    def frame_bytes(self) -> int:
        """Bytes of one raw observation (a uint8 frame: H x W x 3)."""
        count = 1
        for size in self.frame_shape:
            count *= size
        return count * torch.empty((), dtype=self.dtype).element_size()

    # -- persistence -----------------------------------------------------------------------
    def save(self) -> None:
        """Persist the counters (``state.json``; the frames and scalars are already on disk)."""
        write_state(self.directory / "state.json", {
            "format": STATE_FORMAT, "written": self.written, "transitions": self.transitions,
            "capacity": self.capacity, "frame_shape": list(self.frame_shape)})

    def _read_state(self) -> dict | None:
        path = self.directory / "state.json"
        if not path.exists():
            return self._legacy_state()
        try:
            state = json.loads(path.read_text())
            ok = (state.get("format") == STATE_FORMAT and all(
                type(state[k]) is int and state[k] >= 0 for k in ("written", "transitions",
                                                                    "capacity")))
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            ok = False
        if not ok:
            raise DatasetStateError(f"{path} is damaged (not a {STATE_FORMAT} state); restore "
                                    "it from a copy or start a new run")
        return state

    def _legacy_state(self) -> dict | None:
        """A replay saved by TorchRL's ``dumps`` (before ``state.json``): its JSON writer state
        (the transitions count was pickled: frames written stand in for it)."""
        try:
            writer = json.loads((self.directory / "writer" / "metadata.json").read_text())
            written = int(writer["write_count"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return {"written": written, "transitions": written, "capacity": self.capacity,
                "frame_shape": list(self.frame_shape)}

    def _reopen(self, state: dict) -> None:
        if state["capacity"] != self.capacity or tuple(state["frame_shape"]) != self.frame_shape:
            raise ValueError(f"the replay memory in {self.directory} holds "
                             f"{state['capacity']} frames of {tuple(state['frame_shape'])}; "
                             "reopen it with the same capacity and image size")
        self.written, self.transitions = state["written"], state["transitions"]
        if not self.written:
            return
        storage, writer = self.buffer.storage, self.buffer._writer
        columns = open_columns(self.directory / "storage")
        if tuple(columns.get(self.key).shape) != (self.capacity, *self.frame_shape):
            raise DatasetStateError(f"{self.directory / 'storage'} does not hold "
                                    f"{self.capacity} frames of {self.frame_shape}; start a "
                                    "new run")
        storage._storage, storage.initialized = columns, True
        storage._len = min(self.written, self.capacity)
        writer._cursor, writer._write_count = self.written % self.capacity, self.written
        self.scalars = columns.select(*SCALARS).to_tensordict()  # the RAM copy
        rows = min(self.written, self.capacity)
        position = torch.arange(rows)
        absolute = position + self.capacity * ((self.written - 1 - position) // self.capacity)
        self._link(self.scalars["prev"][:rows], absolute)
