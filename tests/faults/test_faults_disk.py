"""Fail-safe disk use: the free-space check before a run, a disk that fills up mid-run
(ENOSPC on a real, small tmpfs), and a resume once space is freed.

The tmpfs needs root, as in CI and the project's container: where it cannot be mounted, the
tests that use it fail with the reason. On a machine without root, set ``MINDAGGER_NO_TMPFS=1``
to skip them instead; pytest's summary counts them and names the reason (``-ra``).
"""

import gc
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tests.helpers.tiny_runs import args_of, one_line

from pipeline.__main__ import main
from pipeline.config.errors import RunStopped
from pipeline.runs.files import write_atomic
from pipeline.runs.rundir import release_lock
from pipeline.runs.safety import stops_on_full_disk


NO_TMPFS = "MINDAGGER_NO_TMPFS"


@pytest.fixture
def small_disk(tmp_path):
    """A 96 MiB tmpfs, unmounted afterwards; fails where it cannot be mounted (root only),
    skips with MINDAGGER_NO_TMPFS=1 (the module docstring)."""
    if os.environ.get(NO_TMPFS) == "1":
        pytest.skip(f"{NO_TMPFS}=1: the tests on a small tmpfs (a full disk) are opted out")
    mount = tmp_path / "disk"
    mount.mkdir()
    try:
        result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96m", "tmpfs", str(mount)],
                                capture_output=True, text=True)
        reason = result.stderr.strip() or f"mount exited with {result.returncode}"
    except OSError as err:  # no mount command
        result, reason = None, str(err)
    if result is None or result.returncode:
        pytest.fail(f"cannot mount a tmpfs at {mount} ({reason}): this test needs root; on a "
                    f"machine without it, set {NO_TMPFS}=1 to skip it", pytrace=False)
    try:
        yield mount
    finally:
        gc.collect()  # memmaps of an in-process run
        if subprocess.run(["umount", str(mount)], capture_output=True).returncode:
            subprocess.run(["umount", "-l", str(mount)], check=True)
        assert f" {mount} " not in Path("/proc/self/mounts").read_text()


def fill(folder: Path) -> Path:
    """Fill ``folder``'s file system to the last byte; the filler file."""
    filler = folder / "filler"
    for chunk in (2**20, 4096, 1):
        try:
            with open(filler, "ab") as f:
                while True:
                    f.write(b"\0" * chunk)
                    f.flush()
        except OSError:
            pass
    return filler


def test_the_store_must_fit_the_free_space_unless_told_to_warn(small_disk, capsys):
    runs = small_disk / "runs"
    argv = args_of("mindagger", runs, "big", **{"replay.capacity": "100000",
                                                "learner_updates": "2"})
    # 824: the frame, the label, the ids and the compass column (2 float32) of the default network
    line = one_line(capsys, main(argv), 2, "replay.capacity=100000", "824 bytes", "MiB free",
                    "is free there", "lower replay.capacity", "replay.disk_check=warn")
    assert str(runs) in line and not runs.exists()  # refused before anything was made
    assert main([*argv, "replay.disk_check=warn"]) == 0
    assert "warning: replay.capacity=100000" in capsys.readouterr().err
    release_lock(runs / "big")


def test_a_full_disk_stops_the_run_with_one_line_and_it_resumes_once_freed(small_disk, capsys):
    run = small_disk / "full"
    argv = args_of("dqn", small_disk, "full", learner_updates="100000", **{
        "eval.every_updates": "3"})  # DQN: the learner also writes its replay memmap
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (run / "checkpoints" / "previous.pt").exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.1)
        filler = fill(small_disk)  # mid-run
        rc, err = proc.wait(timeout=120), proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    lines = [l for l in err.strip().splitlines() if not l.startswith("run directory:")]
    assert rc == 1 and len(lines) == 1, err[-3000:]
    assert lines[0].startswith(f"error: no space left on the device of {run}")
    assert f"RUN={run}" in lines[0] and "last.pt and previous.pt" in lines[0]
    held = {name: torch.load(run / "checkpoints" / name, weights_only=True)  # both intact
            for name in ("last.pt", "previous.pt")}
    updates = held["last.pt"]["counters"]["learner_updates"]
    assert updates > held["previous.pt"]["counters"]["learner_updates"] > 0

    config = (run / "config.json").read_bytes()
    one_line(capsys, main(["train", f"RUN={run}"]), 2, "MiB free", "is free there",
             "replay.disk_check=warn")  # still full: refused before anything is written
    fill(small_disk)  # to the last byte again: the stopped run removed its temporary files
    with pytest.raises(OSError):  # a write that does not fit leaves the old file as it was
        write_atomic(run / "config.json", b"{}")
    assert (run / "config.json").read_bytes() == config
    assert not (run / "config.json.tmp").exists()

    filler.unlink()
    assert main(["train", f"RUN={run}", f"learner_updates={updates + 3}"]) == 0
    again = torch.load(run / "checkpoints" / "last.pt", weights_only=True)
    assert again["counters"]["learner_updates"] == updates + 3
    release_lock(run)


def test_enospc_inside_a_run_becomes_one_stop_naming_the_run(tmp_path):
    with pytest.raises(RunStopped, match=f"no space left on the device of {tmp_path}"):
        with stops_on_full_disk(tmp_path):
            with open("/dev/full", "w") as f:  # a real ENOSPC
                f.write("row\n")
                f.flush()
