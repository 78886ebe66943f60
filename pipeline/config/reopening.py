"""What a saved run's options mean when it is opened again: the options a resumed run (or one
evaluation of a trained run) may change, and the value an option added after the run was made
has for it (:func:`pipeline.config.resolve.reopen_config`)."""

#: Options a resumed run may change (budgets, evaluation and reporting); the rest fix its data.
RESUMABLE = ("budget.minutes", "budget.agent_runs", "budget.frames", "budget.learner_updates",
             "eval.every_minutes", "eval.every_updates", "eval.layouts", "eval.episodes",
             "eval.video", "eval.nice", "eval.epsilon", "eval.keep_weights", "nodes.nice",
             "nodes.stall_seconds", "log.logger", "log.every_updates", "log.progress",
             "optim.threads", "device", "optim.nonfinite", "replay.disk_check", "nodes.restart",
             "ray.address", "ray.num_cpus_per_node", "ray.num_gpus_learner")
#: What an option added after a run was made means for that run's ``config.json``, which
#: does not hold it: the behaviour the run had (never the newer default).
ABSENT_MEANS = {"net.compass": False, "world.spawn_anywhere": 0.0, "net.input_norm": "batch",
                "eval.keep_weights": False}
#: Options ``python -m pipeline eval`` may change for one evaluation of a trained run.
EVAL_OVERRIDES = ("world.test_suite", "world.test_textures", "eval.layouts", "eval.episodes",
                  "eval.video", "eval.greedy", "eval.epsilon", "seed", "device",
                  "buzzwire.features", "buzzwire.fenet", "noise.features", "noise.gaussian_blur",
                  "noise.motion_blur")
