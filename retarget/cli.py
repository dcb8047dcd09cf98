"""The ``retarget`` command line. Each subcommand lives in its own module under retarget/commands/.

Exit codes: 0 success; 1 a user or input error (bad file, wrong hand, unwritable output, no space, ...: one line
naming the file and the fix); 2 a usage error (unknown option, a value out of range); 3 an internal error (a bug:
one line, the traceback with --debug); 130 interrupted by Ctrl-C (nothing partial is left behind).
"""
from __future__ import annotations

import argparse
import errno
import importlib
import signal
import sys
import traceback

from hands.errors import HandsError
from retarget.commands._args import CommandInterrupted
from retarget.errors import RetargetError
from transfer.errors import TransferError

# subcommand -> module in retarget.commands defining add_arguments(parser) and run(args) -> int
COMMANDS = {
    "calibrate": "calibrate",
    "dataset": "dataset",
    "demo": "demo",
    "hands": "hands",
    "map": "map",
    "render": "render",
    "refine": "refine",
    "transfer": "transfer",
    "study": "study",
    "validate": "validate",
    "view": "view",
}

EXIT_OK, EXIT_USER, EXIT_USAGE, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

# what to do about an OS error, by errno (the message names the file; this names the fix)
_OS_FIXES = {
    errno.ENOSPC: "free space on that disk or write elsewhere",
    errno.EDQUOT: "free space in your quota or write elsewhere",
    errno.EACCES: "check its permissions or choose another path",
    errno.EPERM: "check its permissions or choose another path",
    errno.EROFS: "the file system is read-only: write elsewhere",
    errno.ENOENT: "check the path",
    errno.ENOTDIR: "a part of the path is a file, not a folder: check the path",
    errno.EISDIR: "it is a folder: give a file",
    errno.EMFILE: "too many open files: raise the limit (ulimit -n)",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="retarget", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    common = argparse.ArgumentParser(add_help=False)
    # SUPPRESS: a flag given before the subcommand is not reset by the subcommand's default
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of an error")
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        mod = importlib.import_module(f"retarget.commands.{module}")
        p = sub.add_parser(name, help=mod.__doc__.strip().splitlines()[0], description=mod.__doc__,
                           parents=[common])
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _os_error_line(exc: OSError) -> str:
    what = exc.strerror or str(exc)
    files = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f)
    fix = _OS_FIXES.get(exc.errno, "check the file and the path")
    return f"{what}: {files}; {fix}" if files else f"{what}; {fix}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("retarget: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not getattr(args, "_run", None):
        parser.print_help()
        return EXIT_USAGE

    def terminated(signum, frame):  # a kill (SIGTERM) cleans up like Ctrl-C: no partial output left behind
        raise KeyboardInterrupt

    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, terminated)
    prefix = f"retarget {args.command}"
    debug = bool(getattr(args, "debug", False))

    def fail(line: str, code: int) -> int:
        if debug:
            traceback.print_exc()
        print(f"{prefix}: {line}", file=sys.stderr)
        return code

    try:
        return int(args._run(args) or 0)
    except CommandInterrupted as exc:
        return fail(f"interrupted: {exc}", EXIT_INTERRUPTED)
    except KeyboardInterrupt:
        return fail("interrupted (Ctrl-C); no output was written", EXIT_INTERRUPTED)
    except (HandsError, TransferError, RetargetError) as exc:
        return fail(f"error: {exc}", EXIT_USER)
    except OSError as exc:  # no space, permission, missing folder: the user's to fix
        return fail(f"error: {_os_error_line(exc)}", EXIT_USER)
    except MemoryError:
        return fail("error: out of memory; map fewer frames at once (--frames START:STOP)", EXIT_USER)
    except Exception as exc:  # noqa: BLE001 - the last resort: one line instead of a traceback
        return fail(f"internal error ({type(exc).__name__}: {exc}); please report it, with the traceback that "
                    "--debug prints", EXIT_INTERNAL)


if __name__ == "__main__":
    sys.exit(main())
