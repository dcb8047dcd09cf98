"""Run the main job on built-in defaults (grows as the pipeline lands)."""
from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print machine-readable output")


def run(args: argparse.Namespace) -> int:
    from retarget.commands import hands as hands_cmd

    return hands_cmd.run(argparse.Namespace(json=args.json))
