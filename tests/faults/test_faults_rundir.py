"""Fail-safe run directories: damaged, foreign and crafted files; one process per run; paths
that stay inside ``runs_dir``; a broken GL set-up; non-finite losses and weights.

Every fault ends the command with one line on stderr: exit status 2 where nothing was started
or changed, 1 where a run stopped safely mid-way (it resumes from its last checkpoint).
"""

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from tests.helpers.tiny_runs import COMMON, FAMILY, args_of, one_line, tiny_config

from collectors.dataset import dataset_runs, make_dataset
from pipeline.__main__ import main
from pipeline.build import parts
from pipeline.runs.files import read_metrics
from pipeline.runs.rundir import RunDir, release_lock


class Crafted:
    """A pickle that would create ``path`` when loaded (if anything unpickled code)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_run_names_the_directory_to_resume_and_the_old_resume_flag_still_works(tmp_path, capsys):
    missing = tmp_path / "nothing-here"
    one_line(capsys, main(["train", f"RUN={missing}"]), 2, f"RUN={missing}", "no run there",
             "log.run_name")
    rc = main(["train", "--resume", str(missing)])  # 0.1.0's spelling: the same, with a note
    err = capsys.readouterr().err
    assert rc == 2 and "note: argument --resume DIR is now RUN=DIR" in err and "no run there" in err
    assert not missing.exists()  # nothing was created


# -- damaged, foreign and crafted files ----------------------------------------------------------
def test_damaged_foreign_and_crafted_files_end_with_one_line_naming_them(tmp_path, capsys):
    run = RunDir.create(tiny_config(tmp_path, "mindagger"))
    resume = ["train", f"RUN={run.path}"]
    for name, text, said in (("empty", "", "not valid JSON"), ("list", "[1, 2]", "no known algo"),
                             ("half", '{"algo": "ppo", "se', "not valid JSON")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.json").write_text(text)
        one_line(capsys, main(["train", f"RUN={tmp_path / name}"]), 2, "config.json", said)

    rc = main(["train", "--algo", "dqn", f"RUN={run.path}"])
    one_line(capsys, rc, 2, "config.json", "--algo mindagger, not --algo dqn", "drop --algo")

    whole = run.path / "whole.pt"
    torch.save({"policy": {"w": torch.zeros(1000)}, "optimiser": {}, "counters": {},
                "loop_state": {}}, whole)
    run.checkpoint_path.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    one_line(capsys, main(resume), 2, "last.pt", "cannot be loaded", "previous.pt")  # in train()
    torch.save({"weights": torch.zeros(3)}, run.checkpoint_path)
    one_line(capsys, main(resume), 2, "last.pt", "not a mindagger checkpoint")
    torch.save({"policy": {"w": torch.zeros(3)}, "optimiser": {}, "counters": {},
                "loop_state": {}}, run.checkpoint_path)
    one_line(capsys, main(resume), 2, "last.pt", "does not fit this run's network")

    marker = tmp_path / "created-by-unpickling"
    torch.save({"policy": Crafted(marker)}, run.checkpoint_path)
    one_line(capsys, main(resume), 2, "last.pt", "cannot be loaded")
    torch.save({"format": Crafted(marker)}, run.policy_path)
    one_line(capsys, main(["eval", f"RUN={run.path}"]), 2, "policy.pt", "cannot be loaded")
    assert not marker.exists()
    for table, said in ((tmp_path / "rows.txt", "ending in .csv"),
                        (tmp_path / "no" / "rows.csv", "does not exist; create it")):
        rc = main(["eval", f"RUN={run.path}", f"episodes_csv={table}"])  # refused before driving
        one_line(capsys, rc, 2, "episodes_csv", said)


def test_a_resume_drops_the_half_written_last_line_of_metrics(tmp_path, capsys):
    run = RunDir.create(tiny_config(tmp_path, "ppo"))
    run.metrics_csv.write_text("evaluation,success\n0,0.5\n1,0.")
    (run.path / "episodes.csv").write_text("frames,return\n10,1.0\n")
    RunDir.resume(run.path)
    assert run.metrics_csv.read_text() == "evaluation,success\n0,0.5\n"
    assert (run.path / "episodes.csv").read_text() == "frames,return\n10,1.0\n"  # whole: kept
    assert f"dropped the half-written last line of {run.metrics_csv}" in capsys.readouterr().err


# -- paths, rendering --------------------------------------------------------------------------
def test_a_run_cannot_be_placed_outside_runs_dir(tmp_path, capsys):
    inside = tmp_path / "runs"
    for key, value in (("run_name", "../escaped"), ("run_name", str(tmp_path / "abs")),
                       ("run_name", ".."), ("runs_dir", f"{inside}/../..")):
        extra = {"runs_dir": str(inside), key: value}
        rc = main(["train", "--algo", "ppo", *[f"{k}={v}" for k, v in extra.items()]])
        one_line(capsys, rc, 2, f"log.{key}=")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing made, inside or out


def test_a_broken_gl_set_up_exits_2_before_any_run_directory(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "nosuchbackend"}
    result = subprocess.run([sys.executable, "-m", "pipeline", "train", f"runs_dir={tmp_path}/runs",
                             "minutes=1"], env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr[-3000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "MUJOCO_GL='nosuchbackend'" in lines[0] and "osmesa" in lines[0]
    assert not (tmp_path / "runs").exists()



@pytest.mark.parametrize("algo, store", [("dqn", "replay"), ("mindagger", "dataset")])
def test_a_damaged_store_state_on_resume_is_one_line(tmp_path, capsys, algo, store):
    """A run's dataset (imitation) or replay (DQN) state file, damaged: exit 2 naming it."""
    assert main(args_of(algo, tmp_path, "run")) == 0
    state = tmp_path / "run" / store / "state.json"
    assert len(json.loads(state.read_text())) > 1  # a real state, then cut short
    capsys.readouterr()
    state.write_text(state.read_text()[:20])
    rc = main(["train", f"RUN={tmp_path / 'run'}", "learner_updates=12"])
    one_line(capsys, rc, 2, "resume", "state.json")

# -- one process per run directory -------------------------------------------------------------
def test_one_process_trains_a_run_directory_and_eval_works_beside_it(tmp_path, capsys):
    busy = tmp_path / "busy"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args_of(
        "mindagger", tmp_path, "busy", learner_updates="100000", **{"eval.every_updates": "2"})],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (busy / "policy.pt").exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()[-2000:]
            time.sleep(0.2)
        for argv in (["train", f"RUN={busy}"], args_of("mindagger", tmp_path, "busy")):
            one_line(capsys, main(argv), 2, str(busy), f"in use by process {proc.pid}")
        assert main(["eval", f"RUN={busy}", "episodes=1", "layouts=1", "--json"]) == 0
        assert '"success"' in capsys.readouterr().out and proc.poll() is None
        before = json.loads((busy / "dataset" / "state.json").read_text())
        os.kill(proc.pid, signal.SIGKILL)  # the kernel drops its lock: no stale lock file
        proc.wait()
        run = RunDir.resume(busy)
        release_lock(busy)
        kept_after_kill(run, before)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def kept_after_kill(run, before: dict) -> None:
    """Item 9 on a real run killed by SIGKILL: the reopened dataset holds at least every run
    it had committed before the kill, and every committed row is a rendered frame (never an
    unwritten, all-zero row)."""
    cfg = run.config
    dataset = make_dataset(run.path, cfg.observed_size, capacity=cfg.replay.capacity,
                           **parts.dataset_columns(cfg))
    assert before["length"] > 0 and len(dataset) >= before["length"]
    assert dataset_runs(dataset).sum() >= sum(before["runs"]) > 0
    assert (dataset.column("pixels").flatten(1).sum(1) > 0).all()


def test_runs_started_in_one_second_get_their_own_directories(tmp_path):
    config = tiny_config(tmp_path, "ppo", run_name="")
    paths = [RunDir.create(config).path for _ in range(3)]
    assert len(set(paths)) == 3 and all((p / "config.json").exists() for p in paths)


# -- non-finite losses and weights ----------------------------------------------------------------
def _finite(path) -> bool:
    state = torch.load(path, weights_only=True)
    tensors = [*state["policy"].values()]
    for per_param in state["optimiser"]["state"].values():
        tensors += [v for v in per_param.values() if torch.is_tensor(v)]
    return all(bool(torch.isfinite(t).all()) for t in tensors if t.is_floating_point())


@pytest.mark.parametrize("algo", ["mindagger", "ppo"])
def test_weights_that_overflow_stop_the_run_and_are_never_checkpointed(tmp_path, capsys, algo):
    rc = main(args_of(algo, tmp_path, "lr", lr="1e30", **{"eval.every_updates": "1"}))
    one_line(capsys, rc, 1, "made the weights overflow", "no checkpoint was written", "optim.lr")
    assert not list((tmp_path / "lr" / "checkpoints").iterdir())
    assert not (tmp_path / "lr" / "policy.pt").exists()


def test_nonfinite_batches_stop_the_run_or_are_skipped_and_counted(tmp_path, capsys):
    from collectors.frame_replay import FrameReplay

    assert main(args_of("dqn", tmp_path, "q", **{"eval.every_updates": "3"})) == 0
    run = RunDir.read(tmp_path / "q")
    replay = FrameReplay(run.path / "replay", run.config.observed_size, run.config.replay.capacity)
    rows = torch.tensor([5, 20])  # two bad rows in the stored data
    stored = replay.buffer.storage.get(rows)
    stored["reward"] = torch.full_like(stored["reward"], math.nan)
    replay.buffer.storage.set(rows, stored)
    replay.scalars["reward"][rows] = math.nan
    replay.save()
    capsys.readouterr()

    rc = main(["train", f"RUN={run.path}", "learner_updates=14"])
    one_line(capsys, rc, 1, "non-finite loss", "loss=nan", "before applying it",
             "previous.pt", "optim.nonfinite=skip")
    assert _finite(run.checkpoint_path) and _finite(run.previous_path)

    assert main(["train", f"RUN={run.path}", "learner_updates=14",
                 "optim.nonfinite=skip"]) == 0
    metrics = read_metrics(run.metrics_csv)
    assert metrics["learner_updates"][-1] == 14 and metrics["nonfinite_skips"][-1] > 0
    assert math.isfinite(metrics["train_loss"][-1])  # the skipped batches are not in the means
    assert _finite(run.checkpoint_path)
    release_lock(run.path)


def test_a_new_runs_options_are_resolved_once(tmp_path, monkeypatch, capsys):
    """The command checks a new run's options before it starts the fork server and opens the
    run with that same config (building it costs ~0.5 s on a slow host)."""
    import collectors.start
    import pipeline.__main__ as cli
    import pipeline.loops.train

    built = []
    real = cli.make_config
    monkeypatch.setattr(cli, "make_config", lambda *a, **k: built.append(a) or real(*a, **k))
    monkeypatch.setattr(collectors.start, "prestart", lambda: None)
    monkeypatch.setattr(pipeline.loops.train, "train", lambda run: {"trained": run.path.name})
    rc = main(["train", "--algo", "dagger", f"runs_dir={tmp_path}", "run_name=once"])
    assert rc == 0 and len(built) == 1 and (tmp_path / "once" / "config.json").is_file()
    assert "trained=once" in capsys.readouterr().out
