"""Seed 001's target-conditioned siamese network (after Zhu et al.'s target-driven model).

::

    pixels ─┐                                    ┌─ scene 0: Linear(512) -> ELU -> Linear(A)
            ├─ shared trunk -> Linear(512) -> ELU ┤ concat -> Linear(512) -> ELU ─┼─ scene 1: ...
    target ─┘   (one set of weights: siamese)     └─ ...                         └─ (or one head)

* **Siamese layers**: one :class:`~losses.networks.reactive.Seed000Trunk` and one 512-unit layer
  embed the current view and the target view with the *same* weights (seed 001 §4; a test
  checks that the two branches are one module).
* **Fusion**: the two 512-unit embeddings are concatenated and mapped to 512 units.
* **Scene-specific layers**: one head per training scene (``num_scenes``), picked per row by
  ``scene_id`` — seed 001 and Zhu et al. — or one head for every scene (``shared_head=True``,
  the choice for scenes never trained on). Each head returns ``num_actions`` logits, so the
  network plugs into the NLL loss like the seed-000 network; ``with_value=True`` adds a value
  output per head for the actor-critic baseline.
"""

from __future__ import annotations

import torch
from torch import nn

from losses.networks.reactive import Seed000Trunk


class SiameseTargetNet(nn.Module):
    """(pixels, target, scene_id) -> action logits (and, with ``with_value``, a value).

    Args:
        in_hw: size (H, W) of both views.
        num_scenes: number of scene-specific heads (ignored with ``shared_head``).
        shared_head: one head for all scenes instead of one per scene.
        num_actions: logits per head.
        embed: width of the siamese and fusion layers (512 in seed 001).
        dropout: spatial dropout of the trunk.
        with_value: each head also returns a state value (the actor-critic baseline).
        batch_norm: the trunk's batch normalisation (off for the actor-critic baseline, whose
            nodes act on single states).
    """

    def __init__(self, in_hw: tuple[int, int], *, num_scenes: int = 1, shared_head: bool = False,
                 num_actions: int = 4, embed: int = 512, dropout: float = 0.1,
                 with_value: bool = False, batch_norm: bool = True) -> None:
        super().__init__()
        if num_scenes < 1:
            raise ValueError(f"num_scenes must be at least 1, got {num_scenes}.")
        self.trunk = Seed000Trunk(in_hw, dropout=dropout, batch_norm=batch_norm)
        self.siamese = nn.Sequential(nn.Linear(self.trunk.out_features, embed), nn.ELU())
        self.fusion = nn.Sequential(nn.Linear(2 * embed, embed), nn.ELU())
        self.num_scenes = 1 if shared_head else int(num_scenes)
        self.shared_head, self.num_actions, self.with_value = bool(shared_head), num_actions, with_value
        outputs = num_actions + int(with_value)
        self.heads = nn.ModuleList(
            nn.Sequential(nn.Linear(embed, embed), nn.ELU(), nn.Linear(embed, outputs))
            for _ in range(self.num_scenes))

    def embed(self, view: torch.Tensor) -> torch.Tensor:
        """The siamese embedding of one view (the same layers for ``pixels`` and ``target``)."""
        return self.siamese(self.trunk(view))

    def embed_targets(self, target: torch.Tensor) -> torch.Tensor:
        """:meth:`embed` of each distinct target view once: a batch drawn from a few targets
        (16 in ``target-train``) repeats them, and the trunk is most of an update's cost."""
        lead = target.shape[:-3]
        flat = target.reshape(-1, *target.shape[-3:])
        if flat.shape[0] < 2:
            return self.embed(target)
        distinct, inverse = torch.unique(flat.reshape(flat.shape[0], -1), dim=0,
                                         return_inverse=True)
        if distinct.shape[0] == flat.shape[0]:
            return self.embed(target)
        embedded = self.embed(distinct.reshape(-1, *flat.shape[1:]))[inverse]
        return embedded.reshape(*lead, embedded.shape[-1])

    def forward(self, pixels: torch.Tensor, target: torch.Tensor,
                scene_id: torch.Tensor | None = None):
        fused = self.fusion(torch.cat([self.embed(pixels), self.embed_targets(target)], dim=-1))
        batch = fused.shape[:-1]
        flat = fused.reshape(-1, fused.shape[-1])
        if self.num_scenes == 1:
            out = self.heads[0](flat)
        else:
            if scene_id is None:
                raise ValueError("this network has one head per scene: pass scene_id (the "
                                 "env's 'scene_id'), or build it with shared_head=True")
            ids = scene_id.reshape(-1).long()
            if ids.numel() == 1:
                ids = ids.expand(flat.shape[0])
            if ids.numel() != flat.shape[0]:
                raise ValueError(f"scene_id holds {ids.numel()} ids for {flat.shape[0]} rows")
            if int(ids.min()) < 0 or int(ids.max()) >= self.num_scenes:
                raise ValueError(f"scene_id {int(ids.max())} has no head: this network was "
                                 f"built for {self.num_scenes} training scenes; use "
                                 "shared_head=True for scenes it was not trained on")
            out = flat.new_zeros(flat.shape[0], self.heads[0][-1].out_features)
            for scene in ids.unique().tolist():
                rows = ids == scene
                out[rows] = self.heads[scene](flat[rows])
        out = out.reshape(*batch, out.shape[-1])
        if self.with_value:
            return out[..., :self.num_actions], out[..., self.num_actions:]
        return out


class UniformPolicyNet(nn.Module):
    """Seed 001's random-walk baseline as a network: the same logits for every state.

    ``logits`` starts at zero, so a policy sampling from it picks each of the ``num_actions``
    actions with probability 1/``num_actions`` whatever it sees (the observations are read only
    for their batch shape). Nothing trains it: its run is the baseline's frames and evaluation.
    """

    def __init__(self, num_actions: int = 4) -> None:
        super().__init__()
        self.logits = nn.Parameter(torch.zeros(num_actions))

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.logits.expand(*pixels.shape[:-3], self.logits.numel())
