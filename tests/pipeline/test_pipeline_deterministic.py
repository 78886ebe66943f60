"""The reproducible mode: ``deterministic=true`` twice with one seed writes the same bytes."""

import hashlib

import numpy as np

import pytest
from tests.helpers.tiny_runs import tiny_config

from pipeline.config.resolve import make_config
from pipeline.config.errors import ConfigError
from pipeline.loops.train import train
from pipeline.runs.rundir import RunDir


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def reproduce(tmp_path, algo, name, **extra):
    config = tiny_config(tmp_path, algo, deterministic="true", run_name=name,
                         **{"eval.every_updates": "6", "eval.video": "false", **extra})
    run = RunDir.create(config)
    train(run)
    return run.path


@pytest.mark.parametrize("algo, extra", [("mindagger", {"nodes": "2", "updates_per_turn": "3"}),
                                         ("dqn", {})])
def test_two_runs_of_one_seed_write_identical_metrics_and_data(tmp_path, algo, extra):
    first = reproduce(tmp_path, algo, "a", **extra)
    again = reproduce(tmp_path, algo, "b", **extra)
    rows = (first / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 3  # header, two evaluations on the update count, the final one
    assert "wall_seconds" not in rows[0] and "success_lo" in rows[0]
    assert digest(first / "metrics.csv") == digest(again / "metrics.csv")
    if algo == "mindagger":  # every stored column of the dataset, byte for byte
        columns = sorted(p.relative_to(first) for p in (first / "dataset").rglob("*.memmap"))
        assert columns
        assert all(digest(first / c) == digest(again / c) for c in columns)
    other = reproduce(tmp_path, algo, "c", seed="1", **extra)
    assert digest(other / "metrics.csv") != digest(first / "metrics.csv")  # the seed matters


def test_reproducible_mode_refuses_a_clock_budget():
    with pytest.raises(ConfigError, match="budget.minutes.*minutes=0"):
        make_config("mindagger", {"deterministic": "true", "minutes": "5"})


def test_nodes_stop_collecting_after_their_share_of_the_budget(tmp_path):
    from pipeline.runs.files import read_metrics

    path = reproduce(tmp_path, "mindagger", "share", **{"nodes.collect_fraction": "0.5",
                                                         "learner_updates": "24",
                                                         "updates_per_turn": "2", "time_limit": "2"})
    m = read_metrics(path / "metrics.csv")  # rows at 6, 12, 18, 24 updates and the final one
    seen = list(m["states_seen"])
    assert seen[0] < seen[1]  # collecting during the first half of the budget
    assert seen[2] == seen[3] == seen[-1]  # after update 12 the dataset stays as it is
    assert m["learner_updates"][-1] == 24  # ...and the learner trains on it to the end


def test_rows_say_what_the_dataset_holds(tmp_path):
    from pipeline.runs.files import read_metrics

    path = reproduce(tmp_path, "mindagger", "held", nodes="2", updates_per_turn="2",
                     time_limit="2")
    m = read_metrics(path / "metrics.csv")
    shares = [m[f"label_{n}"] for n in ("forward", "reverse", "turn_left", "turn_right")]
    assert abs(sum(s[-1] for s in shares) - 1.0) < 1e-9  # the labels of every stored state
    for node in (0, 1):  # MinDagger keeps the states where learner and pi_t disagree
        rates = m[f"keep_rate_node{node}"]
        rates = rates[~np.isnan(rates)]  # NaN: the node saw nothing since the previous row
        assert len(rates) and ((rates >= 0) & (rates <= 1)).all() and (rates > 0).any()
    assert (path / "figures" / "figure-dataset.png").stat().st_size > 0
