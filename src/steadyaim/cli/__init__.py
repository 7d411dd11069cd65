"""Command-line interface: ``steadyaim <command> ...``.

Each command lives in its own module in this package exposing
``register(subparsers)``, which adds a parser whose ``func`` default takes the
parsed ``argparse.Namespace`` and returns an exit code. Degrees in and out.
Errors in the input print one line (``steadyaim: error: ...``) and exit 2.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import re
import sys
import warnings

from steadyaim.cli._inputs import (
    DEBUG_ENV,
    EXIT_INPUT,
    EXIT_INTERNAL,
    error_line,
    internal_error_line,
)

_NEGATIVE_VALUE = re.compile(r"^-\.?\d")

#: Command modules, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = (
    "aim", "calibrate", "replay", "info", "simulate", "reproduce", "stabilize", "filter",
    "sweep", "fleet", "ahrs",
    "budget", "bench",
    "serve", "gimbal",
)


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line (no usage dump), exit 2."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {' '.join(message.split())} "
                              f"(see {self.prog} --help)\n")

    def _get_value(self, action, arg_string):
        # One rule for every option of every command: an empty value (`--record=`,
        # `--http=`, `--plot ''`) is an error naming the option, never "off" or "here".
        if action.option_strings and isinstance(arg_string, str) and not arg_string.strip():
            raise argparse.ArgumentError(action, "empty value")
        return super()._get_value(action, arg_string)


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """``warnings.showwarning`` for the CLI: one line, no source excerpt."""
    text = " ".join(str(message).split())
    try:
        (file or sys.stderr).write(f"steadyaim: warning: {text}\n")
    except (OSError, ValueError):
        pass


#: errno of a write that failed after its file was opened (no file name in the error).
_WRITE_ERRNOS = frozenset(getattr(errno, n) for n in ("ENOSPC", "EDQUOT", "EFBIG", "EIO")
                          if hasattr(errno, n))
#: The options that name an output, as ``args`` attributes.
_OUTPUT_OPTIONS = ("out", "plot", "record", "status_json", "html")


def _outputs_named(args) -> str:
    """``"cannot write --out X"`` for the output options given (the error has no path)."""
    given = [f"--{a.replace('_', '-')} {getattr(args, a)}" for a in _OUTPUT_OPTIONS
             if isinstance(getattr(args, a, None), str) and getattr(args, a)]
    return "cannot write " + (" / ".join(given) if given else "the output")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="steadyaim",
        description="Steady aiming of a two-axis UAV gimbal (angles in degrees).",
    )
    parser.add_argument("--version", action="version", version="steadyaim 0.1.0")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"steadyaim.cli.{name}").register(sub)
    for p in sub.choices.values():
        # "--attitude -10,5,0", "--mount -1,0,0": a value that starts with a minus
        # sign and a digit is a value, not an option (argparse's default accepts only
        # plain negative numbers like "-10"); no option of ours looks like one.
        p._negative_number_matcher = _NEGATIVE_VALUE
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command and return its exit code.

    0 done, 1 done with nothing usable, 2 bad input (one line on stderr naming it),
    3 internal error (one line; ``STEADYAIM_DEBUG=1`` re-raises with the traceback),
    130 interrupted. Usage errors, ``--help`` and ``--version`` exit through
    argparse's ``SystemExit`` (code 2 with one line, or 0). See docs/errors.md.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    debug = bool(os.environ.get(DEBUG_ENV))
    with warnings.catch_warnings():
        warnings.showwarning = _one_line_warning
        try:
            return int(args.func(args) or 0)
        except KeyboardInterrupt:
            print("steadyaim: interrupted", file=sys.stderr)
            return 130
        except BrokenPipeError:  # `steadyaim ... | head`: the reader left; not an error of ours
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush is quiet
            return 141
        except Exception as e:  # one line; the traceback on request
            if debug:
                raise
            code = EXIT_INPUT
            if isinstance(e, MemoryError):
                line = "error: out of memory (the input is too large for this machine)"
            elif isinstance(e, OSError) and not e.filename and e.errno in _WRITE_ERRNOS:
                # a write failed mid-way (a full disk): name what was being written
                line = f"error: {_outputs_named(args)}: {e.strerror or e}"
            elif isinstance(e, (ValueError, OSError)):  # bad input: files, values, tables, logs
                line = f"error: {error_line(e)}"  # (CLIError is a ValueError)
            else:  # a bug
                line, code = internal_error_line(e), EXIT_INTERNAL
            print(f"steadyaim: {line}", file=sys.stderr)
            return code
