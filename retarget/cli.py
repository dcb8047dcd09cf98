"""The ``retarget`` command line. Each subcommand lives in its own module under retarget/commands/."""
from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> module in retarget.commands defining add_arguments(parser) and run(args) -> int
COMMANDS = {
    "calibrate": "calibrate",
    "dataset": "dataset",
    "demo": "demo",
    "hands": "hands",
    "map": "map",
    "study": "study",
    "validate": "validate",
    "view": "view",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="retarget", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        mod = importlib.import_module(f"retarget.commands.{module}")
        p = sub.add_parser(name, help=mod.__doc__.strip().splitlines()[0], description=mod.__doc__)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    from hands.errors import HandsError
    from retarget.errors import RetargetError
    from transfer.errors import TransferError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except (HandsError, TransferError, RetargetError) as exc:
        print(f"retarget {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
