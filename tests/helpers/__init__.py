"""What several test modules share: tiny learners (``tiny_nets``), picklable evaluation
factories (``eval_factories``), the NavTask-driving reference evaluation (``navtask_oracle``)
and tiny run configs (``tiny_runs``). Importable in spawned worker processes, which inherit the
parent's ``sys.path``."""
