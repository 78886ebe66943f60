"""The worlds' own pipeline code, reached through one table: :data:`WORLDS` maps the
``world`` of an algorithm row (:class:`pipeline.config.algorithms.Algorithm`) to its
:class:`~pipeline.worlds.hooks.WorldHooks`; a world absent from it needs none (the mazes, the
target scenes). Generic modules call :func:`hooks`, never a world's module; a world's package
imports only ``pipeline.config``, ``pipeline.runs.files``, ``pipeline.runs.stop``, ``envs`` and
``losses``."""

from __future__ import annotations

from pipeline.config.algorithms import algorithm
from pipeline.worlds import buzzwire
from pipeline.worlds.hooks import WorldHooks

#: world name -> its hooks.
WORLDS = {"buzzwire": buzzwire.HOOKS}

_NONE = WorldHooks()


def hooks(config) -> WorldHooks:
    """The hooks of ``config``'s world (its algorithm's row)."""
    return WORLDS.get(algorithm(config.algo).world, _NONE)
