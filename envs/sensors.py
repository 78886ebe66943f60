"""Sensors computed from the world's state: the heading's compass reading.

One function computes the reading in every interface (the Gymnasium env's ``compass=True``, the
TorchRL transform :class:`losses.Compass`, :func:`pipeline.eval.agent.load_agent`), so an
outside learner on the Gymnasium env sees the very numbers our network reads.
"""

from __future__ import annotations

import numpy as np


def compass_reading(heading):
    """(cos, sin) of ``heading`` (a torch tensor, radians, ``(..., 1)``), float32 ``(..., 2)``."""
    import torch  # here: importing the Gymnasium env stays free of torch

    angle = heading.to(torch.float32)
    return torch.cat([torch.cos(angle), torch.sin(angle)], dim=-1)


def compass_array(heading) -> np.ndarray:
    """:func:`compass_reading` of a numpy heading ``(1,)``, as a float32 array ``(2,)``."""
    import torch

    return compass_reading(torch.as_tensor(np.asarray(heading, dtype=np.float32))).numpy()
