"""Seed 002's buzz-wire world on the pipeline's side: FENet (:mod:`.fenet`: training, file
format, CLI), the env factory and observation transforms (:mod:`.parts`), and the hooks the
generic stages call (:mod:`.hooks`, :data:`HOOKS`)."""

from pipeline.worlds.buzzwire.hooks import HOOKS

__all__ = ["HOOKS"]
