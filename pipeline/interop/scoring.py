"""Any policy scored as ``pipeline eval`` scores a run: :func:`evaluate` drives it on a preset's
(or a run's) held-out world with the same seeds, episode order, success rule and Wilson interval
(:func:`envs.outside.evaluate`, the protocol of :mod:`envs.evaluation`)."""

from __future__ import annotations

from pathlib import Path

import torch


def evaluate(policy, algo: str | None = None, *, suite: str | None = None,
             episodes: int | None = None, layouts=None, seed: int | None = None,
             textures: str | None = None, no_reversal: bool = False, config: dict | None = None,
             records: list | None = None, threads: int | None = 1, **env_options) -> dict:
    """Score ``policy`` on the held-out world of ``algo`` (its preset, with pipeline options
    ``config``), or of a run when ``policy`` is a run directory (its agent drives, as
    :func:`pipeline.eval.agent.load_agent` builds it). Unless given, ``suite``, ``textures``,
    ``episodes``, ``layouts`` and ``seed`` are the run's (``world.test_suite``, its test
    textures, ``eval.episodes``, ``eval.layouts``, run seed + 10,000): ``evaluate(run_dir,
    suite="course-test-100")`` gives ``pipeline eval RUN=<run_dir>
    world.test_suite=course-test-100``'s figures. ``env_options`` override the world's (e.g.
    ``obs_keys=("pixels",)``, ``image_size=(96, 64)`` for an outside CNN: a view option draws no
    random number, so the episodes stay those of the run's evaluation). ``threads``: torch's
    threads while it drives (1, as ``pipeline eval`` and the in-training evaluator: a batch-1
    forward gains nothing from a second; None keeps the caller's), restored after. Returns the
    metrics of :func:`envs.evaluation.summarise` with ``suite`` and ``textures``."""
    from envs.outside import evaluate as drive
    from pipeline.eval.spec import EVAL_SEED
    from pipeline.interop.presets import preset_config, world_options

    if isinstance(policy, (str, Path)):
        from pipeline.eval.agent import load_agent
        from pipeline.runs.rundir import RunDir

        if algo is not None or config is not None:
            raise ValueError("evaluate(run_dir, ...): the run's config names the algorithm; "
                             "leave algo= and config= out")
        cfg = RunDir.read(policy).config
        policy = load_agent(policy)
    elif algo is None:
        raise ValueError("evaluate(policy): name the world's preset with algo= (e.g. "
                         "algo='dagger'), or pass a run directory")
    else:
        cfg = preset_config(algo, config)
    options = {**world_options(cfg, evaluation=True), **env_options}
    options["suite"] = suite or options["suite"]
    if textures is not None:
        options["textures"] = textures
    if layouts is None and cfg.eval.layouts:
        layouts = list(range(cfg.eval.layouts))
    before = torch.get_num_threads()
    torch.set_num_threads(threads or before)
    try:
        metrics = drive(policy, layouts=layouts, records=records, no_reversal=no_reversal,
                        seed=cfg.seed + EVAL_SEED if seed is None else seed,
                        episodes=cfg.eval.episodes if episodes is None else episodes, **options)
    finally:
        torch.set_num_threads(before)
    return {"suite": options["suite"], "textures": options.get("textures", ""), **metrics}
