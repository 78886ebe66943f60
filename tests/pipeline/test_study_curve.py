"""``curve=false``: a study call that scores no kept weights (a set of records where minutes are
not the question, e.g. a slower host's); the records it makes are complete without a curve."""

import pytest

from pipeline.config.errors import ConfigError
from pipeline.studies import making, records, runner
from pipeline.studies.seed000 import STATIC


def _stubbed(monkeypatch):
    """``make_run`` trains nothing; returns the variants whose curve was scored and the runs
    kept as records."""
    scored, kept = [], []
    monkeypatch.setattr(making, "make_run", lambda *a, **k: {"learner_updates": 1})
    monkeypatch.setattr(making, "score_curve", lambda run, *a, **k: scored.append(run.name))
    monkeypatch.setattr(records, "keep", lambda run, record: kept.append(run.name))
    return scored, kept


@pytest.mark.parametrize("curve", [True, False])
def test_curve_false_scores_no_kept_weights_and_still_keeps_each_record(tmp_path, monkeypatch,
                                                                        curve):
    scored, kept = _stubbed(monkeypatch)
    runner.run_study(STATIC, protocols=("ours",), variants=("mindagger", "expert-mindagger"),
                     seeds=(0,), extra={"budget.minutes": "0", "budget.learner_updates": "5"},
                     results=tmp_path / "results", runs=tmp_path / "runs", curve=curve)
    assert kept == ["mindagger-seed0", "expert-mindagger-seed0"]
    assert scored == (["mindagger-seed0"] if curve else [])  # STATIC's curve: mindagger, dagger


def test_curve_is_a_study_option():
    assert runner.study_options({"curve": "false", "seeds": "0"}) == {"curve": False,
                                                                     "seeds": (0,)}
    with pytest.raises(ConfigError, match=r"curve='no': give true \(score the curve"):
        runner.study_options({"curve": "no"})


def test_records_made_without_a_curve_take_no_call_with_one_nor_the_reverse(tmp_path,
                                                                            monkeypatch):
    scored, kept = _stubbed(monkeypatch)
    kwargs = dict(protocols=("ours",), variants=("dagger",), seeds=(0,),
                  extra={"budget.minutes": "0", "budget.learner_updates": "5"},
                  results=tmp_path / "results", runs=tmp_path / "runs")
    runner.run_study(STATIC, curve=False, **kwargs)
    with pytest.raises(ConfigError, match="made with curve=false.*give curve=false"):
        runner.run_study(STATIC, **kwargs)  # it would train dagger-seed0 again for its curve
    curved = tmp_path / "curved"
    (curved / STATIC.name / "ours" / "dagger-seed0").mkdir(parents=True)
    (curved / STATIC.name / "ours" / "dagger-seed0" / "curve.json").write_text("{}")
    with pytest.raises(ConfigError, match="hold minutes curves: drop curve=false"):
        runner.run_study(STATIC, curve=False, **{**kwargs, "results": curved})
    assert kept == ["dagger-seed0"] and not scored
