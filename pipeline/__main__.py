"""``python -m pipeline train --algo NAME [key=value ...] [--resume RUN_DIR]``."""

import argparse
import sys

from pipeline.config import IMITATION_ALGOS, ConfigError, help_text, make_config, parse_overrides


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m pipeline")
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="train an agent", epilog="options (key=value):\n"
                           + help_text(), formatter_class=argparse.RawDescriptionHelpFormatter)
    train.add_argument("--algo", choices=IMITATION_ALGOS, default="mindagger",
                       help="algorithm preset")
    train.add_argument("--resume", default="", help="run directory to continue")
    train.add_argument("options", nargs="*", help="key=value overrides (see below)")
    compare = sub.add_parser("compare", help="train every imitation preset under one budget "
                             "and write a comparison table and figure",
                             epilog="options (key=value): as for train")
    compare.add_argument("options", nargs="*", help="key=value overrides, e.g. minutes=10")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "compare":
        return _compare(args.options)
    try:
        overrides = parse_overrides(args.options)
        from pipeline.rundir import RunDir
        if args.resume:
            run = RunDir.open(args.resume, overrides)
        else:
            run = RunDir.create(make_config(args.algo, overrides))
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from pipeline.imitation import ImitationTrainer
    print(f"run directory: {run.path}", file=sys.stderr)
    result = ImitationTrainer(run).train()
    print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                   for k, v in result.items()))
    return 0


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
