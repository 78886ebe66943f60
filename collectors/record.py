"""The stored schema of the MinDagger dataset (see :mod:`collectors.dataset` for its columns):
one zero row of it (:func:`example_record`) and the write-path projection of collector rows
onto it (:class:`ImitationRecord`)."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.transforms import Transform

LABEL_KEY = "expert_action"
ID_KEYS = ("node_id", "episode_id", "layout_id")
VERSION_KEYS = ("policy_version", ("next", "policy_version"))


#: The optional columns of the stored schema, by the flag that asks for them: each stored key
#: with its dtype and the shape of one row, from the pixels' ``(H, W)``. The one list of them:
#: the zero row (:func:`example_record`), the write-path projection (:class:`ImitationRecord`)
#: and the check that reopens a saved dataset (:func:`stored_flags`) all read it.
OPTIONAL_COLUMNS = {
    "depth": {"depth": (torch.float32, lambda h, w: (h, w))},
    "target": {"target": (torch.uint8, lambda h, w: (h, w, 3)),
               "scene_id": (torch.int64, lambda h, w: ())},
    "compass": {"compass": (torch.float32, lambda h, w: (2,))},
}
#: Where rows get each flag's columns (named when the rows lack them).
_SOURCES = {"depth": "depth=True", "target": "world='target'",
            "compass": "the Compass transform (losses.Compass)"}


def optional_flags(depth: bool = False, target: bool = False, compass: bool = False) -> tuple:
    """The flags of :data:`OPTIONAL_COLUMNS` that are on, in the table's order."""
    on = {"depth": depth, "target": target, "compass": compass}
    return tuple(flag for flag in OPTIONAL_COLUMNS if on[flag])


def stored_flags(columns) -> dict[str, bool]:
    """``{flag: bool}``: which optional columns a saved dataset's ``columns`` hold."""
    keys = set(columns.keys())
    return {flag: set(spec) <= keys for flag, spec in OPTIONAL_COLUMNS.items()}


def example_record(image_size: tuple[int, int], depth: bool = False,
                   target: bool = False, compass: bool = False) -> TensorDict:
    """One zero row of the stored schema (used to initialise the storage)."""
    h, w = check_size(image_size)
    row = {"pixels": torch.zeros(1, h, w, 3, dtype=torch.uint8),
           LABEL_KEY: torch.zeros(1, dtype=torch.int64)}
    for flag in optional_flags(depth, target, compass):
        for key, (dtype, shape) in OPTIONAL_COLUMNS[flag].items():
            row[key] = torch.zeros(1, *shape(h, w), dtype=dtype)
    for key in ID_KEYS + VERSION_KEYS:
        row[key] = torch.full((1,), -1, dtype=torch.int64)
    return TensorDict(row, batch_size=[1])


class ImitationRecord(Transform):
    """Write-path projection of collector rows onto the stored schema (module docstring).

    Runs on ``extend`` (inverse path); put it *before* the filter in a ``Compose`` because
    the inverse path runs right to left: ``Compose(ImitationRecord(...), DisagreementFilter())``
    filters first, then projects. Rows arriving as ``None`` (all filtered out) stay ``None``.

    Args:
        image_size: ``(H, W)`` of the stored pixels; a batch of another size is refused.
        depth: also store ``"depth"``.
        target: also store ``"target"`` and ``"scene_id"`` (the target world's observation).
        compass: also store ``"compass"`` (the heading's (cos, sin)).
    """

    def __init__(self, image_size: tuple[int, int], depth: bool = False, target: bool = False,
                 compass: bool = False):
        super().__init__(in_keys=[], out_keys=[])
        self.image_size = check_size(image_size)
        self.flags = optional_flags(depth, target, compass)

    def example(self) -> TensorDict:
        """One zero row of the schema this record writes (:func:`example_record`)."""
        return example_record(self.image_size, **dict.fromkeys(self.flags, True))

    def _inv_call(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        if tensordict is None or self.parent is not None:
            return tensordict
        tensordict = tensordict.reshape(-1) if tensordict.batch_dims else tensordict.unsqueeze(0)
        self._check_rows(tensordict)
        out = TensorDict({"pixels": tensordict.get("pixels"), LABEL_KEY: tensordict.get(LABEL_KEY)},
                         batch_size=tensordict.batch_size)
        rows, (h, w) = tensordict.batch_size[0], self.image_size
        for flag in self.flags:
            for key, (dtype, shape) in OPTIONAL_COLUMNS[flag].items():
                out.set(key, tensordict.get(key).reshape(rows, *shape(h, w)).to(dtype))
        missing = torch.full(tensordict.batch_size, -1, dtype=torch.int64)
        for key in ID_KEYS:
            out.set(key, tensordict.get(key, missing).reshape(-1).to(torch.int64))
        acting = tensordict.get("acting_version", None)
        stamped = tensordict.get("policy_version", missing)
        version = stamped if acting is None else torch.where(acting >= 0, acting, stamped)
        out.set("policy_version", version.reshape(-1).to(torch.int64))
        out.set(("next", "policy_version"),
                tensordict.get(("next", "policy_version"), stamped).reshape(-1).to(torch.int64))
        return out

    def _check_rows(self, tensordict: TensorDictBase) -> None:
        """Refuse rows without the schema's keys, or with pixels of another size or dtype."""
        wanted = ["pixels", LABEL_KEY,
                  *(key for flag in self.flags for key in OPTIONAL_COLUMNS[flag])]
        missing = [key for key in wanted if key not in tensordict.keys()]
        if missing:
            needs = [flag for flag in self.flags if set(OPTIONAL_COLUMNS[flag]) & set(missing)]
            raise KeyError(f"ImitationRecord: the rows have no {missing} entry; write them "
                           "from an env with pixels and π_t's 'expert_action' (envs.make_env"
                           + "".join(f", {_SOURCES[flag]}" for flag in needs) + ").")
        pixels = tensordict.get("pixels")
        expected = (*self.image_size, 3)
        if pixels.dtype != torch.uint8 or tuple(pixels.shape[1:]) != expected:
            raise ValueError(f"The dataset stores uint8 pixels of shape {expected}, the batch has "
                             f"{pixels.dtype} {tuple(pixels.shape[1:])}; build the dataset with "
                             "the image_size of the env (after any crop).")

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict


def check_size(image_size) -> tuple[int, int]:
    size = tuple(int(s) for s in image_size)
    if len(size) != 2 or min(size) < 1:
        raise ValueError(f"image_size must be (H, W) with positive sides, got {image_size}.")
    return size
