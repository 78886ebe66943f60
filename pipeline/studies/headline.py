"""The README's results table is read from the results pages: each row's "ours" cell is the
``**Headline:** ...`` line of the page its first cell links to. ``make study`` rewrites its
study's row; a docs test checks every row against its page.
"""

from __future__ import annotations

import re
from pathlib import Path

from pipeline.runs.files import write_atomic

#: The page's headline: the paragraph that begins with it (its lines joined).
HEADLINE = re.compile(r"^\*\*Headline:\*\* (.+?)(?:\n\s*\n|\Z)", re.M | re.S)
#: A row of the README's results table: | seed system ([results](link)) | ours | the paper's |
ROW = re.compile(r"^\| (?P<label>[^|]*?) \(\[results\]\((?P<link>[^)]+)\)\) \| (?P<ours>[^|]*) \|"
                 r"(?P<paper>[^|]*)\|$", re.M)


def page_headline(page: Path) -> str:
    """The text of a page's ``**Headline:**`` paragraph, its lines joined ('' when it has
    none)."""
    match = HEADLINE.search(Path(page).read_text()) if Path(page).exists() else None
    return " ".join(match.group(1).split()) if match else ""


def readme_rows(readme: Path) -> list[dict]:
    """Every row of the README's results table: label, link, ours, paper."""
    return [{k: v.strip() for k, v in m.groupdict().items()}
            for m in ROW.finditer(Path(readme).read_text())]


def update_readme(readme: Path, label: str, page: Path) -> bool:
    """Point the row labelled ``label`` at ``page`` with the page's headline. False (README
    unchanged) when the page has no headline or the README no such row."""
    text = page_headline(page)
    if not text or not Path(readme).exists():
        return False
    readme = Path(readme)
    body = readme.read_text()
    link = Path(page).resolve().relative_to(readme.resolve().parent).as_posix()
    for match in ROW.finditer(body):
        if match.group("label").strip() == label:
            row = f"| {label} ([results]({link})) | {text} |{match.group('paper')}|"
            body = body[:match.start()] + row + body[match.end():]
            write_atomic(readme, body.encode())
            return True
    return False
