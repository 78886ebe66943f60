"""Every ```python example in the README runs as it is written."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index, tmp_path):
    script = tmp_path / "example.py"  # a file, as a reader saves it (spawned workers import it)
    script.write_text(BLOCKS[index])
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, text=True,
                            capture_output=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]


def test_readme_shows_the_two_commands():
    text = (ROOT / "README.md").read_text()
    assert "make test" in text and "make train ALGO=mindagger" in text
