"""Every Markdown file of the repository: its ```python examples run as written, the option
keys it names exist, its relative links point to files that exist; the README is a short guide
that shows the two commands and the generated table of algorithms."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP = {".venv", "runs", "node_modules"}


def _markdown_files():
    files = []
    for path in sorted(ROOT.rglob("*.md")):
        parts = path.relative_to(ROOT).parts
        if any(p.startswith(".") or p in SKIP for p in parts[:-1]):
            continue
        files.append(path)
    return files


FILES = _markdown_files()
TEXTS = {p.relative_to(ROOT).as_posix(): p.read_text() for p in FILES}
BLOCKS = [(name, i, block) for name, text in TEXTS.items()
          for i, block in enumerate(re.findall(r"```python\n(.*?)```", text, flags=re.S))]
README = TEXTS["README.md"]
PACKAGES = ("envs", "collectors", "losses", "pipeline")


@pytest.mark.parametrize("name,index,block", BLOCKS, ids=[f"{n}:{i}" for n, i, _ in BLOCKS])
def test_markdown_example_runs(name, index, block, tmp_path):
    script = tmp_path / "example.py"  # a file, as a reader saves it (spawned workers import it)
    script.write_text(block)
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, text=True,
                            capture_output=True, timeout=240)
    assert result.returncode == 0, f"{name} block {index}:\n" + result.stderr[-3000:]


def test_readme_shows_the_two_commands():
    assert "make test" in README and "make train ALGO=mindagger" in README


def test_readme_is_a_short_guide():
    lines = len(README.splitlines())
    assert lines <= 250, f"README.md has {lines} lines; the limit is 250 (move detail to docs/)"


def test_readme_table_of_algorithms_is_the_one_table():
    from pipeline.config.algorithms import markdown_table

    assert markdown_table() in README


@pytest.mark.parametrize("name", sorted(TEXTS))
def test_markdown_option_keys_exist(name):
    from pipeline.config import options
    from pipeline.config.renamed import RENAMED

    text, known = TEXTS[name], set(options.options())
    group = "|".join(options.GROUPS)
    quoted = re.findall(r"`((?:%s)\.[a-z_]+)(?:=[^`]*)?`" % group, text)  # `eval.episodes=8`
    args = re.findall(r"[ \"]((?:%s)\.[a-z_]+)=" % group, " ".join(re.findall(r'ARGS="[^"]*"', text)))
    renamed = {old for old, new in RENAMED.items() if new in text}  # "X is now Y"
    unknown = sorted(k for k in set(quoted) | set(args) if k not in known | renamed)
    assert not unknown, f"{name} names options that do not exist: {unknown}"


@pytest.mark.parametrize("name", sorted(TEXTS))
def test_markdown_relative_links_exist(name):
    base = (ROOT / name).parent
    missing = []
    for target in re.findall(r"\]\(([^)\s]+)\)", TEXTS[name]):  # [text](path), ![alt](path)
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL (https:, mailto:) or an anchor on the same page
        path = target.split("#", 1)[0]
        if not (base / path).exists():
            missing.append(target)
    assert not missing, f"{name} links to files that do not exist: {missing}"


def test_the_module_map_names_every_module():
    """docs/architecture.md's map has one row per module of the four packages."""
    text = TEXTS["docs/architecture.md"]
    modules = sorted(p.relative_to(ROOT).as_posix() for package in PACKAGES
                     for p in (ROOT / package).rglob("*.py"))
    missing = [m for m in modules if f"| `{m}` |" not in text]
    assert not missing, f"docs/architecture.md's module map lacks {missing}"


def test_the_readme_layout_names_every_module():
    """README's layout block: one line per folder (continued on indented lines) naming each of
    its modules."""
    block = README.split("## Layout of the repository", 1)[1].split("```")[1]
    folders, last = {}, None
    for line in block.splitlines():
        if line[:1].strip():
            last, _, rest = line.partition(" ")
            folders[last] = rest
        elif last:
            folders[last] += " " + line
    missing = [f"{p.parent.relative_to(ROOT).as_posix()}/{p.stem}" for package in PACKAGES
               for p in (ROOT / package).rglob("*.py") if p.stem != "__init__"
               and not re.search(rf"\b{p.stem}\b",
                                 folders.get(p.parent.relative_to(ROOT).as_posix() + "/", ""))]
    assert not missing, f"README's layout of the repository lacks {missing}"


@pytest.mark.parametrize("name", sorted(TEXTS))
def test_markdown_names_only_code_that_exists(name):
    """Every `pipeline.x.y` (module or attribute) and every `path/to/file.py` (a glob) a page
    names in backticks is there; measured results name the code of their day and are left out."""
    import glob
    import importlib
    import warnings

    if name.startswith("docs/results/") or name == "CHANGELOG.md":
        return
    text, missing = TEXTS[name], []
    for dotted in set(re.findall(r"`((?:pipeline|envs|collectors|losses)(?:\.\w+)+)", text)):
        parts = dotted.split(".")
        for i in range(len(parts), 0, -1):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    obj = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            try:
                for attr in parts[i:]:
                    obj = getattr(obj, attr)
            except AttributeError:
                missing.append(dotted)
            break
        else:
            missing.append(dotted)
    for path in set(re.findall(r"`((?:pipeline|envs|collectors|losses|tests|benchmarks)/[\w/*.-]*\.py)", text)):
        if not glob.glob(str(ROOT / path)):
            missing.append(path)
    assert not missing, f"{name} names code that does not exist: {sorted(missing)}"


def test_the_outside_page_lists_each_presets_gymnasium_options():
    from pipeline.interop.presets import TABLE_MARKS, preset_table

    text = TEXTS["docs/outside.md"]
    table = text.split(TABLE_MARKS[0])[1].split(TABLE_MARKS[1])[0].strip()
    assert table == preset_table(), ("docs/outside.md's preset table is stale: regenerate it with "
                                     "python -c 'from pipeline.interop.presets import "
                                     "write_preset_table; write_preset_table()'")
