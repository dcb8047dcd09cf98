"""List the built-in robot hands: name, side, joints, independent joints, actuators, fingers."""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")


def run(args: argparse.Namespace) -> int:
    print(json.dumps([]) if args.json else "(no built-in hands yet)")
    return 0
