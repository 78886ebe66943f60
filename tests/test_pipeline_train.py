"""Smoke tests of the imitation pipeline: one per preset, resume, kill -9, bad options."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from pipeline.__main__ import main
from pipeline.config import IMITATION_ALGOS, ConfigError, make_config
from pipeline.imitation import ImitationTrainer
from pipeline.rundir import RunDir

TINY = {"image_size": "16,32", "nodes": "2", "batch_size": "16", "min_dataset": "16",
        "updates_per_push": "5", "eval_layouts": "1", "eval_every_minutes": "10",
        "progress": "false", "minutes": "0"}


def tiny_run(tmp_path, algo, **extra):
    config = make_config(algo, {**TINY, "runs_dir": str(tmp_path), "run_name": algo,
                                "learner_updates": "20", **extra})
    return RunDir.create(config)


@pytest.mark.parametrize("algo", IMITATION_ALGOS)
def test_preset_trains_evaluates_writes_artefacts_and_resumes(tmp_path, algo):
    run = tiny_run(tmp_path, algo)
    first = ImitationTrainer(run).train()
    assert 0.0 <= first["success"] <= 1.0 and first["learner_updates"] == 20
    for name in ("config.json", "metrics.csv", "checkpoints/last.pt", "dataset/storage"):
        assert (run.path / name).exists(), name
    assert list((run.path / "videos").glob("*.mp4")) and list((run.path / "figures").glob("*.png"))
    assert json.loads((run.path / "config.json").read_text())["algo"] == algo
    state = torch.load(run.checkpoint_path, weights_only=False)
    size = state["dataset_size"]
    assert size > 0
    cosine = 0.5 * (1 + math.cos(math.pi * 19 / 20))  # the last of 20 updates, lr_final 0.1
    assert state["optimiser"]["param_groups"][0]["lr"] == pytest.approx(1e-3 * (0.1 + 0.9 * cosine))

    resumed = RunDir.open(run.path, {"learner_updates": "30"})
    second = ImitationTrainer(resumed).train()
    assert second["learner_updates"] == 30 and second["dataset_size"] >= size
    assert second["agent_runs"] >= first["agent_runs"]
    assert len(run.metrics_csv.read_text().strip().splitlines()) == 3  # header + 2 evaluations


def test_killed_run_resumes_with_its_dataset(tmp_path):
    args = [f"{k}={v}" for k, v in {**TINY, "runs_dir": str(tmp_path), "run_name": "k",
                                     "minutes": "5", "eval_every_minutes": "0.05"}.items()]
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "train", "--algo", "dagger", *args],
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    checkpoint = tmp_path / "k" / "checkpoints" / "last.pt"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _has_states(checkpoint):
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.5)
        time.sleep(1.0)  # kill mid-run, past the first checkpoint
        workers = _children(proc.pid)
        assert workers, "the agent nodes should be running"
        os.kill(proc.pid, signal.SIGKILL)  # the main process only, as a user would
        proc.wait()
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(pid) for pid in workers), "orphaned agent nodes kept running"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    held = torch.load(checkpoint, weights_only=False)
    run = RunDir.open(tmp_path / "k", {"minutes": "0", "learner_updates":
                                       str(held["counters"]["learner_updates"] + 10)})
    trainer = ImitationTrainer(run)
    assert len(trainer.dataset) >= held["dataset_size"] > 0
    result = trainer.train()
    assert result["learner_updates"] == held["counters"]["learner_updates"] + 10


def _children(pid: int) -> list[int]:
    """Worker processes (spawned children of children included) of ``pid``."""
    found, pending = [], [pid]
    while pending:
        parent = pending.pop()
        for task in Path(f"/proc/{parent}/task").glob("*/children"):
            kids = [int(k) for k in task.read_text().split()]
            found += kids
            pending += kids
    return [k for k in found if "spawn_main" in _cmdline(k)]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def _has_states(checkpoint: Path) -> bool:
    try:
        return torch.load(checkpoint, weights_only=False)["dataset_size"] > 0
    except (FileNotFoundError, EOFError, RuntimeError):
        return False


@pytest.mark.parametrize("args, fragment", [
    (["batchsize=3"], "unknown option 'batchsize'"),
    (["batch_size=many"], "batch_size='many': expected int"),
    (["textures=shiny"], "textures='shiny'"),
    (["minutes"], "not key=value"),
])
def test_bad_options_fail_before_any_work(tmp_path, capsys, args, fragment):
    assert main(["train", "--algo", "mindagger", f"runs_dir={tmp_path}", *args]) == 2
    assert fragment in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_resume_refuses_to_change_the_data(tmp_path):
    run = tiny_run(tmp_path, "mindagger")
    with pytest.raises(ConfigError, match="image_size"):
        RunDir.open(run.path, {"image_size": "32,32"})
    with pytest.raises(ConfigError, match="no config.json"):
        RunDir.open(tmp_path / "nowhere")


def test_compare_trains_every_preset_and_writes_table_and_figure(tmp_path):
    from pipeline.compare import compare

    overrides = {**TINY, "runs_dir": str(tmp_path), "run_name": "cmp", "learner_updates": "5"}
    folder = compare(overrides, algos=("mindagger", "dagger"))
    table = (folder / "comparison.md").read_text()
    assert "| mindagger |" in table and "| dagger |" in table
    assert (folder / "comparison.png").stat().st_size > 1000
    assert (folder / "mindagger" / "metrics.csv").exists()
