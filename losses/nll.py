"""NLL imitation loss of seed 000 §4.1: L(theta, D) = -sum_i ln p(Y = y_i | x_i, theta).

Why not TorchRL's :class:`~torchrl.objectives.BCLoss`: in torchrl 0.14.1 it reads the expert
label and the actor's prediction from the *same* key (``tensor_keys.action``), so the network
would have to overwrite the label it is scored against; it has no class weights and reports
no accuracy. :class:`NLLLoss` sits beside it and follows the same conventions (a
``LossModule`` with ``_AcceptedKeys``/``set_keys``, ``loss_*`` entries in the output, other
scalars logged as metrics).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule

REDUCTIONS = ("mean", "sum", "none")


class NLLLoss(LossModule):
    """Negative log-likelihood of the training policy's labels under the network's logits.

    Args:
        actor_network: a TensorDict module writing unnormalised logits ``(*B, num_actions)``
            at ``tensor_keys.logits`` (e.g. :func:`losses.networks.make_seed000_policy`).

    Keyword Args:
        class_weights: optional per-class weights ``(num_actions,)``, as in
            :func:`torch.nn.functional.cross_entropy` (with ``"mean"`` the weighted sum is
            divided by the sum of the weights of the labels).
        reduction: ``"mean"`` (default), ``"sum"`` (the paper's sum over D) or ``"none"``.

    Output entries: ``loss_nll`` and ``accuracy`` (fraction of rows whose argmax equals the
    label; a metric, detached). Keys (renamable with :meth:`set_keys`): ``label``
    (default ``"expert_action"``, int64 of shape ``*B``) and ``logits`` (default ``"logits"``).
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable entries.

        Attributes:
            label (NestedKey): the training policy's action, int64 ``*B`` (or ``(*B, 1)``).
                Defaults to ``"expert_action"``.
            logits (NestedKey): where the actor writes its logits. Defaults to ``"logits"``.
        """

        label: NestedKey = "expert_action"
        logits: NestedKey = "logits"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_nll", "accuracy"]

    def __init__(
        self,
        actor_network: TensorDictModuleBase,
        *,
        class_weights: torch.Tensor | None = None,
        reduction: str = "mean",
    ) -> None:
        if reduction not in REDUCTIONS:
            raise ValueError(f"reduction={reduction!r}: use one of {REDUCTIONS}.")
        super().__init__()
        self.actor_network = actor_network
        self.reduction = reduction
        if class_weights is not None:
            class_weights = torch.as_tensor(class_weights, dtype=torch.float32)
            if class_weights.ndim != 1 or (class_weights < 0).any():
                raise ValueError("class_weights must be a 1-D tensor of non-negative weights, one per action.")
        self.register_buffer("class_weights", class_weights)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self):
        return list({self.tensor_keys.label, *self.actor_network.in_keys})

    def _labels(self, tensordict: TensorDictBase) -> torch.Tensor:
        label = tensordict.get(self.tensor_keys.label, None)
        if label is None:
            raise KeyError(
                f"no label at {self.tensor_keys.label!r}: the batch has {list(tensordict.keys(True, True))}; "
                "rename with loss.set_keys(label=...)."
            )
        if label.is_floating_point():
            raise TypeError(f"labels at {self.tensor_keys.label!r} must be integer class indices, got {label.dtype}.")
        if label.ndim == tensordict.ndim + 1 and label.shape[-1] == 1:
            label = label.squeeze(-1)
        return label.long()

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        label = self._labels(tensordict)
        td = self.actor_network(tensordict.copy())
        logits = td.get(self.tensor_keys.logits, None)
        if logits is None:
            raise KeyError(
                f"the actor wrote no logits at {self.tensor_keys.logits!r} (it writes {self.actor_network.out_keys}); "
                "rename with loss.set_keys(logits=...)."
            )
        if logits.shape[:-1] != label.shape:
            raise ValueError(f"logits {tuple(logits.shape)} and labels {tuple(label.shape)} disagree on the batch shape.")
        flat_logits, flat_label = logits.reshape(-1, logits.shape[-1]), label.reshape(-1)
        loss = F.cross_entropy(flat_logits, flat_label, weight=self.class_weights, reduction=self.reduction)
        if self.reduction == "none":
            loss = loss.reshape(label.shape)
        with torch.no_grad():
            accuracy = (flat_logits.argmax(-1) == flat_label).float().mean()
        return TensorDict({"loss_nll": loss, "accuracy": accuracy}, batch_size=[])
