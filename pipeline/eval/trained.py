"""A trained run, evaluated again from its files: ``python -m pipeline eval`` and
``make compare``'s final evaluation on a held-out suite both go through here."""

from __future__ import annotations

from pipeline.build import networks, parts
from pipeline.worlds import hooks


def evaluate_run(run, video_path=None, records: list | None = None, weights_file=None,
                 on_start=None) -> dict:
    """Drive the ``policy.pt`` of ``run`` (a :class:`pipeline.runs.rundir.RunDir` read with the
    evaluation's options) on its config's test suite and textures; returns the evaluation's
    metrics (:func:`pipeline.eval.session.evaluate_policy`) with ``run``, ``suite`` and
    ``textures``. A ``records`` list receives one row per episode
    (:func:`pipeline.eval.session.episode_record`). ``weights_file``: one of the run's kept
    ``weights/eval-NNN.pt`` instead of its ``policy.pt``. ``on_start(spec)`` is called once the
    weights are loaded, before the env is built (the command line's "evaluating ..." line)."""
    from pipeline.eval.session import evaluate_policy
    from pipeline.eval.spec import evaluation_spec

    hooks(run.config).check_trained(run.config)
    payload = run.load_policy(weights_file)
    network = networks.build_network(payload["network"], payload["network_options"])
    network.load_state_dict(payload["state_dict"])
    weights = parts.PolicyFactory(run.config, "eval").wrap(network).state_dict()
    spec = evaluation_spec(run.config)
    if on_start is not None:
        on_start(spec)
    metrics = evaluate_policy(spec, weights, video_path=video_path, records=records)
    return {"run": str(run.path), "suite": run.config.world.test_suite,
            "textures": parts.test_textures(run.config), **metrics}
