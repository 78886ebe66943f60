"""The evaluation of a config: the held-out world, the eval policy and the episodes
(:class:`pipeline.eval.session.EvalSpec`), the same for the evaluation process beside the
learner, ``make eval`` and a study's final evaluation."""

from __future__ import annotations

from pipeline.build import parts
from pipeline.eval.session import EvalSpec

#: Evaluation episodes are seeded from here (+ run seed), apart from the nodes' seeds.
EVAL_SEED = 10_000


def evaluation_spec(cfg):
    """What the evaluation process needs: the held-out world and the eval policy."""
    factory = parts.PolicyFactory(cfg, "eval")
    layouts = list(range(cfg.eval.layouts)) if cfg.eval.layouts else None
    world = parts.world_factory(cfg, cfg.world.test_suite, parts.test_textures(cfg))
    return EvalSpec(env_factory=world,
                    policy_factory=factory, layouts=layouts, episodes=cfg.eval.episodes,
                    seed=cfg.seed + EVAL_SEED, exploration=factory.exploration())
