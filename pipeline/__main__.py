"""``python -m pipeline train --algo NAME``: the training CLI (issue 5 builds it)."""

import argparse
import sys

ALGOS = ("mindagger", "dagger", "active-dagger", "expert-mindagger", "bc", "dqn", "ppo", "a3c")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline")
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="train an agent")
    train.add_argument("--algo", choices=ALGOS, default="mindagger", help="algorithm preset")
    train.add_argument("options", nargs="*", help="key=value overrides")
    args = parser.parse_args(argv)
    print(f"training ALGO={args.algo} is not built yet: the training pipeline is the open issue "
          "'make train ALGO=mindagger and the DAgger family'. Available now: the worlds "
          "(envs), agent nodes and dataset (collectors), losses and networks (losses).",
          file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
