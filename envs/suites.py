"""Frozen suites of layouts: plain-text data files under version control.

File format (``envs/suites/<name>.txt``)::

    # comments start with '#'
    === <layout name>
    demo: r,c r,c r,c ...        (optional: the stored demonstration, spawn to goal)
    *******
    *S...G*
    *******

A layout block runs from its ``===`` line to the next one. Without a ``demo:`` line the
shortest hazard-free path is used. Suites shipped: ``course-train`` (20 layouts, seed 000's
training set size), ``course-train-200`` (200 more courses from the same generator, for
training that must generalise), ``course-test`` (10, never used for training: seed 000's size),
``course-test-100`` (100 held-out courses, large enough to tell methods apart),
``labmaze-static`` (1) and ``labmaze-test-20`` (20 held-out labmaze layouts, 15x15 to 19x19).
"""

from __future__ import annotations

import functools
from pathlib import Path

from envs.layout import Layout, parse_layout

SUITE_DIR = Path(__file__).with_name("suites")
SUITES = ("course-train", "course-train-200", "course-test", "course-test-100",
          "labmaze-static", "labmaze-test-20")


def suite_path(name: str) -> Path:
    """The file of a shipped suite, or ``name`` itself when it is a path to a suite file."""
    path = Path(name)
    if path.suffix == ".txt" and path.exists():
        return path
    path = SUITE_DIR / f"{name}.txt"
    if not path.exists():
        raise ValueError(f"suite {name!r} is unknown; use one of {', '.join(SUITES)} "
                         "or the path of a suite file")
    return path


def parse_suite(text: str, source: str = "<suite>") -> list[Layout]:
    """Parse the text of a suite file into validated layouts."""
    layouts, name, demo, rows = [], None, None, []

    def flush():
        if name is not None:
            if not rows:
                raise ValueError(f"{source}: layout {name!r} has no rows")
            layouts.append(parse_layout(rows, name=name, demo=demo))

    for number, line in enumerate(text.splitlines(), start=1):
        if line.startswith("#") or (not line.strip() and not rows):
            continue
        if line.startswith("==="):
            flush()
            name, demo, rows = line[3:].strip(), None, []
        elif name is None:
            raise ValueError(f"{source} line {number}: text before the first '=== name' line")
        elif line.startswith("demo:"):
            try:
                demo = [tuple(int(v) for v in step.split(",")) for step in line[5:].split()]
            except ValueError:
                raise ValueError(f"{source} line {number}: demo steps must be 'row,col' pairs "
                                 "separated by spaces") from None
        elif line.strip():
            rows.append(line.rstrip())
    flush()
    if not layouts:
        raise ValueError(f"{source}: no layouts; start each with a '=== name' line")
    return layouts


def load_suite(name: str) -> list[Layout]:
    """Load a shipped suite by name (or a suite file by path): a new list of the (frozen)
    layouts, parsed once per process and file version (its path, size and modification time:
    an edited suite file is read again)."""
    path = suite_path(name)
    stat = path.stat()
    return list(_parsed(str(path.resolve()), str(path), stat.st_size, stat.st_mtime_ns))


@functools.lru_cache(maxsize=64)
def _parsed(path: str, source: str, size: int, mtime_ns: int) -> tuple[Layout, ...]:
    return tuple(parse_suite(Path(path).read_text(), source=source))


def format_suite(layouts: list[Layout], header: str = "") -> str:
    """The text of a suite file holding ``layouts`` with their demonstrations."""
    out = [f"# {line}" for line in header.splitlines()]
    for layout in layouts:
        out.append(f"=== {layout.name}")
        out.append("demo: " + " ".join(f"{r},{c}" for r, c in layout.demo))
        out.extend(layout.rows)
        out.append("")
    return "\n".join(out)
