"""What the TorchRL envs over a task share: numpy observations to a tensordict, reset, step
results and seeding.

A task has ``reset() -> obs``, ``step(...) -> (obs, reward, terminated, truncated, info)`` and
``seed(seed)`` (:class:`envs.core.NavTask`, :class:`envs.buzzwire.task.BuzzTask`); ``flags`` names
the boolean entries of ``info`` that are observed as ``(1,)`` flags.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from envs.gym_common import reset_layout


class TaskEnv(EnvBase):
    """Base of a TorchRL env whose ``self.task`` runs the episodes (batch size ``[]``)."""

    flags: tuple[str, ...] = ()

    def _to_tensordict(self, obs: dict, info: dict) -> TensorDict:
        out = {key: torch.from_numpy(np.asarray(value)) for key, value in obs.items()}
        for name in self.flags:
            out[name] = torch.tensor([bool(info.get(name, False))])
        return TensorDict(out, batch_size=[], device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, options: dict | None = None,
               **kwargs) -> TensorDictBase:
        """A new episode; ``env.reset(options={"layout": i or name})`` drives course ``i`` of
        the suite (as the Gymnasium envs); an unknown keyword or option raises."""
        if kwargs:
            raise TypeError(f"reset() got unexpected keywords {sorted(kwargs)}; it takes "
                            "options={'layout': index or name}")
        layout = reset_layout(options, [getattr(lay, "name", "") for lay in self.task.layouts]
                              ) if options else None
        out = self._to_tensordict(self.task.reset(layout), {})
        false = torch.zeros(1, dtype=torch.bool)
        out.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return out

    def _result(self, obs: dict, reward: float, terminated: bool, truncated: bool,
                info: dict) -> TensorDictBase:
        """The tensordict of one task step."""
        out = self._to_tensordict(obs, info)
        out.update({"reward": torch.tensor([reward], dtype=torch.float32),
                    "done": torch.tensor([terminated or truncated]),
                    "terminated": torch.tensor([terminated]),
                    "truncated": torch.tensor([truncated])})
        return out

    def _set_seed(self, seed: int | None) -> None:
        self.task.seed(seed)
