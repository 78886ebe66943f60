"""Actor-critic losses with depth auxiliaries for NavA3C+D1D2 (seed 003 §3.2 and §4).

- :class:`PPODepthLoss` (appoNav): TorchRL :class:`~torchrl.objectives.ClipPPOLoss` (clipped
  surrogate, entropy bonus, value loss) + lambda1 * CE(D1) + lambda2 * CE(D2).
- :class:`A2CDepthLoss` (a3cNav baseline): TorchRL :class:`~torchrl.objectives.A2CLoss` + the
  same depth terms.

How they are put together: the network runs **once** per forward, in recurrent (sequence)
mode, and writes ``"logits"``, ``"state_value"``, ``"depth1_logits"`` and ``"depth2_logits"``.
The TorchRL loss is then given a head-only actor (a Categorical over the logits already in
the TensorDict) and an identity critic, so it computes its usual terms on those entries and
gradients flow back through the shared encoder and LSTMs; :class:`losses.depth.DepthAuxiliary`
adds the depth terms. The advantage is GAE (:class:`torchrl.objectives.value.GAE`) computed
without gradient by :meth:`compute_advantage`, inside ``forward`` when the batch has none.

Output entries: ``loss_objective``, ``loss_critic``, ``loss_entropy``, ``loss_depth1``,
``loss_depth2`` (sum them for the total loss) and TorchRL's metrics (``entropy``, ...).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    ProbabilisticTensorDictModule,
    TensorDictModule,
    TensorDictModuleBase,
    composite_lp_aggregate,
    dispatch,
)
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import A2CLoss, ClipPPOLoss
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import GAE

from losses.depth import DepthAuxiliary, DepthBinning

_PASSED_TO_INNER = ("advantage", "value_target", "value", "sample_log_prob", "action", "reward", "done", "terminated")


class ActorCriticDepthLoss(LossModule):
    """Shared machinery of :class:`PPODepthLoss` and :class:`A2CDepthLoss` (not used directly).

    Args:
        network: TensorDict module writing logits, state value and both depth logits
            (``make_nav_a3c_d1d2(...).network``). Its parameters are this loss's parameters.

    Keyword Args:
        value_network: module used by GAE (no gradient); defaults to ``network``. Passing the
            depth-free ``NavModules.core`` saves the depth heads' cost.
        binning: depth targets (:class:`losses.depth.DepthBinning`); must match the heads.
        lambda_depth1, lambda_depth2: depth-loss weights (0 removes a term exactly).
        gamma, lmbda: GAE discount and lambda.
        entropy_coeff: entropy bonus weight (the loss is ``-entropy_coeff * entropy``).
        critic_coeff: value-loss weight.
        loss_critic_type: ``"smooth_l1"``, ``"l2"`` or ``"l1"``.
        reduction: ``"mean"`` or ``"sum"`` over the batch (and time) of every term.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable entries (the TorchRL ones are forwarded to the inner TorchRL loss).

        Attributes:
            advantage, value_target, value, sample_log_prob, action, reward, done, terminated:
                as in :class:`~torchrl.objectives.ClipPPOLoss` (value defaults to
                ``"state_value"``, sample_log_prob to ``"action_log_prob"``).
            logits: where the network writes the policy logits. Defaults to ``"logits"``.
            depth: metric depth image (H, W) in metres. Defaults to ``"depth"``.
            depth1_logits, depth2_logits: the depth heads' outputs.
        """

        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        value: NestedKey = "state_value"
        sample_log_prob: NestedKey | None = None
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        logits: NestedKey = "logits"
        depth: NestedKey = "depth"
        depth1_logits: NestedKey = "depth1_logits"
        depth2_logits: NestedKey = "depth2_logits"

        def __post_init__(self):
            if self.sample_log_prob is None:
                agg = composite_lp_aggregate(nowarn=True)
                self.sample_log_prob = "sample_log_prob" if agg else "action_log_prob"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.GAE
    inner_loss_class: type = None
    out_keys = ["loss_objective", "loss_critic", "loss_entropy", "loss_depth1", "loss_depth2"]

    def __init__(
        self,
        network: TensorDictModuleBase,
        *,
        value_network: TensorDictModuleBase | None = None,
        binning: DepthBinning | None = None,
        lambda_depth1: float = 1.0,
        lambda_depth2: float = 1.0,
        gamma: float = 0.99,
        lmbda: float = 0.95,
        entropy_coeff: float = 0.01,
        critic_coeff: float = 0.5,
        loss_critic_type: str = "smooth_l1",
        reduction: str = "mean",
        **inner_kwargs,
    ) -> None:
        if reduction not in ("mean", "sum"):
            raise ValueError(f"reduction={reduction!r}: use 'mean' or 'sum'.")
        if "clip_value" in inner_kwargs:
            raise TypeError("clip_value is not supported: the network overwrites the stored state value.")
        super().__init__()
        self.network = network
        self.value_net = value_network if value_network is not None else network
        self.depth_aux = DepthAuxiliary(binning, lambda_depth1=lambda_depth1, lambda_depth2=lambda_depth2)
        self.reduction = reduction
        self.gamma, self.lmbda = gamma, lmbda
        self._inner_kwargs = dict(
            entropy_coeff=entropy_coeff, critic_coeff=critic_coeff, loss_critic_type=loss_critic_type,
            reduction=reduction, **inner_kwargs,
        )
        self._build_inner()

    def _build_inner(self) -> None:
        keys = self.tensor_keys
        actor = ProbabilisticTensorDictModule(
            in_keys={"logits": keys.logits}, out_keys=[keys.action],
            distribution_class=torch.distributions.Categorical, return_log_prob=True,
            log_prob_key=keys.sample_log_prob,
        )
        critic = TensorDictModule(nn.Identity(), in_keys=[keys.value], out_keys=[keys.value])
        self.inner = self.inner_loss_class(actor, critic, functional=False, **self._inner_kwargs)
        self.inner.set_keys(**{name: getattr(keys, name) for name in _PASSED_TO_INNER})

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if "inner" in self._modules:
            self._build_inner()
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                **{name: getattr(self.tensor_keys, name) for name in _PASSED_TO_INNER[:3] + _PASSED_TO_INNER[5:]}
            )

    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        """Build the GAE estimator (the only supported type); ``hyperparams`` go to GAE."""
        if value_type not in (None, ValueEstimators.GAE):
            raise NotImplementedError(f"{type(self).__name__} supports only GAE, got {value_type}.")
        hp = {"gamma": self.gamma, "lmbda": self.lmbda, "deactivate_vmap": True, **hyperparams}
        self._value_estimator = GAE(value_network=self.value_net, **hp)
        self._forward_value_estimator_keys()
        return self

    @property
    def in_keys(self):
        k = self.tensor_keys
        keys = {*self.network.in_keys, k.action, k.sample_log_prob, ("next", k.reward), ("next", k.done),
                ("next", k.terminated)}
        if float(self.depth_aux.lambda_depth1) or float(self.depth_aux.lambda_depth2):
            keys.add(k.depth)
        return list(keys)

    @torch.no_grad()
    def compute_advantage(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write GAE ``advantage`` and ``value_target`` into ``tensordict`` (time = last dim)."""
        with set_recurrent_mode(True):
            self.value_estimator(tensordict)
        return tensordict

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        td = tensordict.copy()
        if td.get(self.tensor_keys.advantage, None) is None:
            self.compute_advantage(td)
        with set_recurrent_mode(True):
            td = self.network(td)
        out = self.inner(td)
        k = self.tensor_keys
        needs_depth = float(self.depth_aux.lambda_depth1) or float(self.depth_aux.lambda_depth2)
        depth = td.get(k.depth, None)
        if needs_depth and depth is None:
            raise KeyError(f"the depth losses need the metric depth image at {k.depth!r}; set lambdas to 0 to drop them.")
        out.update(self.depth_aux(depth, td.get(k.depth1_logits, None), td.get(k.depth2_logits, None), self.reduction))
        return out


class PPODepthLoss(ActorCriticDepthLoss):
    """Clipped PPO (seed 003 eq. 7: clipped surrogate + entropy) + value loss + depth terms.

    Keyword Args:
        clip_epsilon: PPO clip range epsilon (default 0.2).
        normalize_advantage: standardise the advantage per batch (default False).
        Other options: see :class:`ActorCriticDepthLoss`.
    """

    inner_loss_class = ClipPPOLoss

    def __init__(self, network: TensorDictModuleBase, *, clip_epsilon: float = 0.2,
                 normalize_advantage: bool = False, **kwargs) -> None:
        if not 0.0 < clip_epsilon < 1.0:
            raise ValueError(f"clip_epsilon must be in (0, 1), got {clip_epsilon}.")
        super().__init__(network, clip_epsilon=clip_epsilon, normalize_advantage=normalize_advantage, **kwargs)


class A2CDepthLoss(ActorCriticDepthLoss):
    """A3C-style advantage actor-critic (seed 003's a3cNav) + value loss + depth terms.

    Options: see :class:`ActorCriticDepthLoss` (GAE with ``lmbda=1`` gives n-step returns).
    """

    inner_loss_class = A2CLoss
