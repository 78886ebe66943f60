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


def test_readme_table_of_algorithms_is_the_one_table():
    from pipeline.algorithms import markdown_table

    assert markdown_table() in (ROOT / "README.md").read_text()


def test_readme_option_keys_exist():
    from pipeline.options import GROUPS, options

    text, known = (ROOT / "README.md").read_text(), set(options())
    group = "|".join(GROUPS)
    quoted = re.findall(r"`((?:%s)\.[a-z_]+)(?:=[^`]*)?`" % group, text)  # `eval.episodes=8`
    args = re.findall(r"[ \"]((?:%s)\.[a-z_]+)=" % group, " ".join(re.findall(r'ARGS="[^"]*"', text)))
    unknown = sorted(k for k in set(quoted) | set(args) if k not in known)
    assert not unknown, f"the README names options that do not exist: {unknown}"
