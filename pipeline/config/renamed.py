"""The option spellings of earlier releases and their current keys."""

#: Options renamed since 0.1.0, old key -> new key: an override with the old key (or its bare
#: leaf) still works until :data:`RENAMED_UNTIL` with a one-line notice on stderr, and a saved
#: ``config.json`` that holds it reopens unchanged (:mod:`pipeline.config.resolve`); ``--help``
#: lists the new keys only.
RENAMED = {"target.mode": "target_net.mode", "target.interval": "target_net.interval",
           "target.tau": "target_net.tau", "optim.optimizer": "optim.optimiser",
           "schedule.trajectories": "schedule.beta_pass_runs",
           **{f"wire.{leaf}": f"buzzwire.{leaf}" for leaf in (
               "features", "fenet", "fenet_minutes", "fenet_images", "fenet_trunk", "reward",
               "noop", "max_steps")}}
RENAMED_UNTIL = "0.3.0"
