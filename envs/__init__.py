"""mindagger worlds: dm_control-built mazes rendered off-screen, with the training policy pi_t.

Importing this package does two things only: it chooses the off-screen GL backend (see
:mod:`envs.gl`) before dm_control's rendering module is imported, and registers the Gymnasium
ids ``mindagger/Course-v0``, ``mindagger/LabMaze-v0`` and ``mindagger/BuzzWire-v0`` (seed 002's
buzz wire, :mod:`envs.buzzwire`; ``gymnasium.make`` also accepts ``"envs:mindagger/Course-v0"``,
which imports this package first) and ``mindagger/TargetNav-v0`` (seed 001's target-driven
scenes, :mod:`envs.targets`). ``make_env(world="buzzwire", ...)`` builds the buzz wire's
TorchRL env, ``make_env(world="target", ...)`` the targets'.
"""

from envs import gl as _gl
from envs import registration as _registration

_gl.select_backend()
_registration.register_envs()

__all__ = ["make_env", "NavConfig", "parse_layout", "load_suite"]


def __getattr__(name):  # lazy: keep `import envs` light (torch/torchrl load on first use)
    if name == "make_env":
        from envs.torchrl_env import make_env
        return make_env
    if name == "NavConfig":
        from envs.core import NavConfig
        return NavConfig
    if name == "parse_layout":
        from envs.layout import parse_layout
        return parse_layout
    if name == "load_suite":
        from envs.suites import load_suite
        return load_suite
    raise AttributeError(f"module 'envs' has no attribute {name!r}")
