"""The mixture policy α·π_t + (1 − α)·π_n of seed 000's Algorithm 1, as a TensorDict module."""

from __future__ import annotations

import copy

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from envs.actions import NUM_ACTIONS, REVERSAL
from collectors.schedules import MinDaggerSchedule, Schedule, policy_entropy

#: Keys the policy writes (``"speed"`` only with ``speed=True``).
OUT_KEYS = ("logits", "probs", "entropy", "learner_action", "action", "expert_used",
            "disagree", "episode_id", "acting_version")


#: The actions ruled out after each action, row ``last_action + 1`` (``-1``: no step yet):
#: turn right (3) after turn left (2), and turn left after turn right.
REVERSAL_MASK = torch.zeros(NUM_ACTIONS + 1, NUM_ACTIONS, dtype=torch.bool)
for _turn, _undo in REVERSAL.items():
    REVERSAL_MASK[_turn + 1, _undo] = True


def forbid_turn_reversal(logits: torch.Tensor, last_action: torch.Tensor) -> torch.Tensor:
    """``logits`` with the turn opposite to ``last_action`` ruled out (set to -inf).

    A turn reversed on the very next step (left then right, or right then left) undoes the
    previous step: a reactive network that does it at two neighbouring headings is stuck in a
    two-step cycle for the rest of the episode. pi_t almost never does it (its forward band of
    +-15 degrees is wider than one 17-degree turn step), so ruling it out removes only the
    cycle. ``last_action``: the action executed before, ``-1`` at the start of a run.
    """
    ruled_out = REVERSAL_MASK.to(logits.device)[last_action.long() + 1]
    return logits.masked_fill(ruled_out, float("-inf"))


class _Hidden:
    """Holds the acting copy of the learner outside ``nn.Module`` registration.

    The weight-sync schemes of TorchRL push every registered parameter of the policy; the
    acting copy must not be one of them, or it would change in the middle of a run.
    """

    def __init__(self):
        self.module: nn.Module | None = None


class MixturePolicy(TensorDictModuleBase):
    """Executes π_t's action with probability α, else the learner's; labels every state.

    Reads ``pixels_key`` and ``"expert_action"`` (π_t's action), and optionally ``"is_init"``
    (a new run starts, from TorchRL's ``InitTracker``), ``"node_id"`` and ``"policy_version"``.
    Writes, with the input's batch shape:

    * ``"logits"``, ``"probs"`` (float, trailing 4) and ``"entropy"`` (nats) of the learner;
    * ``"learner_action"`` — argmax of the logits; ``"action"`` — the action executed;
    * ``"expert_used"`` — ``True`` where π_t's action was executed;
    * ``"disagree"`` — ``learner_action != expert_action`` (what MinDagger keeps);
    * ``"episode_id"`` — the run index ``t`` on this node; ``"acting_version"`` — the policy
      version of the weights that produced the logits (``-1`` when unknown);
    * ``"speed"`` (float, trailing 1, with ``speed=True``) — the learner's softmax probability
      of the executed action (seed 000 §4).

    Run bookkeeping: at the start of each run (``is_init`` true, or the very first call when
    the key is absent) the policy copies the learner's current weights into an acting copy
    used for the whole run (seed 000 Figure 3: a node samples the learner's parameters, then
    runs one maze), records their version, and asks the schedule for this run's α.

    Args:
        learner: the network π_n. Either an ``nn.Module`` called on the pixels tensor (with at
            least one batch dimension; uint8 as stored by the env) and returning logits
            ``(B, n_actions)``, or a ``TensorDictModuleBase`` reading ``pixels_key`` (and any
            other observation, e.g. the siamese network's ``target`` and ``scene_id``) and
            writing ``"logits"``. It is run in eval mode on the acting copy.
        schedule: who drives (:mod:`collectors.schedules`); default MinDagger α = 0.975^t.
        seed: seed of the per-step draws; each node draws from its own generator seeded
            with ``(seed, node_id)``.
        speed: also write ``"speed"`` (for envs made with ``speed_action=True``).
        no_reversal: the learner never takes the turn opposite to the action executed on the
            previous step of the run (see :func:`forbid_turn_reversal`).
        pixels_key: observation key fed to the learner.
        epsilon: share of the learner's steps that take a uniformly random action (among those
            ``no_reversal`` allows) instead of the argmax, drawn from torch's global generator
            (an evaluation seeds it per episode); ``learner_action`` stays the argmax. 0 (the
            default, seed 000's rule) always takes the argmax.
    """

    def __init__(self, learner: nn.Module, schedule: Schedule | None = None, *, seed: int = 0,
                 speed: bool = False, pixels_key: str = "pixels", no_reversal: bool = False,
                 epsilon: float = 0.0):
        super().__init__()
        if not 0.0 <= float(epsilon) <= 1.0:
            raise ValueError(f"epsilon={epsilon} must lie in [0, 1] (a share of the steps)")
        self.epsilon = float(epsilon)
        if not isinstance(learner, nn.Module):
            raise TypeError(f"learner must be an nn.Module mapping pixels to logits, got "
                            f"{type(learner).__name__}.")
        self.learner = learner
        self.schedule = schedule if schedule is not None else MinDaggerSchedule()
        self.seed, self.speed, self.pixels_key = int(seed), bool(speed), pixels_key
        self.no_reversal = bool(no_reversal)
        self._last_action: torch.Tensor | None = None
        extra = [k for k in getattr(learner, "in_keys", []) if k != pixels_key] \
            if isinstance(learner, TensorDictModuleBase) else []
        self.in_keys = [pixels_key, "expert_action", *extra]  # e.g. a siamese net's target
        self.out_keys = list(OUT_KEYS) + (["speed"] if speed else [])
        self._acting = _Hidden()
        self._generator: torch.Generator | None = None
        self._run: tuple[int, float, int] | None = None  # (t, α, acting version)

    def node_copy(self) -> "MixturePolicy":
        """A policy for one more node in this process: the same learner and schedule, its own
        run state (acting copy, draws, last action), as a worker process's copy has."""
        node = copy.copy(self)
        node._acting, node._generator, node._run, node._last_action = _Hidden(), None, None, None
        return node

    # -- run bookkeeping ----------------------------------------------------------------
    @property
    def current_alpha(self) -> float | None:
        """α (or β) of the run in progress in this process, ``None`` before the first run."""
        return None if self._run is None else self._run[1]

    def start_run(self, node: int = 0, version: int = -1) -> None:
        """Snapshot the learner's weights and draw this run's α from the schedule."""
        acting = self._acting.module
        if acting is None:
            acting = self._acting.module = copy.deepcopy(self.learner).requires_grad_(False)
        acting.load_state_dict(self.learner.state_dict())
        acting.eval()
        t, alpha = self.schedule.start_run(node)
        self._run = (t, alpha, int(version))

    def _node_generator(self, node: int) -> torch.Generator:
        if self._generator is None:
            state = np.random.SeedSequence([self.seed, node]).generate_state(2, np.uint64)
            self._generator = torch.Generator().manual_seed(int(state[0] >> np.uint64(1)))
        return self._generator

    # -- forward ------------------------------------------------------------------------
    def _logits(self, tensordict: TensorDictBase) -> torch.Tensor:
        pixels = tensordict.get(self.pixels_key)
        batch = tensordict.batch_size
        flat = pixels.reshape(-1, *pixels.shape[len(batch):])
        acting = self._acting.module
        if isinstance(acting, TensorDictModuleBase):
            logits = acting(tensordict.reshape(-1).select(*acting.in_keys)).get("logits")
        else:
            logits = acting(flat)
        if logits.ndim != 2 or logits.shape[0] != flat.shape[0]:
            raise ValueError(f"The learner returned logits of shape {tuple(logits.shape)} for "
                             f"{flat.shape[0]} states; it must return (batch, n_actions).")
        return logits.reshape(*batch, logits.shape[-1])

    def _start_if_new_run(self, tensordict: TensorDictBase, node: int) -> None:
        is_init = tensordict.get("is_init", None)
        if self._run is None or (is_init is not None and bool(is_init.any())):
            version = tensordict.get("policy_version", None)
            version = -1 if not isinstance(version, torch.Tensor) else int(version.reshape(-1)[0])
            self.start_run(node, version)

    def _allowed_logits(self, logits: torch.Tensor, is_init) -> torch.Tensor:
        """``logits`` with ``no_reversal``'s rule applied: never the opposite of the turn
        executed on the previous step of the same run."""
        if not self.no_reversal:
            return logits
        last = self._last_action
        if last is None or last.shape != logits.shape[:-1]:
            last = torch.full(logits.shape[:-1], -1, dtype=torch.int64)
        if is_init is not None:
            last = torch.where(is_init.reshape(last.shape), torch.full_like(last, -1), last)
        return forbid_turn_reversal(logits, last)

    def _explore(self, action: torch.Tensor, allowed_logits: torch.Tensor) -> torch.Tensor:
        """``action``, except where a draw below ``epsilon`` takes a uniformly random allowed one."""
        if self.epsilon <= 0:
            return action
        random_step = torch.rand(action.shape) < self.epsilon
        allowed = torch.isfinite(allowed_logits).reshape(-1, allowed_logits.shape[-1])
        uniform = torch.multinomial(allowed.float(), 1).reshape(action.shape)
        return torch.where(random_step, uniform, action)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        expert = tensordict.get("expert_action", None)
        if expert is None:
            raise KeyError("MixturePolicy needs 'expert_action' (π_t's label) in its input; "
                           "use an env that provides it (envs.make_env does).")
        node_id = tensordict.get("node_id", None)
        node = 0 if node_id is None else int(node_id.reshape(-1)[0])
        self._start_if_new_run(tensordict, node)
        t, alpha, version = self._run
        logits = self._logits(tensordict)
        probs = logits.softmax(-1)
        allowed = self._allowed_logits(logits, tensordict.get("is_init", None))
        learner_action = allowed.argmax(-1)
        expert = expert.reshape(learner_action.shape).to(learner_action.dtype)
        expert_used = self.schedule.expert_mask(alpha, probs, self._node_generator(node))
        action = torch.where(expert_used, expert, self._explore(learner_action, allowed))
        self._last_action = action.clone()
        out = {"logits": logits, "probs": probs, "entropy": policy_entropy(probs),
               "learner_action": learner_action, "action": action, "expert_used": expert_used,
               "disagree": learner_action != expert,
               "episode_id": torch.full_like(action, t),
               "acting_version": torch.full_like(action, version)}
        if self.speed:
            out["speed"] = probs.gather(-1, action.unsqueeze(-1))
        for key, value in out.items():
            tensordict.set(key, value)
        return tensordict
