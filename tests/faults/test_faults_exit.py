"""A stopped command exits 130 even where its KeyboardInterrupt left code that ``exec`` ran
(CPython marks such an interrupt uncaught and a ``python -m`` process would kill itself with
SIGINT, status -2, a wrapper script reading "killed", not "stopped")."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Catches a KeyboardInterrupt raised inside exec'd source, as a dataclass being built would.
MODULE = """
from pipeline.runs import stop
try:
    exec("raise KeyboardInterrupt")
except KeyboardInterrupt:
    pass
stop.exit_with({code})
"""


@pytest.mark.parametrize("code", [130, 143])
def test_a_stop_caught_inside_exec_exits_with_its_code(tmp_path, code):
    (tmp_path / "stopped_inside_exec.py").write_text(MODULE.format(code=code))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path)])}
    done = subprocess.run([sys.executable, "-m", "stopped_inside_exec"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == code, (done.returncode, done.stderr[-2000:])
