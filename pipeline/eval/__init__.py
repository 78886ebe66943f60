"""Evaluation: the spec and session that drive a policy through the TorchRL env, the evaluation
process beside the learner, a trained run evaluated again from its files, and ``load_agent``."""
