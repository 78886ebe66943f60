"""``python -m pipeline train --algo NAME [key=value ...] [--resume RUN_DIR]``."""

import argparse
import sys

from pipeline.config import IMITATION_ALGOS, ConfigError, help_text, make_config, parse_overrides
from pipeline.rl_config import RL_ALGOS, make_rl_config, rl_help_text

ALGOS = IMITATION_ALGOS + RL_ALGOS


def _algo_in(argv) -> str:
    """The ``--algo`` of ``argv`` (before parsing, so ``--help`` lists that algo's options)."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--algo", default="mindagger")
    known, _ = pre.parse_known_args(argv)
    return known.algo


def build_parser(algo: str = "mindagger") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m pipeline")
    sub = parser.add_subparsers(dest="command", required=True)
    listing = rl_help_text(algo) if algo in RL_ALGOS else help_text()
    train = sub.add_parser("train", help="train an agent",
                           epilog=f"options of --algo {algo} (key=value):\n{listing}",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    train.add_argument("--algo", choices=ALGOS, default="mindagger",
                       help="algorithm preset (the options listed below are those of the "
                       "--algo given)")
    train.add_argument("--resume", default="", help="run directory to continue")
    train.add_argument("options", nargs="*", help="key=value overrides (see below)")
    compare = sub.add_parser("compare", help="train every imitation preset under one budget "
                             "and write a comparison table and figure",
                             epilog="options (key=value): as for train")
    compare.add_argument("options", nargs="*", help="key=value overrides, e.g. minutes=10")
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    algo = _algo_in(argv)
    args = build_parser(algo if algo in ALGOS else "mindagger").parse_args(argv)
    if args.command == "compare":
        return _compare(args.options)
    try:
        overrides = parse_overrides(args.options)
        from pipeline.rundir import RunDir
        if args.resume:
            run = RunDir.open(args.resume, overrides)
        elif args.algo in RL_ALGOS:
            run = RunDir.create(make_rl_config(args.algo, overrides))
        else:
            run = RunDir.create(make_config(args.algo, overrides))
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"run directory: {run.path}", file=sys.stderr)
    result = make_trainer(run).train()
    print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                   for k, v in result.items()))
    return 0


def make_trainer(run):
    """The trainer of the run's algorithm family."""
    if run.config.algo == "dqn":
        from pipeline.dqn import DQNTrainer
        return DQNTrainer(run)
    if run.config.algo in RL_ALGOS:
        from pipeline.actor_critic import ActorCriticTrainer
        return ActorCriticTrainer(run)
    from pipeline.imitation import ImitationTrainer
    return ImitationTrainer(run)


def _compare(options) -> int:
    try:
        overrides = parse_overrides(options)
        make_config("mindagger", overrides)  # fail on bad options before any training
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from pipeline.compare import compare
    print(f"comparison: {compare(overrides)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
