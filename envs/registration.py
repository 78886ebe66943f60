"""Gymnasium registration of the mindagger worlds (run when the `envs` package is imported).

The entry points are :mod:`pipeline.interop.presets`' functions, resolved by Gymnasium when an
env is made: they take ``algo=`` (an algorithm preset's training world) besides the env's own
options; without it they build :class:`envs.gym_env.NavEnv` / the buzz wire's env as before.
"""

from __future__ import annotations

import gymnasium

ENV_IDS = ("mindagger/Course-v0", "mindagger/LabMaze-v0", "mindagger/BuzzWire-v0",
           "mindagger/TargetNav-v0")
_ENTRY_POINTS = {"mindagger/Course-v0": "course_env", "mindagger/LabMaze-v0": "labmaze_env",
                 "mindagger/BuzzWire-v0": "buzzwire_env", "mindagger/TargetNav-v0": "target_env"}


def register_envs() -> None:
    """Register `mindagger/Course-v0`, `mindagger/LabMaze-v0`, `mindagger/BuzzWire-v0` and
    `mindagger/TargetNav-v0` (idempotent)."""
    registry = gymnasium.envs.registration.registry
    for env_id, function in _ENTRY_POINTS.items():
        if env_id not in registry:
            gymnasium.register(env_id, entry_point=f"pipeline.interop.presets:{function}")
