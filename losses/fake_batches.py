"""Random TensorDicts shaped like the collectors' output, for tests and benchmarks.

They follow the data contract of ``envs.make_env`` (root keys "pixels" uint8 (H, W, 3),
"depth" float32 (H, W) metres, "velocity" (3,), "expert_action" int64 (), "action" int64 (),
"reward"/"done"/"terminated" under "next" with a trailing 1) plus what this package's
transforms and networks add ("prev_action", "prev_reward", "is_init", LSTM states).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict

from envs.actions import NUM_ACTIONS



def _frames(shape, hw, gen) -> dict:
    h, w = hw
    return {
        "pixels": torch.randint(0, 256, (*shape, h, w, 3), dtype=torch.uint8, generator=gen),
        "depth": torch.rand(*shape, h, w, generator=gen) * 8.0,
        "position": torch.rand(*shape, 2, generator=gen),
        "heading": torch.rand(*shape, 1, generator=gen),
        "velocity": torch.randn(*shape, 3, generator=gen),
        "geodesic_distance": torch.rand(*shape, 1, generator=gen),
        "expert_action": torch.randint(0, NUM_ACTIONS, shape, generator=gen),
        "geodesic_action": torch.randint(0, NUM_ACTIONS, shape, generator=gen),
        "layout_id": torch.zeros(shape, dtype=torch.int64),
    }


def _step_outcome(shape, gen, done_prob: float) -> dict:
    terminated = torch.rand(*shape, 1, generator=gen) < done_prob
    return {
        "reward": torch.randn(*shape, 1, generator=gen),
        "done": terminated.clone(),
        "terminated": terminated,
        "truncated": torch.zeros(*shape, 1, dtype=torch.bool),
        "success": terminated.clone(),
        "death": torch.zeros(*shape, 1, dtype=torch.bool),
    }


def fake_transitions(batch: int, hw=(30, 40), *, seed: int = 0, done_prob: float = 0.1) -> TensorDict:
    """A replay-buffer sample ``[batch]`` of transitions with ("next", ...) observations.

    Also carries the mixture policy's "learner_action" and "logits".
    """
    gen = torch.Generator().manual_seed(seed)
    shape = (batch,)
    td = TensorDict(_frames(shape, hw, gen), batch_size=shape)
    td["action"] = torch.randint(0, NUM_ACTIONS, shape, generator=gen)
    td["learner_action"] = torch.randint(0, NUM_ACTIONS, shape, generator=gen)
    td["logits"] = torch.randn(*shape, NUM_ACTIONS, generator=gen)
    nxt = TensorDict({**_frames(shape, hw, gen), **_step_outcome(shape, gen, done_prob)}, batch_size=shape)
    td["next"] = nxt
    return td


def _lstm_states(shape, sizes: dict[str, int]) -> dict:
    out = {}
    for name, hidden in sizes.items():
        out[f"{name}_h"] = torch.zeros(*shape, 1, hidden)
        out[f"{name}_c"] = torch.zeros(*shape, 1, hidden)
    return out


def fake_sequences(
    batch: int, steps: int, hw=(32, 32), *, lstm_sizes: dict[str, int] | None = None, seed: int = 0,
) -> TensorDict:
    """An on-policy rollout ``[batch, steps]`` (time last) for the recurrent network.

    Episodes start at t=0 ("is_init"); stored hidden states are zeros (as the primers
    write on reset); "action_log_prob" is that of a uniform policy.
    """
    lstm_sizes = lstm_sizes or {"lstm1": 64, "lstm2": 256}
    gen = torch.Generator().manual_seed(seed)
    shape = (batch, steps)
    root = _frames(shape, hw, gen)
    root.update(_lstm_states(shape, lstm_sizes))
    is_init = torch.zeros(*shape, 1, dtype=torch.bool)
    is_init[:, 0] = True
    action = torch.randint(0, NUM_ACTIONS, shape, generator=gen)
    prev_action = torch.cat([torch.full((batch, 1), -1), action[:, :-1]], 1)
    outcome = _step_outcome(shape, gen, done_prob=0.0)
    prev_reward = torch.cat([torch.zeros(batch, 1, 1), outcome["reward"][:, :-1]], 1)
    root.update(is_init=is_init, action=action, prev_action=prev_action, prev_reward=prev_reward,
                action_log_prob=torch.full(shape, -float(torch.log(torch.tensor(float(NUM_ACTIONS))))))
    nxt = _frames(shape, hw, gen)
    nxt.update(outcome)
    nxt.update(_lstm_states(shape, lstm_sizes))
    nxt.update(is_init=torch.zeros(*shape, 1, dtype=torch.bool), prev_action=action.clone(),
               prev_reward=outcome["reward"].clone())
    td = TensorDict(root, batch_size=shape)
    td["next"] = TensorDict(nxt, batch_size=shape)
    td.refine_names(..., "time")
    return td
