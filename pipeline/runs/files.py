"""The files of a run, written so that a crash or a full disk never leaves half of one:
:func:`write_atomic` (through a temporary file, fsynced, renamed), and the CSV tables —
``metrics.csv`` (one row per evaluation), ``episodes.csv``, a study's tables — appended with
:func:`write_metrics_row` (the header fixed by the first row), replaced whole with
:func:`replace_rows`, repaired after a crash with :func:`repair_csv`, read with
:func:`read_metrics` (a column per key, numbers as arrays)."""

from __future__ import annotations

import csv
import math
import numbers
import os
import sys
from pathlib import Path

import numpy as np


# -- whole files ------------------------------------------------------------------------------------
def write_atomic(path: Path, data: bytes, keep: Path | None = None) -> None:
    """``data`` to ``path`` through ``path.tmp`` (written, fsynced, renamed): a crash or a full
    disk mid-write leaves the old file as it was; ``keep``: where the old file goes first."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if keep is not None and path.exists():
        os.replace(path, keep)
    os.replace(tmp, path)
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)  # the renames themselves survive a power cut
    finally:
        os.close(folder)


def repair_csv(path: Path) -> bool:
    """Drop a half-written last line of ``path`` (no final newline); whether it did."""
    if not path.exists() or path.stat().st_size == 0:
        return False
    with open(path, "rb+") as f:
        f.seek(-1, os.SEEK_END)
        if f.read(1) == b"\n":
            return False
        f.seek(0)
        data = f.read()
        f.truncate(data.rfind(b"\n") + 1)
    print(f"note: dropped the half-written last line of {path}", file=sys.stderr)
    return True



# -- metrics.csv ---------------------------------------------------------------------------
def _cell(key: str, value) -> str:
    if hasattr(value, "item") and getattr(value, "ndim", 0) == 0:
        value = value.item()  # numpy scalars, 0-d tensors
    if isinstance(value, (bool, numbers.Integral)):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, str) and not any(ch in value for ch in ",\n\r\""):
        return value
    raise TypeError(f"metrics column {key!r}: {value!r} is not a number or a plain string "
                    "(no commas, quotes or newlines); log one scalar per column")


def write_metrics_row(path, row: dict) -> None:
    """Append ``row`` to the CSV at ``path``; the first row writes the header (its key order).

    Every later row must have exactly the header's keys (any order): a row with missing or
    extra keys is refused with ``ValueError`` (write NaN for a metric not measured). Values
    are numbers (Python, numpy or 0-d tensors) or plain strings. One line is appended and
    the file closed per call, so a killed process leaves every finished row readable.
    """
    if not isinstance(row, dict) or not row:
        raise ValueError("a metrics row must be a non-empty dict of column -> value")
    path = Path(path)
    header = _header(path)
    if header is None:
        header = [str(k) for k in row]
    elif set(header) != set(row):
        missing, extra = sorted(set(header) - set(row)), sorted(set(row) - set(header))
        raise ValueError(f"metrics row does not match the header of {path}: missing "
                         f"{missing}, unexpected {extra}; log the same columns on every row "
                         "(NaN for a metric not measured), or start a new file")
    cells = [_cell(k, row[k]) for k in header]
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists() or path.stat().st_size == 0
    with path.open("a", newline="") as f:
        f.write((",".join(header) + "\n" if new else "") + ",".join(cells) + "\n")


def _header(path: Path) -> list[str] | None:
    if not path.exists() or path.stat().st_size == 0:
        return None
    with path.open(newline="") as f:
        return next(csv.reader(f))


def _column(values: list[str]):
    try:
        return np.array([float(v) if v.strip() else math.nan for v in values], dtype=float)
    except ValueError:
        return np.array(values, dtype=object)


def replace_rows(path, rows: list[dict]) -> None:
    """Write ``rows`` (same keys each, :func:`write_metrics_row`'s values) as the CSV at
    ``path``, replacing it whole: a write cut short leaves the old file and a ``.partial``.
    No rows is a ``ValueError`` (a CSV needs a header), and the old file stays."""
    if not rows:
        raise ValueError(f"no rows to write to {path}")
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    partial.unlink(missing_ok=True)
    for row in rows:
        write_metrics_row(partial, row)
    os.replace(partial, path)


def read_metrics(path) -> dict[str, np.ndarray]:
    """Columns of a metrics CSV: float arrays (empty cells are NaN), strings where not numeric.

    A last line cut short (a killed writer) is dropped.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no metrics file at {path}; a run writes runs/<dir>/metrics.csv "
                                "at its first evaluation")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    return {name: _column([r[i] for r in body]) for i, name in enumerate(header)}


