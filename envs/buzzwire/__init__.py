"""Seed 002's buzz-wire world: a loop moved along a planar wire without touching it.

* :mod:`envs.buzzwire.wires` -- seeded sine / multisine wires, their geometry, frozen suites.
* :mod:`envs.buzzwire.world` -- the MuJoCo model (wire chain, loop ring, loop camera), hits.
* :mod:`envs.buzzwire.features` -- the 27 actions, the one-hot features, the scripted expert.
* :mod:`envs.buzzwire.task` -- options, episodes, rewards.
* :mod:`envs.buzzwire.interfaces` -- ``mindagger/BuzzWire-v0`` and the TorchRL env
  (``envs.make_env(world="buzzwire", ...)``).
"""

from envs import gl as _gl

_gl.select_backend()
