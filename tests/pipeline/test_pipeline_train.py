"""Smoke test per ALGO on the one harness: train, evaluate, checkpoint, resume, ``pipeline
eval``, ``policy.pt`` and ``load_agent``; a kill -9 mid-run; ``make compare``."""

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
from tests.helpers.tiny_runs import (COMMON, FAMILY, UNTRAINED, UPDATES,
                                     agent_matches_policy_file, tiny_config)

from pipeline.build import networks, parts
from pipeline.__main__ import main
from pipeline.eval.agent import load_agent
from pipeline.config.algorithms import ALL, DQN, IMITATION, WIRE
from pipeline.config.resolve import make_config
from pipeline.reporting.seeds import wilson_interval
from pipeline.runs.files import read_metrics
from pipeline.runs.rundir import RunDir
from pipeline.loops.train import train

#: Algorithms whose smoke test also continues a resumed run (one per loop and learner).
CONTINUED = ("mindagger", "dqn", "ppo")


def trainable(state: dict, network) -> dict:
    """The trainable parameters of ``network`` in a state dict (batch-norm buffers left out)."""
    names = {n for n, p in network.named_parameters() if p.requires_grad}
    return {k: v for k, v in state.items() if k in names}


def same_state(a, b) -> bool:
    """``a`` and ``b`` (state dicts, nested dicts and lists of tensors and plain data) are equal:
    the same keys, tensors of the same values."""
    if torch.is_tensor(a) or torch.is_tensor(b):
        return torch.is_tensor(a) and torch.is_tensor(b) and torch.equal(a, b)
    if isinstance(a, dict) and isinstance(b, dict):
        return set(a) == set(b) and all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same_state(x, y) for x, y in zip(a, b))
    return a == b


def interval_of_its_counts(metrics: dict) -> None:
    """``success`` and its interval are those of the row's own counts (the Wilson interval)."""
    k, n = int(metrics["successes"]), int(metrics["episodes"])
    assert n >= 1 and metrics["successes"] == k and metrics["success"] == pytest.approx(k / n)
    assert (metrics["success_lo"], metrics["success_hi"]) == pytest.approx(wilson_interval(k, n))


def policy_file_holds(run, weights: dict) -> None:
    """``policy.pt`` holds ``weights`` (the trained network of ``last.pt``), every tensor."""
    payload = torch.load(run.policy_path, weights_only=True)
    assert set(payload["state_dict"]) == set(weights)
    assert all(torch.equal(payload["state_dict"][k], v) for k, v in weights.items()), \
        "policy.pt does not hold the trained weights of checkpoints/last.pt"


@pytest.mark.parametrize("algo", ALL)
def test_algo_trains_evaluates_resumes_and_drives_from_its_run(tmp_path, algo, capsys):
    config = tiny_config(tmp_path, algo)
    run = RunDir.create(config)
    kind, options = networks.network_spec(config)
    fresh = networks.build_network(kind, options)
    initial = {k: v.clone() for k, v in fresh.state_dict().items()}

    first = train(run)
    updates = 0 if algo in UNTRAINED else UPDATES
    assert first["learner_updates"] == updates
    saved = torch.load(run.checkpoint_path, weights_only=True)
    assert set(saved) == {"policy", "optimiser", "counters", "loop_state"}
    moved = trainable(saved["policy"], fresh)
    assert moved and any(not torch.equal(v, initial[k]) for k, v in moved.items()) \
        != (algo in UNTRAINED), "no trainable parameter moved (or a baseline's did)"
    assert all(torch.isfinite(v).all() for v in saved["policy"].values())
    losses = [v for k, v in first.items() if k.startswith("train_loss")]
    assert (losses and all(math.isfinite(v) for v in losses)) or algo in UNTRAINED
    if algo in UNTRAINED:
        assert first["frames"] >= 64
    interval_of_its_counts(first)
    policy_file_holds(run, saved["policy"])
    for name in ("config.json", "metrics.csv", "policy.pt", "figures"):
        assert (run.path / name).exists(), name
    assert list((run.path / "videos").glob("*.mp4"))
    logged = run.path / "logs" / "train"  # TorchRL CSV logger: options once, scalars per 5 updates
    assert "optim.lr" in (logged / "texts" / "hparams0.txt").read_text()
    if algo not in UNTRAINED:  # no update, no training scalars
        steps = [int(line.split(",")[0]) for line in
                 (logged / "scalars" / "train" / "lr.csv").read_text().split()]
        assert steps and steps == sorted(steps) and all(b - a >= 5 for a, b in zip(steps, steps[1:]))

    fenet = run.path / "fenet.pt"
    if algo == "wire-dqn-ef":  # its own FENet, trained before the budget, with its table
        report = json.loads(fenet.with_suffix(".json").read_text())
        assert set(report["accuracy"]) == {"wire-train", "wire-sine-50", "wire-multisine-50"}
        trained_at = fenet.stat().st_mtime_ns
    # a resume that restores nothing would start from fresh weights and zero counters
    same = RunDir.resume(run.path, {})
    assert train(same)["learner_updates"] == updates
    again = torch.load(run.checkpoint_path, weights_only=True)
    assert all(torch.equal(again["policy"][k], v) for k, v in saved["policy"].items())
    assert again["counters"]["learner_updates"] == updates
    # and the optimiser's moments and step counts: a fresh one would hold none of them
    assert same_state(again["optimiser"], saved["optimiser"]), "the resume lost the optimiser"
    assert bool(saved["optimiser"]["state"]) != (algo in UNTRAINED)
    policy_file_holds(run, again["policy"])
    if algo == "wire-dqn-ef":
        assert fenet.stat().st_mtime_ns == trained_at, "the resumed run trained a new FENet"
    evaluations = [0, 1]
    if algo in CONTINUED:  # and goes on from there
        second = train(RunDir.resume(run.path, {"learner_updates": str(UPDATES + 4)}))
        assert second["learner_updates"] == UPDATES + 4
        assert second["wall_seconds"] >= first["wall_seconds"]
        evaluations.append(2)
        policy_file_holds(run, torch.load(run.checkpoint_path, weights_only=True)["policy"])
        if algo in DQN:  # the replay was reopened and grew; each frame stored once
            assert second["replay_size"] > first["replay_size"]
            assert second["replay_bytes_per_transition"] <= 1.3 * second["frame_bytes"]
    assert read_metrics(run.metrics_csv)["evaluation"].tolist() == evaluations

    capsys.readouterr()
    config_text = (run.path / "config.json").read_text()
    table = tmp_path / "episodes.csv"
    assert main(["eval", f"RUN={run.path}", "episodes=1", f"episodes_csv={table}", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    interval_of_its_counts(report)
    rows = read_metrics(table)  # one row per episode, adding up to the summary
    assert len(rows["success"]) == report["episodes"] and rows["success"].sum() == report["successes"]
    assert (run.path / "config.json").read_text() == config_text  # never rewritten
    agent_matches_policy_file(run, algo)
    if algo in WIRE:
        _agent_drives_the_gymnasium_wire(run)


def _agent_drives_the_gymnasium_wire(run):
    """``load_agent`` acts on plain ``mindagger/BuzzWire-v0`` observations (the camera image
    alone: a wire-dqn-ef agent estimates its features; wire-dqn-gt reads them from
    ``features_obs=True``)."""
    import gymnasium

    gt = run.config.buzzwire.features == "truth"
    env = gymnasium.make("mindagger/BuzzWire-v0", suite="wire-sine-50", features_obs=gt,
                         image_size=tuple(run.config.world.image_size), noop=run.config.buzzwire.noop)
    agent = load_agent(run.path)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        action = agent.act(obs)
        assert env.action_space.contains(action)
        obs, *_ = env.step(action)


def test_evaluation_runs_beside_the_learner(tmp_path):
    """The learner's update counter advances while an evaluation is in flight."""
    config = tiny_config(tmp_path, "mindagger", **{"eval.every_minutes": "0.002",
                                                 "learner_updates": "400", "eval.video": "false",
                                                 "nodes": "1"})
    train(RunDir.create(config))
    metrics = read_metrics(tmp_path / "mindagger" / "metrics.csv")
    assert len(metrics["evaluation"]) >= 2
    assert (metrics["eval_lag_updates"][:-1] > 0).any(), metrics["eval_lag_updates"]


def test_killed_run_resumes_with_its_dataset(tmp_path):
    args = [f"{k}={v}" for k, v in {**COMMON, **FAMILY["imitation"], "runs_dir": str(tmp_path),
                                     "run_name": "k", "minutes": "5",
                                     "eval.every_minutes": "0.05"}.items()]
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
        # wait for their exit (the parent-death signal, or a watcher polling every 0.5 s):
        # no deadline is asserted, the bound only ends the wait for a worker that never exits
        # (60 s: a loaded 2-core machine outside the serial phase delays an exit by seconds)
        deadline = time.monotonic() + 60
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = {pid: _cmdline(pid).replace("\0", " ")[:120] for pid in workers if _alive(pid)}
        assert not left, f"orphaned processes kept running: {left}"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    held = torch.load(checkpoint, weights_only=True)
    target = held["counters"]["learner_updates"] + 10
    run = RunDir.resume(tmp_path / "k", {"minutes": "0", "learner_updates": str(target)})
    result = train(run)
    assert result["learner_updates"] == target
    assert result["dataset_size"] >= held["loop_state"]["dataset_size"] > 0


def _children(pid: int) -> list[int]:
    """Worker processes (spawned, or forked by the fork server; children of children
    included) of ``pid``."""
    found, pending = [], [pid]
    while pending:
        parent = pending.pop()
        for task in Path(f"/proc/{parent}/task").glob("*/children"):
            kids = [int(k) for k in task.read_text().split()]
            found += kids
            pending += kids
    return [k for k in found if "spawn_main" in _cmdline(k) or "forkserver" in _cmdline(k)]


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
        return torch.load(checkpoint, weights_only=True)["loop_state"]["dataset_size"] > 0
    except (FileNotFoundError, EOFError, RuntimeError):
        return False


def test_compare_trains_each_variant_on_each_seed_and_summarises_with_intervals(tmp_path):
    import json

    from pipeline.studies.compare import compare, compare_options

    overrides = {**COMMON, **FAMILY["imitation"], "runs_dir": str(tmp_path), "run_name": "cmp",
                 "learner_updates": "5", "nodes": "1", "eval.video": "false",
                 "deterministic": "true",  # in this process: no workers to start, 4 quick runs
                 "seeds": "0,1", "algos": "mindagger,dagger", "final_layouts": "2"}
    options = compare_options(overrides)
    assert options == {"study": "imitation", "algos": ("mindagger", "dagger"), "seeds": (0, 1),
                       "final_layouts": 2}
    folder = compare(overrides, **options)
    table = (folder / "comparison.md").read_text()
    summary = json.loads((folder / "comparison.json").read_text())
    for algo in ("mindagger", "dagger"):
        assert f"| {algo} |" in table
        assert [r["seed"] for r in summary["variants"][algo]] == [0, 1]
        for seed in (0, 1):
            final = json.loads((folder / f"{algo}-seed{seed}" / "final-eval.json").read_text())
            assert final["suite"] == "course-test-100" and final["episodes"] == 2
            assert (folder / f"{algo}-seed{seed}" / "metrics.csv").exists()
            courses = read_metrics(folder / f"{algo}-seed{seed}" / "final-episodes.csv")
            assert courses["layout"].tolist() == [0, 1]  # the same two courses for every run
            assert courses["success"].sum() == final["successes"]
    assert "states ÷ DAgger's" in table and "/4 (" in table  # 2 seeds x 2 episodes pooled
    assert (folder / "comparison.png").stat().st_size > 1000


def test_compare_again_reuses_finished_runs_evaluates_trained_ones_and_refuses_others(tmp_path,
                                                                                   capsys):
    from pipeline.studies.compare import compare, compare_options
    from pipeline.config.errors import ConfigError

    def overrides(**extra):
        return {**COMMON, **FAMILY["imitation"], "runs_dir": str(tmp_path), "run_name": "cmp",
                "learner_updates": "5", "eval.video": "false", "deterministic": "true",
                "algos": "dagger", "final_layouts": "1", **extra}

    def again(**extra):
        o = overrides(**extra)
        return compare(o, **compare_options(o))

    folder = again()
    run = folder / "dagger-seed0"
    policy_time = (run / "policy.pt").stat().st_mtime_ns
    capsys.readouterr()
    again()  # the same command: nothing is trained again
    assert "dagger-seed0 is done already" in capsys.readouterr().out
    assert (run / "policy.pt").stat().st_mtime_ns == policy_time
    (run / "final-eval.json").unlink()  # cut off after training, before its evaluation
    again()
    assert "dagger-seed0 is trained already, evaluating it" in capsys.readouterr().out
    assert json.loads((run / "final-eval.json").read_text())["episodes"] == 1
    assert (run / "policy.pt").stat().st_mtime_ns == policy_time  # evaluated, not trained
    with pytest.raises(ConfigError, match=r"dagger-seed0 holds a run made with other options "
                                          r"\(optim.batch_size: 16 there, 8 now\)"):
        again(batch_size="8")
    assert (run / "final-eval.json").exists()  # nothing lost


def test_compare_rl_family_runs_ppo_with_and_without_depth_on_the_larger_mazes(tmp_path):
    import json

    from pipeline.studies.compare import compare, compare_options

    overrides = {**COMMON, **FAMILY["ac"], "runs_dir": str(tmp_path), "run_name": "rl",
                 "frames": "64", "eval.video": "false", "deterministic": "true",
                 "study": "rl", "final_layouts": "1"}
    folder = compare(overrides, **compare_options(overrides))
    table = (folder / "comparison.md").read_text()
    assert "| ppo |" in table and "| ppo-no-depth |" in table and "frames to 50%" in table
    for name, depth in (("ppo", 1.0), ("ppo-no-depth", 0.0)):
        config = json.loads((folder / f"{name}-seed0" / "config.json").read_text())
        assert config["loss"]["depth_coef"] == depth
        assert config["world"]["train_suite"] == "labmaze-test-20"
        final = json.loads((folder / f"{name}-seed0" / "final-eval.json").read_text())
        assert final["suite"] == "labmaze-test-20" and final["episodes"] == 2


def test_compare_refuses_bad_lists_before_training(tmp_path):
    from pipeline.studies.compare import compare, compare_options
    from pipeline.config.errors import ConfigError

    with pytest.raises(ConfigError, match="seeds='0,x'"):
        compare_options({"seeds": "0,x"})
    with pytest.raises(ConfigError, match="not in study 'imitation'"):
        compare({"runs_dir": str(tmp_path)}, algos=("mindagger", "ppo"))
    with pytest.raises(ConfigError, match="study='vision'"):
        compare({"runs_dir": str(tmp_path)}, study="vision")
    with pytest.warns(DeprecationWarning, match="study="), \
            pytest.raises(ConfigError, match="study='vision'"):  # the old keyword, until 0.3.0
        compare({"runs_dir": str(tmp_path)}, family="vision")
    assert not any(tmp_path.iterdir())  # nothing was created


def test_compare_takes_family_as_the_old_name_of_study(monkeypatch, capsys):
    """``family=`` (``make compare FAMILY=rl``) is ``study=`` until 0.3.0, with one notice."""
    from pipeline.config import resolve as resolve_module
    from pipeline.studies import compare as compare_module

    monkeypatch.setattr(resolve_module, "_NOTED", set())
    assert compare_module.compare_options({"family": "rl"})["study"] == "rl"
    assert compare_module.compare_options({"family": "rl"})["study"] == "rl"
    assert capsys.readouterr().err == ("note: option family is now study; the old name goes "
                                       "in 0.3.0\n")
    assert compare_module.compare_options({"study": "target"})["study"] == "target"
    with pytest.warns(DeprecationWarning, match="STUDIES"):
        assert compare_module.FAMILIES is compare_module.STUDIES
