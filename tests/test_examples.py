"""The outside-learner examples (examples/, docs/outside.md) end to end at a tiny budget: a
36x64 view, 3 s episodes, a few steps of training, the scoring on the first layouts of
``course-test``; each run as a reader types it (a subprocess from the repository root), its
results written to a temporary folder, not to docs/results."""

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--image-size", "72", "64", "--time-limit", "3", "--n-envs", "2",
        "--eval-suite", "course-test"]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")]), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _run(script: str, *args) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, f"examples/{script}", *args], cwd=ROOT, env=_env(),
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    return result


def _scored(results: Path, name: str, episodes: int) -> dict:
    """The results JSON of ``name``: both scorings drove ``episodes`` episodes; the table page
    next to the folder has its row, success as k/n with its interval."""
    record = json.loads((results / f"{name}.json").read_text())
    for key in ("plain", "no_reversal"):
        metrics = record["scores"][key]
        assert metrics["episodes"] == episodes and metrics["suite"] == "course-test"
        assert 0 <= metrics["success_lo"] <= metrics["success"] <= metrics["success_hi"] <= 1
    page = (results.parent / "outside-learners.md").read_text()
    row = next(line for line in page.splitlines() if line.startswith(f"| {name}"))
    assert f"/{episodes} (" in row and "%)" in row
    return record


def _acts(policy) -> int:
    """One action of a loaded SB3 policy or model on a 36x64 frame (the view it trained on)."""
    assert policy.observation_space.shape == (3, 36, 64)
    action, _ = policy.predict(np.zeros((36, 64, 3), np.uint8), deterministic=True)
    assert int(action) in range(4)
    return int(action)


def test_sb3_ppo_trains_saves_and_scores(tmp_path):
    from stable_baselines3 import PPO

    _run("sb3_ppo.py", *TINY, "--eval-layouts", "2", "--vec", "dummy", "--n-steps", "32",
         "--timesteps", "64", "--out", str(tmp_path / "ppo"),
         "--results", str(tmp_path / "outside"))
    record = _scored(tmp_path / "outside", "sb3-ppo", episodes=2)
    assert record["frames"] == 64 and record["stopped"] == "timesteps"
    assert record["view"] == "36x64" and record["versions"]["stable-baselines3"]
    _acts(PPO.load(tmp_path / "ppo" / "model.zip", device="cpu"))


def test_imitation_dagger_labels_states_trains_bc_and_scores(tmp_path):
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    _run("imitation_dagger.py", *TINY, "--eval-layouts", "2", "--rounds", "1", "--round-steps",
         "64", "--bc-epochs", "1", "--out", str(tmp_path / "dagger"),
         "--results", str(tmp_path / "outside"))
    record = _scored(tmp_path / "outside", "imitation-dagger", episodes=2)
    assert record["rounds"] == 1 and record["stopped"] == "rounds"
    assert record["states"] >= 64  # the round's expert-labelled transitions, all in BC's data
    with open(tmp_path / "dagger" / "logs" / "progress.csv") as f:
        losses = [row["bc/loss"] for row in csv.DictReader(f) if row.get("bc/loss")]
    assert losses, "BC logged no training batch"
    _acts(ActorCriticCnnPolicy.load(str(tmp_path / "dagger" / "policy.zip"), device="cpu"))


def test_sigterm_saves_the_model_and_score_only_scores_it(tmp_path):
    """SIGTERM mid-training (SubprocVecEnv workers): exit 143 with the model saved and the
    command that scores it printed; that command scores it."""
    out = tmp_path / "ppo"
    args = [*TINY, "--eval-layouts", "1", "--vec", "subproc", "--n-steps", "16", "--minutes", "5",
            "--out", str(out)]
    process = subprocess.Popen([sys.executable, "examples/sb3_ppo.py", *args], cwd=ROOT,
                               env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        for line in process.stdout:
            if line.startswith("training:"):
                break
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:  # it did not stop: end it and its workers
            process.kill()
            process.communicate()
    assert process.returncode == 143, err[-3000:]
    trained = json.loads((out / "train.json").read_text())
    assert trained["stopped"] == "SIGTERM" and trained["frames"] > 0
    again = err.strip().splitlines()[-1].split()
    assert again[:2] == ["python", "examples/sb3_ppo.py"] and again[-1] == "--score-only"
    _run("sb3_ppo.py", *again[2:], "--results", str(tmp_path / "outside"))
    record = _scored(tmp_path / "outside", "sb3-ppo", episodes=1)
    assert record["stopped"] == "SIGTERM" and record["scored_by"].endswith("outside")


def test_score_run_scores_one_of_our_runs(tmp_path):
    run = ROOT / "tests" / "fixtures" / "run-0.1.0-mindagger"
    _run("score_run.py", str(run), "--eval-suite", "course-test", "--eval-layouts", "2",
         "--name", "ours-fixture", "--results", str(tmp_path / "outside"))
    record = _scored(tmp_path / "outside", "ours-fixture", episodes=2)
    assert record["algo"] == "mindagger" and record["states"] == 121  # its metrics.csv
    assert record["agent_no_reversal"] is True
