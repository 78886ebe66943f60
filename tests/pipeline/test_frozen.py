"""What a release must keep: every preset's resolved options, and a run directory made by
mindagger 0.1.0 (``tests/fixtures/run-0.1.0-mindagger``: a tiny MinDagger run, 20 learner
updates, 16x32 pixels, a 400-state dataset) opening, resuming, evaluating and loading unchanged.

``tests/fixtures/presets-0.1.0.json`` was written by 0.1.0's own ``make_config`` (every
``ALGO=``, and each maze imitation preset with ``world.textures=random``), before the modules
moved; a difference here is a behaviour change, not a refactoring. Its keys are 0.1.0's: an
option renamed since (:data:`pipeline.config.renamed.RENAMED`) compares under its new name.
"""

import json
import shutil
from pathlib import Path

import pytest
import torch

from pipeline import ALGORITHMS, RunDir, load_agent, make_config, train
from pipeline.build import networks
from pipeline.config.reopening import ABSENT_MEANS
from pipeline.config.renamed import RENAMED
from pipeline.runs.files import read_metrics

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
FROZEN = json.loads((FIXTURES / "presets-0.1.0.json").read_text())


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        out.update(_flat(value, f"{prefix}{key}.") if isinstance(value, dict)
                   else {prefix + key: value})
    return out


def _renamed(flat: dict) -> dict:
    """0.1.0's keys under today's names (the values untouched)."""
    return {RENAMED.get(key, key): value for key, value in flat.items()}


def _resolved(name: str) -> dict:
    """The options of a frozen preset name (``algo`` or ``algo textures=random``), as JSON."""
    algo, _, textures = name.partition(" textures=")
    config = make_config(algo, {"world.textures": textures} if textures else {})
    return _flat(json.loads(config.to_json()))


def test_the_frozen_presets_name_every_algorithm():
    assert {name.split(" ")[0] for name in FROZEN} == set(ALGORITHMS)


@pytest.mark.parametrize("name", sorted(FROZEN))
def test_every_preset_resolves_as_it_did(name):
    now, then = _resolved(name), _renamed(_flat(FROZEN[name]))
    # an option added since is absent there: it must default to the behaviour 0.1.0 had
    then = {**{k: ABSENT_MEANS[k] for k in now.keys() - then.keys() if k in ABSENT_MEANS}, **then}
    changed = sorted(k for k in now.keys() | then.keys() if now.get(k, "?") != then.get(k, "?"))
    assert not changed, f"{name}: " + ", ".join(
        f"{k}: {then.get(k, 'absent')!r} -> {now.get(k, 'absent')!r}" for k in changed)


@pytest.fixture
def old_run(tmp_path):
    """A copy of the 0.1.0 run directory (resuming writes into it)."""
    path = tmp_path / "run-0.1.0-mindagger"
    shutil.copytree(FIXTURES / path.name, path)
    return path


def test_a_run_of_0_1_0_resumes_with_its_weights_counters_and_dataset(old_run):
    saved = torch.load(old_run / "checkpoints" / "last.pt", weights_only=True)
    state = json.loads((old_run / "dataset" / "state.json").read_text())
    assert saved["counters"]["learner_updates"] == 20 and state["length"] == 121
    assert "family" in saved and "loop_state" not in saved  # 0.1.0's key of the loop's state
    run = RunDir.resume(old_run, {"learner_updates": "24", "eval.layouts": "1"})
    saved_config = _renamed(_flat(json.loads((FIXTURES / old_run.name / "config.json")
                                             .read_text())))
    reopened = _flat(json.loads(run.config.to_json()))
    assert {k: v for k, v in reopened.items() if k.split(".")[0] not in ("budget", "eval")} == \
        {k: v for k, v in saved_config.items() if k.split(".")[0] not in ("budget", "eval")}
    resumed = run.load_checkpoint()
    assert all(torch.equal(resumed["policy"][k], v) for k, v in saved["policy"].items())
    out = train(run)
    assert out["learner_updates"] == 24
    assert out["states_seen"] >= state["states_seen"][0]  # the old dataset was reopened
    rows = read_metrics(old_run / "metrics.csv")  # the old row kept, the count went on from 20
    assert rows["evaluation"].tolist() == [0, 1] and rows["learner_updates"].tolist() == [20, 24]
    after = torch.load(old_run / "checkpoints" / "last.pt", weights_only=True)
    assert after["loop_state"]["schedule"]["name"] == saved["family"]["schedule"]["name"]
    after = after["policy"]
    fresh = {k: v for k, v in networks.build_network(*networks.network_spec(run.config))
             .state_dict().items()}
    weights = [k for k, v in saved["policy"].items() if v.is_floating_point() and v.dim() > 1]
    moved = sum(float((after[k] - saved["policy"][k]).norm()) for k in weights)
    apart = sum(float((fresh[k] - saved["policy"][k]).norm()) for k in weights)
    assert 0 < moved < 0.2 * apart, "four updates on from the old weights, not from fresh ones"


def test_a_run_of_0_1_0_evaluates_and_drives_from_its_policy_file(old_run, capsys):
    import gymnasium

    import envs  # noqa: F401  (registers mindagger/Course-v0)
    from pipeline.__main__ import main

    assert main(["eval", f"RUN={old_run}", "episodes=1", "layouts=1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["episodes"] == 1 and 0.0 <= report["success"] <= 1.0
    agent = load_agent(old_run)
    env = gymnasium.make("mindagger/Course-v0", suite="course-test", image_size=(16, 32),
                         crop_bottom=True, depth=False, time_limit=5.0)
    obs, info = env.reset(seed=0)
    agent.reset()
    actions = set()
    for _ in range(5):
        action = agent.act({**obs, "heading": info["heading"]})
        actions.add(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert actions <= set(range(4))
