"""What a study keeps of each run, beside its results page: the run's own small files
(``config.json``, ``metrics.csv``, the final evaluations, the episodes, the curve) and
``host.json`` (host, commit, and for each part — train, evaluate, curve — its start, wall
minutes, the host's and the run's own CPU minutes and the CPU model). The run directory (its
dataset, checkpoints, kept weights) stays under ``runs/``, outside the repository; the record
is what a later session reads back, so a study spans sessions without its runs' gigabytes.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import subprocess
import time
from pathlib import Path

from pipeline.runs.files import write_atomic

#: The files of a run directory its record keeps (a glob each).
KEPT = ("config.json", "metrics.csv", "final-eval*.json", "final-episodes*.csv", "curve.json",
        "host.json")


def host_cpu_seconds() -> float:
    """Busy CPU seconds of the whole host since boot (``/proc/stat``: user + nice + system +
    irq + softirq + steal over every core); NaN where there is no ``/proc/stat``."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return float("nan")
    ticks = os.sysconf("SC_CLK_TCK")
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(v) for v in fields[:8])
    return (user + nice + system + irq + softirq + steal) / ticks


def commit() -> str:
    """The commit of the working tree (``+dirty`` with uncommitted changes); '' outside git."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, text=True, capture_output=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("+dirty" if head and dirty.strip() else "")


def own_cpu_seconds() -> float:
    """CPU seconds of this process and of every process below it, alive or ended: the sum,
    over this process and its live descendants, of each one's own time and that of the
    children it has reaped (``/proc/<pid>/stat``: utime, stime, cutime, cstime). The nodes and
    evaluators are children of the forkserver, which reaps them, so their times are in its
    cutime; a descendant that ended was reaped by one of these (or by this process). NaN
    where there is no ``/proc``."""
    try:
        stats = {}
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                try:
                    fields = (entry / "stat").read_text().rpartition(")")[2].split()
                except OSError:
                    continue  # it ended while we looked
                stats[int(entry.name)] = (int(fields[1]),
                                          sum(int(v) for v in fields[11:15]))
    except OSError:
        return float("nan")
    children = {}
    for pid, (ppid, _) in stats.items():
        children.setdefault(ppid, []).append(pid)
    total, todo = 0, [os.getpid()]
    while todo:
        pid = todo.pop()
        total += stats.get(pid, (0, 0))[1]
        todo += children.get(pid, [])
    return total / os.sysconf("SC_CLK_TCK")


def cpu_model() -> str:
    """The host's CPU as ``/proc/cpuinfo`` names it, with its family, model and clock (hosts of
    one name differ: a minute budget bought 3x fewer learner updates on one than another);
    ``platform.processor()`` where there is no ``/proc/cpuinfo``."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "?"
    info = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        info.setdefault(key.strip(), value.strip())  # the first core's
    if "model name" not in info:
        return platform.processor() or "?"
    clock = info.get("cpu MHz", "")
    clock = f", {float(clock):.0f} MHz" if clock.replace(".", "", 1).isdigit() else ""
    return (f"{info['model name']} (family {info.get('cpu family', '?')}, model "
            f"{info.get('model', '?')}{clock})")


@contextlib.contextmanager
def measured(path: Path, what: str, **extra):
    """Time ``what`` (``train``, ``evaluate``, ``curve``) of the run in ``path`` and add it to
    its ``host.json``: wall minutes, the host's busy CPU minutes meanwhile (everything the host
    ran) and the run's own (this process and its children): what other processes took of the
    host while the run went is their difference; ``extra`` fields go into the part too (the
    host's speed, :mod:`pipeline.studies.speed`)."""
    start, cpu, own = time.time(), host_cpu_seconds(), own_cpu_seconds()
    yield
    host = read_host(path)
    host.setdefault("host", platform.node())
    host.setdefault("cores", os.cpu_count())
    host.setdefault("commit", commit())
    parts = host.setdefault("parts", [])
    parts.append({"what": what, "started": time.strftime("%Y-%m-%d %H:%M:%S %Z",
                                                         time.localtime(start)),
                  "wall_minutes": round((time.time() - start) / 60, 2),
                  "cpu_minutes": round((host_cpu_seconds() - cpu) / 60, 2),
                  "own_cpu_minutes": round((own_cpu_seconds() - own) / 60, 2),
                  "cpu": cpu_model(), **extra})
    write_atomic(path / "host.json", (json.dumps(host, indent=1) + "\n").encode())


def read_host(path: Path) -> dict:
    file = Path(path) / "host.json"
    return json.loads(file.read_text()) if file.exists() else {}


def keep(run_path: Path, record: Path) -> Path:
    """Copy the run's kept files into ``record`` (replacing an older record)."""
    record.mkdir(parents=True, exist_ok=True)
    for pattern in KEPT:
        for file in sorted(Path(run_path).glob(pattern)):
            shutil.copyfile(file, record / file.name)
    return record


def is_complete(record: Path, files) -> bool:
    """Whether ``record`` holds the run's config and every one of ``files``."""
    return (record / "config.json").exists() and all((record / f).exists() for f in files)
