"""Argument readers and checks shared by the subcommands.

Numeric options are parsed by argparse types that refuse non-finite and out-of-range values at parse time (usage
error, exit 2, naming the option and its range), so nothing runs on ``--smoothness nan`` or ``--scale 1e9``.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from hands.fileio import check_output_path

from ..errors import RetargetError

# Human-to-robot scale: the built-in hands are 0.9-2.2x a human hand; 0.1-10 leaves room for any real hand
# while catching unit slips (a scale of 1000 is a millimetre mistake, not a hand).
SCALE_RANGE = (0.1, 10.0)
SCALE_MODES = ("auto", "optimise")


class CommandInterrupted(RetargetError):
    """Ctrl-C during a command; the message says how far it got and what was (not) written."""


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False, lo_open: bool = False):
    """An argparse type: a finite number (int with ``integer``) in [lo, hi] ((lo, hi] with ``lo_open``)."""

    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite; give a number in {_range(lo, hi, lo_open)}")
        if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{text} is outside {_range(lo, hi, lo_open)}")
        return v

    parse.__name__ = "integer" if integer else "number"  # argparse names the type in its messages
    return parse


def _range(lo, hi, lo_open) -> str:
    return f"{'(' if lo_open else '['}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"


def scale_arg(text: str):
    """--scale: 'auto', 'optimise' or a finite number in SCALE_RANGE."""
    if text in SCALE_MODES:
        return text
    try:
        return number(*SCALE_RANGE)(text)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (give a number in {SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g}, "
                                         "'auto' or 'optimise')") from None


def frames_arg(text: str) -> slice:
    """--frames START:STOP (either may be empty; Python slice semantics, no step)."""
    a, sep, b = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return slice(int(a) if a.strip() else None, int(b) if b.strip() else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a range START:STOP of integers (e.g. 0:100, 50:, :-10)"
                                         ) from None


def select_frames(n: int, frames: slice | None, source: str) -> range:
    """The frames of an n-frame sequence picked by --frames; an empty selection is an error naming the range."""
    r = range(n)[frames or slice(None)]
    if len(r) == 0:
        start = "" if frames.start is None else frames.start
        stop = "" if frames.stop is None else frames.stop
        raise RetargetError(f"--frames {start}:{stop} selects no frame of {source}, which has {n} frame(s) "
                            f"(0..{n - 1}); give START:STOP inside that range")
    return r


def out_path(spec: str | None, suffixes: tuple[str, ...], inputs=(), what: str = "--out"):
    """The checked output path (hands.fileio.check_output_path) or None; called before any work starts."""
    if not spec:
        return None

    return check_output_path(spec, suffixes, inputs=[i for i in inputs if i], what=what)


def pose_file(spec: str | None) -> str | None:
    """The file part of a ``FILE`` or ``FILE.npz:KEY`` pose argument."""
    if not spec:
        return None
    if ":" in spec and not Path(spec).exists():
        return spec.rsplit(":", 1)[0]
    return spec


def read_pose_arg(spec: str | None):
    """Poses (T,4,4) from ``FILE`` or ``FILE.npz:KEY`` (transfer.objects.read_pose_spec: rotations projected)."""
    if not spec:
        return None
    from transfer.objects import read_pose_spec  # deferred: numpy, trimesh, casadi

    return read_pose_spec(spec)


def progress(total: int, desc: str, quiet: bool = False, unit: str = "frame"):
    """A tqdm bar on stderr; off with --quiet or when stderr is not a terminal (logs, pipes, CI)."""
    from tqdm import tqdm  # deferred: tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=quiet or not sys.stderr.isatty(),
                dynamic_ncols=True, leave=False)
