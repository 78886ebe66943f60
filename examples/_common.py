"""Shared parts of the outside-learner examples (docs/outside.md): the command line, the
wall-clock deadline and the stop signals, the vector env of the training world, the scoring on
the held-out world and the results (one JSON per learner, the Markdown table of them all).

The training world is the one of ``make train ALGO=dagger`` (:data:`PRESET`), observed as pixels
only, rendered large enough for Stable-Baselines3's ``NatureCNN`` (``--image-size 96 64``, the
bottom half: 48x64); the scoring is ``pipeline.evaluate`` on the preset's held-out world, with
and without our agents' turn-reversal rule.
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import math
import platform
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as `python examples/<name>.py` from a checkout
    sys.path.insert(0, str(ROOT))

from pipeline.runs import stop  # noqa: E402  (after the path above)

#: The algorithm preset whose training and held-out worlds the examples use.
PRESET = "dagger"
ENV_ID = "mindagger/Course-v0"
#: The Markdown table, written next to the results folder.
TABLE_NAME = "outside-learners.md"
#: The distributions whose versions a result records.
VERSIONS = ("torch", "gymnasium", "stable-baselines3", "imitation", "datasets", "jsonpickle",
            "mindagger")
#: The two scorings of every learner: without and with the turn-reversal rule.
SCORINGS = {"plain": False, "no_reversal": True}


# -- command line ------------------------------------------------------------------------------
def parser(description: str, out: str) -> argparse.ArgumentParser:
    """The options both examples take; ``out``: the default model folder."""
    p = argparse.ArgumentParser(description=description,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--minutes", type=float, default=17.0,
                   help="wall-clock training budget (make train's default)")
    p.add_argument("--n-envs", type=int, default=8, help="envs of the vector env")
    p.add_argument("--vec", choices=("dummy", "subproc"), default="dummy",
                   help="dummy: the envs step in the main process; subproc: one process each")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (2 spin-waiting threads on a busy 2-core machine made "
                        "a BC batch 8x slower: 87 against 11 ms)")
    p.add_argument("--image-size", type=int, nargs=2, default=(96, 64), metavar=("H", "W"),
                   help="rendered view; the preset keeps its bottom half (96 64 -> 48x64)")
    p.add_argument("--time-limit", type=float, default=None,
                   help="episode seconds in training and scoring (default: the preset's 30 s)")
    p.add_argument("--out", default=out, help="folder of the saved model and logs")
    p.add_argument("--results", default=None, metavar="DIR",
                   help="write DIR/<name>.json and DIR/../outside-learners.md (e.g. "
                        "docs/results/outside); default: write no results")
    p.add_argument("--eval-suite", default="course-test-100", help="held-out suite scored")
    p.add_argument("--eval-layouts", type=int, default=None,
                   help="score the first N layouts of the suite only (default: all)")
    p.add_argument("--score-only", action="store_true",
                   help="no training: score the model saved in --out (after a stop)")
    return p


def world_options(args, **extra) -> dict:
    """The env options on top of the preset's world: pixels only, a view NatureCNN takes."""
    options = {"image_size": tuple(args.image_size), "obs_keys": ("pixels",),
               "view_for": "NatureCNN", **extra}
    if args.time_limit is not None:
        options["time_limit"] = args.time_limit
    return options


def view_text(space) -> str:
    """``HxW`` of an image space, channels last (the env's) or first (``VecTransposeImage``)."""
    shape = tuple(space.shape)
    return f"{shape[1]}x{shape[2]}" if shape[0] == 3 else f"{shape[0]}x{shape[1]}"


def command(argv: list[str] | None) -> str:
    """The command line of this run, as typed from the repository root."""
    script = Path(sys.argv[0]).resolve()
    name = script.relative_to(ROOT) if script.is_relative_to(ROOT) else script
    return shlex.join(["python", str(name), *(sys.argv[1:] if argv is None else argv)])


# -- the vector env ----------------------------------------------------------------------------
def make_venv(args, options: dict, wrapper=None):
    """An SB3 VecEnv of ``args.n_envs`` envs of the training world, ``wrapper`` around each
    (SB3's ``Monitor``, imitation's ``RolloutInfoWrapper``), seeded ``seed, seed + 1, ...``.
    ``dummy`` (the default) on a 2-core machine: measured with 8 envs, it started in 6 s and
    stepped 421 steps/s, where ``subproc`` took 42 s to start its 8 processes (each imports
    torch, MuJoCo and the script) and stepped 357 steps/s; ``subproc`` pays off with more
    cores."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    worker = args.vec == "subproc"
    fns = [functools.partial(_make_env, options, wrapper, worker) for _ in range(args.n_envs)]
    venv = SubprocVecEnv(fns) if worker else DummyVecEnv(fns)
    venv.seed(args.seed)
    return venv


def _make_env(options: dict, wrapper, worker: bool):
    """One env (in a worker process where ``worker``): the worker ignores SIGINT and SIGTERM,
    so a Ctrl-C to the process group stops the main process only, which closes the workers in
    order (a worker ends when its pipe closes, the main process's death included)."""
    import gymnasium

    import envs  # noqa: F401  (registers the mindagger ids)

    if worker:
        import torch

        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
        torch.set_num_threads(1)
    env = gymnasium.make(ENV_ID, algo=PRESET, **options)
    return wrapper(env) if wrapper is not None else env


# -- the deadline and the stop signals ---------------------------------------------------------
class Stop(Exception):
    """Raised inside a training loop at the deadline or after SIGINT/SIGTERM."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class Deadline:
    """``minutes`` of wall clock from now; :meth:`reason` also reports a stop signal (the
    handlers of :mod:`pipeline.runs.stop`, installed by :func:`run`)."""

    def __init__(self, minutes: float):
        self.start, self.seconds = time.monotonic(), 60.0 * minutes

    def elapsed_minutes(self) -> float:
        return (time.monotonic() - self.start) / 60.0

    def reason(self) -> str | None:
        """'SIGINT'/'SIGTERM' after a signal, 'budget' once the minutes are spent, else None."""
        if stop.asked():
            return stop.signal_name()
        return "budget" if time.monotonic() - self.start >= self.seconds else None

    def check(self) -> None:
        """Raise :class:`Stop` once :meth:`reason` is set."""
        reason = self.reason()
        if reason:
            raise Stop(reason)


def run(args, argv, learner: str, train, load, about: str) -> int:
    """Train (unless ``--score-only``) under the deadline with SIGINT/SIGTERM deferred, then
    score and write the results; returns the exit status. ``train(args, deadline) -> dict``
    saves the model in ``args.out`` and returns its facts (``stopped``, frames or states);
    ``load(out)`` loads the saved policy. After a stop the model is saved, not scored (exit
    130/143): the command to score it is printed."""
    import torch

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with stop.handling():
        if not args.score_only:
            deadline = Deadline(args.minutes)
            with stop.deferring():
                facts = train(args, deadline)
            facts.update(minutes=args.minutes, wall_minutes=round(deadline.elapsed_minutes(), 2),
                         command=command(argv))
            (out / "train.json").write_text(json.dumps(facts, indent=2) + "\n")
            print(f"trained: {facts}", flush=True)
            if stop.asked():
                return _stopped(argv, out)
        facts = json.loads((out / "train.json").read_text())
        try:
            scores = score(load(out), args, **world_options(args))
        except KeyboardInterrupt:
            return _stopped(argv, out)
    record = {"learner": learner, "about": about, **provenance(), **facts,
              "eval_suite": args.eval_suite, "eval_layouts": args.eval_layouts,
              "scoring_options": world_options(args), "scores": scores}
    if args.score_only:
        record["scored_by"] = command(argv)
    if args.results:
        path = write_results(Path(args.results), learner, record)
        print(f"results: {path} and {Path(args.results).parent / TABLE_NAME}")
    return 0


def _stopped(argv, out: Path) -> int:
    again = command(argv) if "--score-only" in command(argv) else f"{command(argv)} --score-only"
    print(f"{stop.signal_name()}: stopped; the model is in {out}; score it with:\n  {again}",
          file=sys.stderr, flush=True)
    return stop.exit_code()


# -- scoring -----------------------------------------------------------------------------------
def score(policy, args, algo: str | None = PRESET, **options) -> dict:
    """``pipeline.evaluate`` of ``policy`` on ``algo``'s held-out world (a run directory: its
    own, ``algo=None``), without and with the turn-reversal rule (:data:`SCORINGS`);
    ``options``: env options, the view of the training world."""
    import pipeline

    layouts = None if args.eval_layouts is None else list(range(args.eval_layouts))
    scores = {}
    for key, rule in SCORINGS.items():
        started = time.monotonic()
        metrics = pipeline.evaluate(policy, algo=algo, suite=args.eval_suite, layouts=layouts,
                                    no_reversal=rule, **options)
        scores[key] = {**metrics, "seconds": round(time.monotonic() - started, 1)}
        print(f"scored ({key}): {success_text(metrics)} on {args.eval_suite}", flush=True)
    return scores


def success_text(metrics: dict) -> str:
    """Success as ``k/n (lo–hi %)``: the count with its Wilson 95 % interval."""
    k, n = int(metrics["successes"]), int(metrics["episodes"])
    return f"{k}/{n} ({100 * metrics['success_lo']:.1f}–{100 * metrics['success_hi']:.1f} %)"


# -- results -----------------------------------------------------------------------------------
def provenance() -> dict:
    """Git commit, date, host and the versions of the libraries that matter here."""
    from importlib import metadata

    versions = {"python": platform.python_version()}
    for name in VERSIONS:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return {"commit": git_commit(), "date": datetime.datetime.now().isoformat(timespec="seconds"),
            "host": platform.node(), "cpus": _cpus(), "versions": versions}


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def git_commit() -> str:
    """The checkout's short commit, ``-dirty`` with uncommitted changes to tracked files (but
    docs/results, where the runs write)."""
    def git(*words):
        return subprocess.run(["git", "-C", str(ROOT), *words], capture_output=True,
                              text=True).stdout.strip()

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    return commit + ("-dirty" if git("status", "--porcelain", "--untracked-files=no", "--", ".",
                                       ":!docs/results") else "")


def write_results(folder: Path, name: str, record: dict) -> Path:
    """``folder/<name>.json`` (NaN written as null), then the table of every JSON there."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.json"
    path.write_text(json.dumps(_finite(record), indent=2, allow_nan=False) + "\n")
    write_table(folder)
    return path


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def write_table(folder: Path) -> Path:
    """``folder/../outside-learners.md`` from every ``folder/*.json`` (:func:`render_table`)."""
    path = Path(folder).parent / TABLE_NAME
    path.write_text(render_table(folder))
    return path


def render_table(folder: Path) -> str:
    """The Markdown page of the results in ``folder``: one row per learner."""
    records = [json.loads(p.read_text()) for p in sorted(Path(folder).glob("*.json"))]
    lines = ["# Outside learners", "",
             "Generated by `examples/_common.py` from the JSON files in "
             f"`{Path(folder).name}/`; every example run rewrites it. Each learner trained on the "
             f"world of `make train ALGO={PRESET}` for the minutes shown (2-core CPU machine "
             "unless the host says otherwise) and was scored as `pipeline eval` scores a run: "
             "success k/n with its Wilson 95 % interval, without and with the turn-reversal "
             "rule. Our runs (`ours-*`) apply the rule themselves (`nodes.no_reversal`), so "
             "both their columns have it. See [Use the worlds from your own code]"
             "(../outside.md).", "",
             "| learner | minutes | states / frames | suite | success | success, no-reversal "
             "| date, commit, host |", "|---|---|---|---|---|---|---|"]
    lines += [_row(r) for r in records]
    lines += ["", "## Commands", ""]
    lines += [f"- {r['learner']}: `{r['command']}` ({r['about']})" for r in records]
    return "\n".join(lines) + "\n"


def _row(r: dict) -> str:
    scores = r["scores"]
    amount = ", ".join(f"{r[k]:,} {k}" for k in ("states", "frames") if r.get(k) is not None)
    minutes = f"{r['wall_minutes']:.1f} of {r['minutes']:g}" if r.get("wall_minutes") else \
        f"{r['minutes']:g}"
    learner = f"{r['learner']} ({r['view']})" if r.get("view") else r["learner"]
    return (f"| {learner} | {minutes} | {amount} | `{scores['plain']['suite']}` | "
            f"{success_text(scores['plain'])} | {success_text(scores['no_reversal'])} | "
            f"{r['date'][:10]}, {r['commit']}, {r['host']} |")
