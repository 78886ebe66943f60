"""A study's minute budget is one budget only on hosts of one speed: the host's speed is
measured before each run trains and recorded with it (the tiny study of test_studies.py checks
that), and a host far from the speed of a protocol's records is refused
(``host_check=false`` overrides) before anything trains."""

import json
import math

import pytest

from pipeline.config.errors import ConfigError
from pipeline.studies import making, runner, speed
from pipeline.studies.seed000 import STATIC

#: One tiny minute-budgeted run of the study (it never trains here: refused, or stubbed).
MINUTES = {"budget.minutes": "0.1", "world.image_size": "16,32", "eval.layouts": "1"}


def _recorded(results, value):
    """A record of `ours` made on a host of speed ``value``."""
    record = results / STATIC.name / "ours" / "dagger-seed0"
    record.mkdir(parents=True)
    part = {"what": "train", "started": "x", "wall_minutes": 1.0}
    part.update({speed.KEY: value} if value else {})
    (record / "host.json").write_text(json.dumps({"parts": [part]}))


def _study(tmp_path, **kwargs):
    return runner.run_study(STATIC, protocols=("ours",), variants=("mindagger",), seeds=(0,),
                            extra=dict(MINUTES), results=tmp_path / "results",
                            runs=tmp_path / "runs", **kwargs)


def test_the_host_speed_is_the_learner_step_on_one_thread():
    import torch

    threads = torch.get_num_threads()
    value = speed.host_speed(seconds=0.3)
    assert math.isfinite(value) and value > 0.5  # a 24x64 step takes well under 2 s
    assert torch.get_num_threads() == threads  # the program's threads are given back


class _SpellyLoss:
    """A step that takes 50 ms, except every fourth: 5 ms (a host slowed in spells)."""

    def __init__(self):
        self.calls = 0

    def __call__(self, batch):
        import time

        import torch

        self.calls += 1
        time.sleep(0.005 if self.calls % 4 == 0 else 0.05)
        return {"loss_nll": torch.zeros((), requires_grad=True)}


class _NoOptimiser:
    def zero_grad(self, set_to_none=True):
        pass

    def step(self):
        pass


def test_the_host_speed_is_its_fastest_step_not_a_spell(monkeypatch):
    monkeypatch.setattr(speed, "reference_step", lambda: (_SpellyLoss(), _NoOptimiser(), None))
    value = speed.host_speed(seconds=0.5)
    assert 50 < value <= 200  # the 5-ms steps, however late a sleep wakes; the median reads 20


def _stubs(monkeypatch, value):
    """The host's speed set to ``value``; ``make_run`` recording its calls instead of training.
    Returns (calls of host_speed, calls of make_run)."""
    measured, trained = [], []
    monkeypatch.setattr(speed, "host_speed", lambda seconds=1.0: measured.append(1) or value)
    monkeypatch.setattr(making, "make_run", lambda *a, **k: trained.append(a[0]) or {})
    return measured, trained


def test_a_host_far_from_the_records_speed_is_refused_before_anything_trains(tmp_path,
                                                                             monkeypatch):
    _recorded(tmp_path / "results", 20.0)
    measured, trained = _stubs(monkeypatch, 11.0)
    with pytest.raises(ConfigError, match=r"11\.0 updates/s.*20\.0 \(median\).*host_check=false"):
        _study(tmp_path)
    assert not trained and not (tmp_path / "runs" / STATIC.name / "ours").exists()
    _study(tmp_path, host_check=False)  # asked to train anyway: it does
    assert len(trained) == 1


def test_a_host_near_the_records_speed_or_a_first_record_trains(tmp_path, monkeypatch):
    measured, trained = _stubs(monkeypatch, 17.0)
    _study(tmp_path)  # nothing recorded yet: this host is the first
    _recorded(tmp_path / "results", 20.0)
    _study(tmp_path)  # 85 % of the records' speed: inside the tolerance
    assert len(trained) == 2 and len(measured) == 2  # measured once per call


def test_a_budget_in_updates_is_not_checked(tmp_path, monkeypatch):
    _recorded(tmp_path / "results", 20.0)
    measured, trained = _stubs(monkeypatch, 5.0)
    runner.run_study(STATIC, protocols=("ours",), variants=("mindagger",), seeds=(0,),
                     extra={**MINUTES, "budget.minutes": "0", "budget.learner_updates": "20"},
                     results=tmp_path / "results", runs=tmp_path / "runs")
    assert len(trained) == 1 and not measured


def test_host_check_is_a_study_option():
    assert runner.study_options({"host_check": "false"}) == {"host_check": False}
    with pytest.raises(ConfigError, match="host_check='maybe'"):
        runner.study_options({"host_check": "maybe"})


def test_records_without_a_speed_refuse_a_host_below_the_studys_floor(tmp_path, monkeypatch):
    import dataclasses

    _recorded(tmp_path / "results", None)  # made before speeds were recorded
    measured, trained = _stubs(monkeypatch, 11.0)
    with pytest.raises(ConfigError, match=r"11\.0 updates/s.*before speeds were recorded.*at "
                                          r"least 21\.5.*host_check=false"):
        _study(tmp_path)  # STATIC's speed-less records were made at 21.5/s or faster
    assert not trained
    measured, trained = _stubs(monkeypatch, 60.0)
    _study(tmp_path)  # faster than the floor: not refused
    assert len(trained) == 1
    ignored = dataclasses.replace(STATIC, unrecorded_speed=0.0)
    measured, trained = _stubs(monkeypatch, 11.0)
    runner.run_study(ignored, protocols=("ours",), variants=("mindagger",), seeds=(0,),
                     extra=dict(MINUTES), results=tmp_path / "results", runs=tmp_path / "runs")
    assert len(trained) == 1  # no floor: this host is the first
