"""The command line::

    python -m pipeline train --algo NAME [key=value ...]
    python -m pipeline train RUN=runs/<dir> [key=value ...]        (resumes that run)
    python -m pipeline eval RUN=runs/<dir> [suite=... textures=... episodes=... layouts=...
                                            video=true|PATH.mp4 episodes_csv=PATH.csv] [--json]
    python -m pipeline compare [RUN=runs/<study dir>] [key=value ...]
    python -m pipeline study NAME [protocols=paper,ours] [variants=a,b] [seeds=0,1,2]
                                  [results=docs/results] [runs=runs/studies] [key=value ...]
    python -m pipeline robustness RUN=runs/<dir> [fenet=PATH] [layouts=N] [workers=2]

``RUN=<dir>`` names an existing run directory on every command (a study's folder for
``compare``; FENet's CLI takes it too). Options are those of :mod:`pipeline.config.options` (``--algo NAME --help`` lists an algorithm's
options with its defaults). A bad option, a damaged or foreign run file, a run directory in use
by another process, a broken off-screen GL set-up or too little free space ends the command
with one line on stderr and exit status 2 before any work starts (no run directory is created,
nothing is changed). A run that stops safely mid-way (a non-finite loss, a full disk) ends with
one line and exit status 1; it resumes from its last checkpoint. Ctrl-C (SIGINT) or SIGTERM
stops a run within seconds (nodes, evaluation and checkpoint: :mod:`pipeline.runs.stop`), prints
the command that resumes it and exits with 130 or 143; a second Ctrl-C stops at once.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pipeline.config.algorithms import ALGORITHMS
from pipeline.config.errors import ConfigError, RunStopped
from pipeline.config.resolve import help_text, make_config, note_renamed, parse_overrides

#: Short names ``pipeline eval`` takes for its options.
EVAL_ALIASES = {"suite": "world.test_suite", "textures": "world.test_textures",
                "episodes": "eval.episodes", "layouts": "eval.layouts", "greedy": "eval.greedy",
                "epsilon": "eval.epsilon"}


def _algo_in(argv) -> str:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--algo", default="mindagger")
    known, _ = pre.parse_known_args(argv)
    return known.algo if known.algo in ALGORITHMS else "mindagger"


def build_parser(algo: str = "mindagger") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m pipeline")
    sub = parser.add_subparsers(dest="command", required=True)
    raw = argparse.RawDescriptionHelpFormatter
    train = sub.add_parser("train", help="train an agent", formatter_class=raw,
                           epilog=f"options of --algo {algo} (key=value):\n{help_text(algo)}")
    train.add_argument("--algo", choices=tuple(ALGORITHMS), default=None,
                       help="algorithm (default mindagger; with RUN=<dir>, the run's own, which "
                       "a given --algo must match; the options listed below are those of the "
                       "--algo given)")
    train.add_argument("--resume", default="", help=argparse.SUPPRESS)  # 0.1.0's RUN=, until 0.3.0
    train.add_argument("options", nargs="*", help="RUN=<run dir> to resume it, and key=value "
                       "options (see below)")
    evaluate = sub.add_parser("eval", help="evaluate a trained run on held-out layouts",
                              formatter_class=raw, epilog=(
                                  "RUN=<run dir> and, optionally, suite=, textures=, episodes=, "
                                  "layouts=, greedy=, seed=, video=true|PATH.mp4, "
                                  "episodes_csv=PATH.csv (one row per episode)"))
    evaluate.add_argument("options", nargs="*", help="RUN=<dir> and key=value options")
    evaluate.add_argument("--json", action="store_true", help="print the metrics as JSON")
    compare = sub.add_parser("compare", help="train the variants of a study on several seeds under "
                             "one budget, evaluate each on a large held-out suite, write a table "
                             "with 95 %% intervals and a figure with bands",
                             epilog="RUN=<study dir> (default <log.runs_dir>/compare-<time>), "
                             "study=imitation|rl|target, algos=a,b (imitation: its "
                             "algorithms; rl: ppo, ppo-no-depth, a3c, a3c-no-depth), seeds=0,1,2, "
                             "level=0.5; "
                             "other options (key=value) as for train, given to every run")
    compare.add_argument("options", nargs="*", help="key=value options, e.g. minutes=10 seeds=0,1")
    study = sub.add_parser("study", help="a paper's table under its own protocol and ours: "
                           "train what the study's records lack, evaluate, write "
                           "docs/results/<NAME>.md", epilog="protocols=, variants=, seeds= "
                           "(default: all of the study's), results=DIR (records and page; "
                           "docs/results), runs=DIR (run directories; runs/studies), layouts=N "
                           "(each evaluation's first N layouts: quick checks), host_check=false, "
                           "curve=false (no minutes curve); other key=value "
                           "options go to every run and are recorded")
    study.add_argument("name", help="the study, e.g. seed000-static (pipeline.studies.catalogue)")
    study.add_argument("options", nargs="*", help="key=value options")
    robust = sub.add_parser("robustness", help="seed 002's Tables 4.3-4.6 for a buzz-wire run: "
                            "wires completed with estimated features, feature noise, Gaussian "
                            "and motion blur", epilog="RUN=<run dir> and, optionally, fenet=PATH "
                            "(a FENet for a wire-dqn-gt run), layouts=N, workers=2")
    robust.add_argument("options", nargs="*", help="RUN=<dir> and key=value options")
    return parser


#: What a stopped command tells the user to run again (set once its run directory is known).
_RESUME: dict = {"command": ""}


def main(argv=None) -> int:
    from pipeline.runs import stop

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_algo_in(argv)).parse_args(argv)
    _RESUME["command"] = ""
    try:
        with stop.handling():
            rc = _command(args)
            return _stopped(stop) if stop.asked() else rc
    except KeyboardInterrupt:  # a stop asked outside a loop, or a second Ctrl-C
        return _stopped(stop)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ValueError as err:
        if not _damaged_store(err):
            raise
        print(f"error: resume: {err}", file=sys.stderr)
        return 2
    except RunStopped as err:
        print(f"error: {err}", file=sys.stderr)
        return 1


def _stopped(stop) -> int:
    """One line for a stop the user asked: what to run to carry on; 130 (SIGINT) or 143."""
    again = f"; resume with: {_RESUME['command']}" if _RESUME["command"] else ""
    print(f"stopped by {stop.signal_name() or 'SIGINT'}{again}", file=sys.stderr, flush=True)
    return stop.exit_code() if stop.asked() else 130


def _damaged_store(err: BaseException) -> bool:
    """A damaged dataset or DQN replay file (``collectors.store.DatasetStateError``), looked up
    lazily so that a bad option is reported without importing torch."""
    store = sys.modules.get("collectors.store")
    return store is not None and isinstance(err, store.DatasetStateError)


def _command(args) -> int:
    overrides = parse_overrides(args.options)
    config = _prestart(args, overrides)
    from pipeline.runs.safety import check_rendering

    check_rendering()  # before the options: their checks import the worlds
    if args.command == "eval":
        return _eval(overrides, args.json)
    if args.command == "robustness":
        return _robustness(overrides)
    if args.command == "compare":
        from pipeline.studies.compare import compare, compare_options

        _study_folder(overrides)
        options = compare_options(overrides)  # every run is checked before any trains
        _RESUME["command"] = "the same command (finished runs are kept)"
        print(f"comparison: {compare(overrides, **options)}", file=sys.stderr)
        return 0
    if args.command == "study":
        from pipeline.studies.runner import main_study

        _RESUME["command"] = "the same command (recorded runs are kept)"
        command = " ".join(["python -m pipeline study", args.name, *args.options])
        print(f"study page: {main_study(args.name, overrides, command)}", file=sys.stderr)
        return 0
    run = _open_run(args, overrides, config)
    print(f"run directory: {run.path}", file=sys.stderr)
    _RESUME["command"] = f"make train RUN={run.path}"
    from pipeline.loops.train import train

    print(_format(train(run)))
    return 0


def _prestart(args, overrides: dict):
    """For a ``train`` whose options are good (checked without torch: a bad one exits with its
    line and starts nothing), start the nodes' fork server now, so that it imports torch and
    torchrl on the other core while this process does: a tiny run took 12-14 s from the
    command to its exit against 18-21 s on 2026-12-25's slow host. Returns a new run's config
    (built once: :func:`_open_run` takes it), None for a resumed run or another command."""
    if args.command != "train":
        return None
    config = None
    if not (args.resume or overrides.get("RUN") or overrides.get("run")):
        try:
            config = make_config(args.algo or "mindagger", dict(overrides))
        except ConfigError:
            return None  # _open_run builds it again and reports the problem
    from collectors.start import prestart

    prestart()
    return config


def _open_run(args, overrides, config=None):
    from pipeline.runs.rundir import RunDir

    run_dir = _run_arg(overrides)
    if args.resume:
        note_renamed("--resume DIR", "RUN=DIR", kind="argument")
        run_dir = run_dir or args.resume
    if run_dir:
        if not (Path(run_dir) / "config.json").is_file():
            raise ConfigError(f"RUN={run_dir}: no run there (no config.json) to resume; start a "
                              "new run with log.runs_dir=<folder> log.run_name=<name>")
        return RunDir.resume(run_dir, overrides, algo=args.algo)
    return RunDir.create(config or make_config(args.algo or "mindagger", overrides))


def _run_arg(overrides: dict) -> str:
    """The run directory a command names: ``RUN=<dir>`` (``run=`` too)."""
    return overrides.pop("RUN", "") or overrides.pop("run", "")


def _study_folder(overrides: dict) -> None:
    """``compare RUN=<dir>``: the study's folder, i.e. ``log.runs_dir`` its parent and
    ``log.run_name`` its name."""
    folder = _run_arg(overrides)
    if folder:
        overrides["log.runs_dir"], overrides["log.run_name"] = str(Path(folder).parent), Path(folder).name


def _eval(overrides: dict, as_json: bool) -> int:
    from pipeline.runs.rundir import RunDir
    from pipeline.eval.trained import evaluate_run

    run_dir = _run_arg(overrides)
    if not run_dir:
        raise ConfigError("give the run to evaluate: RUN=runs/<dir> (make eval RUN=...)")
    video = overrides.pop("video", "false")
    table = _csv_path(overrides.pop("episodes_csv", ""))
    options = {EVAL_ALIASES.get(k, k): v for k, v in overrides.items()}
    run = RunDir.read(run_dir, options)
    path = _video_path(run, video)
    _one_thread()
    records = []  # one small dict per episode, kept whether or not a table was asked for
    from pipeline.runs import stop

    with stop.deferring():  # a stop is taken after a step, never inside a renderer
        metrics = evaluate_run(run, video_path=path, records=records, on_start=_evaluating(run))
    if table is not None:
        from pipeline.runs.files import replace_rows

        replace_rows(table, records)
    from pipeline.eval.session import json_metrics

    print(json.dumps(json_metrics(metrics), allow_nan=False) if as_json
          else _report(metrics, path))
    return 0


def _evaluating(run):
    """The line ``pipeline eval`` prints on stderr as it starts driving."""
    def say(spec) -> None:
        layouts = f"{len(spec.layouts)} layouts" if spec.layouts else "every layout"
        print(f"evaluating {run.path} on {run.config.world.test_suite} ({layouts}, "
              f"{spec.episodes} episodes each); Ctrl-C stops it", file=sys.stderr, flush=True)
    return say


def _one_thread() -> None:
    """Drive with one torch thread, as the in-training evaluator and the agent nodes do, unless
    the user set ``OMP_NUM_THREADS``: a second thread buys no time on a batch-1 forward and
    doubles the CPU used (docs/results/decisions.md#eval-threads). In training the evaluator and the nodes keep
    one thread even then: they share the cores with the learner (``optim.threads``), so the
    user's variable cannot mean the same there; here the process drives alone."""
    import os

    import torch

    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)


def _robustness(overrides: dict) -> int:
    from pipeline.studies.robustness import markdown, robustness

    run_dir = overrides.pop("RUN", "") or overrides.pop("run", "")
    unknown = sorted(set(overrides) - {"fenet", "layouts", "workers"})
    if not run_dir or unknown:
        raise ConfigError("give RUN=runs/<dir> and, optionally, fenet=PATH, layouts=N, "
                          f"workers=N{' (unknown: ' + ', '.join(unknown) + ')' if unknown else ''}")
    try:
        layouts, workers = int(overrides.get("layouts", 0)), int(overrides.get("workers", 2))
    except ValueError:
        raise ConfigError("layouts= and workers= take whole numbers") from None
    print(markdown(robustness(run_dir, overrides.get("fenet", ""), layouts, workers)))
    return 0


def _csv_path(value: str) -> Path | None:
    """``episodes_csv=``'s file, checked before the evaluation runs (None: not asked for)."""
    if not value:
        return None
    path = Path(value)
    if path.suffix != ".csv" or path.is_dir():
        raise ConfigError(f"option episodes_csv={value!r}: give a file path ending in .csv")
    if not path.parent.is_dir():
        raise ConfigError(f"option episodes_csv={value!r}: the folder {str(path.parent)!r} "
                          "does not exist; create it or give another path")
    return path


def _video_path(run, video: str):
    if video.lower() in ("false", "0", "no", ""):
        return None
    if video.lower() in ("true", "1", "yes"):
        return Path(run.path) / "videos" / f"cli-{time.strftime('%Y%m%d-%H%M%S')}.mp4"
    if not video.endswith(".mp4"):
        raise ConfigError(f"option video={video!r}: use true, false or a path ending in .mp4")
    return Path(video)


def _report(m: dict, video) -> str:
    n = int(m["episodes"])
    lines = [f"{m['run']} on {m['suite']} ({m['textures']} textures), {n} episodes:",
             f"  success  {m['success']:.3f}  95% interval [{m['success_lo']:.3f}, "
             f"{m['success_hi']:.3f}]  ({int(round(m['success'] * n))}/{n})"]
    for key in ("distance", "accuracy", "episode_length", "spl", "death_rate", "return",
                "return_std", "collision_rate", "success_length", "path_ratio"):
        if key in m:
            lines.append(f"  {key:<15}{m[key]:.3f}")
    if video:
        lines.append(f"  video          {video}")
    return "\n".join(lines)


def _format(result: dict) -> str:
    return " ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                    for k, v in result.items())


if __name__ == "__main__":
    from pipeline.runs import stop

    stop.exit_with(main())
