"""Gymnasium registration of the mindagger worlds (run when the `envs` package is imported)."""

from __future__ import annotations

import gymnasium

ENV_IDS = ("mindagger/Course-v0", "mindagger/LabMaze-v0", "mindagger/BuzzWire-v0",
           "mindagger/TargetNav-v0")


def register_envs() -> None:
    """Register `mindagger/Course-v0`, `mindagger/LabMaze-v0`, `mindagger/BuzzWire-v0` and
    `mindagger/TargetNav-v0` (idempotent)."""
    registry = gymnasium.envs.registration.registry
    if "mindagger/Course-v0" not in registry:
        gymnasium.register("mindagger/Course-v0", entry_point="envs.gym_env:NavEnv",
                           kwargs={"world": "course"})
    if "mindagger/LabMaze-v0" not in registry:
        gymnasium.register("mindagger/LabMaze-v0", entry_point="envs.gym_env:NavEnv",
                           kwargs={"world": "labmaze"})
    if "mindagger/BuzzWire-v0" not in registry:
        gymnasium.register("mindagger/BuzzWire-v0",
                           entry_point="envs.buzzwire.interfaces:BuzzWireEnv")
    if "mindagger/TargetNav-v0" not in registry:
        gymnasium.register("mindagger/TargetNav-v0", entry_point="envs.gym_env:NavEnv",
                           kwargs={"world": "target"})
