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


def example_record(image_size: tuple[int, int], depth: bool = False,
                   target: bool = False, compass: bool = False) -> TensorDict:
    """One zero row of the stored schema (used to initialise the storage)."""
    h, w = check_size(image_size)
    row = {"pixels": torch.zeros(1, h, w, 3, dtype=torch.uint8),
           LABEL_KEY: torch.zeros(1, dtype=torch.int64)}
    if depth:
        row["depth"] = torch.zeros(1, h, w, dtype=torch.float32)
    if target:
        row.update(target=torch.zeros(1, h, w, 3, dtype=torch.uint8),
                   scene_id=torch.zeros(1, dtype=torch.int64))
    if compass:
        row["compass"] = torch.zeros(1, 2, dtype=torch.float32)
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
    """

    def __init__(self, image_size: tuple[int, int], depth: bool = False, target: bool = False,
                 compass: bool = False):
        super().__init__(in_keys=[], out_keys=[])
        self.image_size, self.depth = check_size(image_size), bool(depth)
        self.target, self.compass = bool(target), bool(compass)

    def example(self) -> TensorDict:
        """One zero row of the schema this record writes (:func:`example_record`)."""
        return example_record(self.image_size, self.depth, self.target, self.compass)

    def _inv_call(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        if tensordict is None or self.parent is not None:
            return tensordict
        tensordict = tensordict.reshape(-1) if tensordict.batch_dims else tensordict.unsqueeze(0)
        wanted = (("pixels", LABEL_KEY) + (("target", "scene_id") if self.target else ())
                  + (("compass",) if self.compass else ()))
        missing_keys = [key for key in wanted if key not in tensordict.keys()]
        if missing_keys:
            raise KeyError(f"ImitationRecord: the rows have no {missing_keys} entry; write them "
                           "from an env with pixels and π_t's 'expert_action' (envs.make_env"
                           + (", family='target'" if self.target else "")
                           + (", with the Compass transform" if self.compass else "") + ").")
        pixels = tensordict.get("pixels")
        expected = (*self.image_size, 3)
        if pixels.dtype != torch.uint8 or tuple(pixels.shape[1:]) != expected:
            raise ValueError(f"The dataset stores uint8 pixels of shape {expected}, the batch has "
                             f"{pixels.dtype} {tuple(pixels.shape[1:])}; build the dataset with "
                             "the image_size of the env (after any crop).")
        out = TensorDict({"pixels": pixels, LABEL_KEY: tensordict.get(LABEL_KEY)},
                         batch_size=tensordict.batch_size)
        if self.depth:
            out.set("depth", tensordict.get("depth").to(torch.float32))
        if self.target:
            out.set("target", tensordict.get("target").to(torch.uint8))
            out.set("scene_id", tensordict.get("scene_id").reshape(-1).to(torch.int64))
        if self.compass:
            out.set("compass", tensordict.get("compass").reshape(-1, 2).to(torch.float32))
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

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict


def check_size(image_size) -> tuple[int, int]:
    size = tuple(int(s) for s in image_size)
    if len(size) != 2 or min(size) < 1:
        raise ValueError(f"image_size must be (H, W) with positive sides, got {image_size}.")
    return size
