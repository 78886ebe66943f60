"""A learner's weights for evaluation: loaded with an error that names what does not fit, or
snapshotted (detached CPU clones, serialised) for the spawned evaluator."""

from __future__ import annotations

import io
from collections.abc import Mapping

import torch
from tensordict import TensorDictBase


def _as_mapping(weights) -> dict:
    if isinstance(weights, TensorDictBase):
        return dict(weights.flatten_keys(".").items())
    if not isinstance(weights, Mapping):
        raise TypeError(f"weights must be a state_dict (a mapping of names to tensors), got "
                        f"{type(weights).__name__}")
    return dict(weights)


def _prefix_hint(missing: list, unexpected: list) -> str:
    for short, long, verb in ((unexpected, missing, "lack"), (missing, unexpected, "carry")):
        if short and len(short) == len(long):
            prefixes = {l[: len(l) - len(s)] for s, l in zip(short, long) if l.endswith(s)}
            if len(prefixes) == 1 and "" not in prefixes:
                return f" The weights {verb} the prefix {prefixes.pop()!r}."
    return ""


def load_weights(policy: torch.nn.Module, weights, strict: bool = True) -> None:
    """``policy.load_state_dict(weights, strict)`` with an error naming missing/unexpected keys."""
    weights = _as_mapping(weights)
    expected = set(policy.state_dict())
    missing, unexpected = sorted(expected - set(weights)), sorted(set(weights) - expected)
    if (strict and (missing or unexpected)) or (expected and len(missing) == len(expected)):
        show = lambda keys: f"{keys[:6]}{' ...' if len(keys) > 6 else ''} ({len(keys)})"
        raise ValueError(f"the weights do not fit the evaluation policy "
                         f"{type(policy).__name__}: missing keys {show(missing)}, unexpected "
                         f"keys {show(unexpected)}.{_prefix_hint(missing, unexpected)} Pass the "
                         "state_dict() of the module class policy_factory builds (for "
                         "MixturePolicy: its 'learner.*' entries), not a sub-module's.")
    try:
        policy.load_state_dict(weights, strict=strict)
    except RuntimeError as err:
        raise ValueError(f"the weights do not fit the evaluation policy "
                         f"{type(policy).__name__} (shapes differ? build the policy with the "
                         f"learner's network options): {err}") from err


def snapshot_weights(weights) -> bytes:
    """Detached CPU clones of ``weights``, serialised: the learner may go on training."""
    state = {k: v.detach().to("cpu", copy=True) if isinstance(v, torch.Tensor) else v
             for k, v in _as_mapping(weights).items()}
    buffer = io.BytesIO()
    torch.save(state, buffer)
    return buffer.getvalue()
