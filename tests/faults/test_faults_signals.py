"""Stop when asked: Ctrl-C (SIGINT to the whole process group, as a terminal sends it) and
SIGTERM (to the trainer alone, as a scheduler or ``timeout`` sends it) end a run of each family
within 10 s with 130 / 143, leave no process of the run behind, and the run resumes with its
counters and its dataset; a second Ctrl-C during the shutdown still leaves a resumable run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.helpers.tiny_runs import COMMON, FAMILY

pytestmark = pytest.mark.serial  # each asserts a deadline

#: Seconds a stop may take, from the signal to the exit of the trainer.
DEADLINE = 10.0


def _start(tmp_path: Path, algo: str, name: str) -> subprocess.Popen:
    family = {"ppo": "ac", "dqn": "dqn"}.get(algo, "imitation")
    options = {**COMMON, **FAMILY[family], "minutes": "3", "runs_dir": str(tmp_path),
               "run_name": name, "eval.every_minutes": "0.05", "eval.video": "false"}
    argv = [sys.executable, "-m", "pipeline", "train", "--algo", algo,
            *[f"{k}={v}" for k, v in options.items()]]
    return subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,  # its own group, as in a terminal
                            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})


def _training(run: Path, process: subprocess.Popen, timeout: float = 120.0) -> None:
    """Until the run has trained and evaluated once (a metrics row), with its nodes up."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        metrics = run / "metrics.csv"
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 2:
            return
        assert process.poll() is None, process.communicate()[1][-3000:]
        time.sleep(0.2)
    raise AssertionError(f"{run} wrote no metrics row in {timeout} s")


def _stopped(process: subprocess.Popen, send) -> tuple[int, float, str]:
    start = time.monotonic()
    send()
    try:
        _, err = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        raise AssertionError("the run did not stop within 60 s of the signal") from None
    return process.returncode, time.monotonic() - start, err


def _catching(process: subprocess.Popen, signum: int, timeout: float = 60.0) -> None:
    """Wait until ``process`` has installed its own handler for ``signum`` (the caught-signal
    mask in ``/proc/<pid>/status``): a fixed sleep is too short where imports are slow."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and process.poll() is None:
        status = Path(f"/proc/{process.pid}/status").read_text()
        caught = int(next(x for x in status.splitlines() if x.startswith("SigCgt:")).split()[1], 16)
        if caught >> (signum - 1) & 1:
            return
        time.sleep(0.2)
    raise AssertionError(f"the process installed no {signal.Signals(signum).name} handler "
                         f"within {timeout:.0f} s: {process.poll()=}")


def _group_gone(pgid: int, grace: float = 5.0) -> list[str]:
    """The processes still in the run's group after ``grace`` seconds (none expected)."""
    end = time.monotonic() + grace
    while True:
        left = subprocess.run(["pgrep", "-g", str(pgid)], capture_output=True,
                              text=True).stdout.split()
        if not left or time.monotonic() > end:
            return left
        time.sleep(0.2)


def _counters(run: Path) -> dict:
    return torch.load(run / "checkpoints" / "last.pt", weights_only=True)["counters"]


def _resumes(run: Path, updates: int, *extra: str) -> dict:
    from pipeline.__main__ import main

    before = _counters(run)
    assert main(["train", f"RUN={run}", f"learner_updates={before['learner_updates'] + updates}",
                 *extra]) == 0
    after = _counters(run)
    assert after["learner_updates"] == before["learner_updates"] + updates
    for key in ("agent_runs", "frames", "evaluations"):
        assert after.get(key, 0) >= before.get(key, 0), key
    return before


@pytest.mark.parametrize("how", ["group-SIGINT", "trainer-SIGTERM"])
@pytest.mark.parametrize("algo", ["mindagger", "ppo"])  # the imitation and the RL family
def test_a_signal_stops_a_run_in_seconds_and_it_resumes_where_it_stopped(tmp_path, algo, how):
    process = _start(tmp_path, algo, algo)
    run = tmp_path / algo
    _training(run, process)
    send = ((lambda: os.killpg(process.pid, signal.SIGINT)) if how == "group-SIGINT"
            else (lambda: os.kill(process.pid, signal.SIGTERM)))
    rc, seconds, err = _stopped(process, send)
    expected = 130 if how == "group-SIGINT" else 143
    assert rc == expected and seconds < DEADLINE, (rc, seconds, err[-3000:])
    assert "Traceback" not in err, err[-3000:]
    name = "SIGINT" if expected == 130 else "SIGTERM"
    assert f"stopped by {name}; resume with: make train RUN={run}" in err.splitlines()[-1]
    assert not _group_gone(process.pid), "processes of the run outlived it"
    if algo == "mindagger":  # the dataset was committed with the checkpoint
        state = json.loads((run / "dataset" / "state.json").read_text())
        before = _resumes(run, 4, "minutes=0")
        assert json.loads((run / "dataset" / "state.json").read_text())["length"] >= state["length"]
        assert before["agent_runs"] >= 1
    else:
        before = _resumes(run, 2, "minutes=0")
        assert before["frames"] > 0


def test_a_second_ctrl_c_during_the_shutdown_stops_at_once_and_the_run_still_resumes(tmp_path):
    process = _start(tmp_path, "mindagger", "twice")
    run = tmp_path / "twice"
    _training(run, process)

    def twice():
        os.killpg(process.pid, signal.SIGINT)
        time.sleep(0.3)
        os.killpg(process.pid, signal.SIGINT)

    rc, seconds, err = _stopped(process, twice)
    assert rc == 130 and seconds < DEADLINE and "Traceback" not in err, (rc, seconds, err[-3000:])
    assert not _group_gone(process.pid)
    _resumes(run, 4, "minutes=0")


def _command(tmp_path: Path, *argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *argv], cwd=tmp_path, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True,
                            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})


def test_an_evaluation_stops_at_the_first_ctrl_c_and_writes_nothing(tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(Path(__file__).resolve().parents[1] / "fixtures" / "run-0.1.0-mindagger", run)
    table = tmp_path / "episodes.csv"
    process = _command(tmp_path, "pipeline", "eval", f"RUN={run}", "suite=course-test-100",
                       "layouts=100", "episodes=5", "video=false", f"episodes_csv={table}")
    lines = iter(process.stderr.readline, "")  # until its weights are loaded (or it ended)
    assert any(line.startswith("evaluating ") for line in lines), process.communicate()[1][-3000:]
    time.sleep(2.0)  # building its env and renderer, or driving
    assert process.poll() is None, process.communicate()[1][-3000:]
    rc, seconds, err = _stopped(process, lambda: os.killpg(process.pid, signal.SIGINT))
    assert rc == 130 and seconds < DEADLINE and "Traceback" not in err, (rc, seconds, err[-3000:])
    assert err.strip().splitlines()[-1] == "stopped by SIGINT"
    assert not table.exists() and not _group_gone(process.pid)


def test_fenet_training_stops_at_sigterm_and_saves_no_half_trained_fenet(tmp_path):
    process = _command(tmp_path, "pipeline.worlds.buzzwire.fenet", f"RUN={tmp_path / 'f'}",
                       "minutes=2", "images=64", "size=16")
    _catching(process, signal.SIGTERM)
    time.sleep(2.0)  # rendering its views or training
    rc, seconds, err = _stopped(process, lambda: os.kill(process.pid, signal.SIGTERM))
    assert rc == 143 and seconds < DEADLINE and "Traceback" not in err, (rc, seconds, err[-3000:])
    assert "stopped by SIGTERM: no FENet saved" in err
    assert not (tmp_path / "f" / "fenet.pt").exists()


def test_a_study_stops_its_current_run_and_starts_no_other(tmp_path):
    options = {**COMMON, **FAMILY["imitation"], "minutes": "2", "eval.every_minutes": "0.05",
               "eval.video": "false", "runs_dir": str(tmp_path), "run_name": "study"}
    process = _command(tmp_path, "pipeline", "compare", "seeds=0", "algos=mindagger,bc",
                       "final_layouts=1", *[f"{k}={v}" for k, v in options.items()])
    first = tmp_path / "study" / "mindagger-seed0"
    _training(first, process)
    rc, seconds, err = _stopped(process, lambda: os.killpg(process.pid, signal.SIGINT))
    assert rc == 130 and seconds < DEADLINE and "Traceback" not in err, (rc, seconds, err[-3000:])
    assert "resume with: the same command" in err.strip().splitlines()[-1]
    assert sorted(p.name for p in (tmp_path / "study").iterdir()) == ["mindagger-seed0"]
    assert (first / "checkpoints" / "last.pt").exists() and not (first / "final-eval.json").exists()
    assert not _group_gone(process.pid)
