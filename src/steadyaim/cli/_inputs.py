"""The CLI side of the input layer: option values, library chatter, one-line errors.

The rules themselves (regular file, bounded size, finite, in range, tables) live in
:mod:`steadyaim._validate`, shared with the library; this module parses option
values with them (``parse_attitude``, ``parse_geodetic``, ``check_option``, the output
paths ``out_file`` / ``out_dir``, the links ``check_link_options``; errors
name the option), captures what third-party code prints so ``--json`` output stays
pure JSON, and formats the one line the user sees for an error (docs/errors.md).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import sys
import warnings

from steadyaim._validate import (
    MAX_DISTANCE_M,
    InputError,
    bounded_vector,
    finite_number,
    geodetic_point,
    pitch_degrees,
    reduce_degrees,
    regular_file,
)

#: Set to 1 to see the traceback of an unexpected error instead of one line.
DEBUG_ENV = "STEADYAIM_DEBUG"

#: Exit codes: 0 done, 1 done but nothing usable (e.g. no valid replay row),
#: 2 bad input (one line naming it), 3 an internal error (a bug: please report it).
EXIT_INPUT = 2
EXIT_INTERNAL = 3


# --------------------------------------------------------------------------- option values


def _type(fn, label: str):
    """Wrap ``fn(text)`` as an argparse type: InputError/ValueError -> ArgumentTypeError
    (argparse then prints one line naming the option and exits 2)."""

    def conv(text):
        try:
            return fn(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    conv.__name__ = label  # argparse names the type in "invalid <name> value" messages
    return conv


def number(*, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           hi_open: bool = False):
    """``type=`` for a finite float in a range (``nan``, ``inf``, ``1e999`` refused)."""
    return _type(lambda t: finite_number(t, "value", lo=lo, hi=hi, lo_open=lo_open,
                                         hi_open=hi_open), "number")


def integer(*, lo: int | None = None, hi: int | None = None):
    """``type=`` for an integer in ``[lo, hi]``; ``1e9`` is accepted when it is whole."""

    def conv(text: str) -> int:
        t = str(text).strip()
        try:
            v = int(t)
        except ValueError:
            try:
                f = float(t)
            except ValueError:
                raise InputError(f"not an integer: {text!r}") from None
            if not math.isfinite(f) or f != int(f):
                raise InputError(f"not an integer: {text!r}") from None
            v = int(f)
        if lo is not None and v < lo:
            raise InputError(f"must be >= {lo}; got {v}")
        if hi is not None and v > hi:
            raise InputError(f"must be <= {hi}; got {v}")
        return v

    return _type(conv, "integer")


def out_file(text: str) -> str:
    """``type=`` for an output file (``--out OUT.csv``, ``--plot``, ``--status-json``...):
    checked at start-up by :func:`steadyaim.io.files.output_file` (a regular file or a new
    one in an existing, writable folder; never a device, FIFO or directory; not empty)."""
    from steadyaim.io.files import output_file

    try:
        output_file(text, "output file")
    except InputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return str(text)


def out_dir(text: str) -> str:
    """``type=`` for an output directory (``--out DIR``, ``--record DIR``): checked at
    start-up by :func:`steadyaim.io.files.output_dir` (a directory, or one that can be made
    in a writable folder; not empty). The command makes it when it starts writing."""
    from steadyaim.io.files import output_dir

    try:
        output_dir(text, "output directory")
    except InputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return str(text)


def _split(text: str, n: int, name: str, what: str) -> list[str]:
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != n:
        raise InputError(f"{name} needs {n} comma-separated numbers ({what}); got {text!r}")
    return parts


def parse_triple(text: str, name: str) -> tuple[float, float, float]:
    """``"a,b,c"`` as three finite floats (lever arms, any vector)."""
    a, b, c = (finite_number(p, name) for p in _split(text, 3, name, "x,y,z"))
    return a, b, c


def parse_offset(text: str, name: str) -> tuple[float, float, float]:
    """``"x,y,z"`` metres, each within ±:data:`~steadyaim._validate.MAX_DISTANCE_M`
    (a lever arm, an offset: beyond it the geodesy overflows, and nothing is that far)."""
    return bounded_vector(parse_triple(text, name), name, MAX_DISTANCE_M)  # type: ignore


def parse_std_triple(text: str, name: str) -> tuple[float, float, float]:
    """``"a,b,c"`` as three finite 1-sigma values, each >= 0 (``--attitude-std``...)."""
    v = parse_triple(text, name)
    if min(v) < 0:
        raise InputError(f"{name} must be >= 0; got {text!r}")
    return v


def parse_attitude(text: str, name: str = "--attitude") -> tuple[float, float, float]:
    """``"yaw,pitch,roll"`` in degrees: yaw and roll reduced exactly into (-180, 180],
    pitch within ±90° (the same rule as a target's pitch)."""
    y, p, r = _split(text, 3, name, "yaw,pitch,roll")
    yaw = reduce_degrees(finite_number(y, f"{name} yaw"))
    pitch = pitch_degrees(p, f"{name} pitch")
    roll = reduce_degrees(finite_number(r, f"{name} roll"))
    return yaw, pitch, roll


def parse_direction(text: str, name: str = "--target") -> tuple[float, float]:
    """``"azimuth,pitch"`` in degrees: azimuth reduced exactly, pitch within ±90°."""
    a, e = _split(text, 2, name, "azimuth,pitch")
    return reduce_degrees(finite_number(a, f"{name} azimuth")), pitch_degrees(e, f"{name} pitch")


def parse_geodetic(text: str, name: str) -> tuple[float, float, float]:
    """``"lat,lon,alt"``: latitude ±90°, longitude -180..360°, altitude finite (m)."""
    la, lo, al = _split(text, 3, name, "lat,lon,alt")
    return geodetic_point(la, lo, al, name)


def check_link_options(links) -> None:
    """``[(option, url), ...]`` of one command checked at start-up: each URL well formed,
    a serial device a tty (:func:`~steadyaim.io.mavlink.check_serial_device`), and no two
    links on one endpoint (two listeners on one port, or a link sending to another of
    the same command: traffic would go to one of them, or in a circle). InputError naming
    the option(s)."""
    import socket

    from steadyaim.io.mavlink import LinkError, check_serial_device, parse_url

    seen: dict = {}
    for opt, url in links:
        try:
            kind, host, port = parse_url(url)
            if kind == "serial":
                check_serial_device(host, url)
        except LinkError as e:
            raise InputError(f"{opt} {url}: {e.reason}") from None
        except ValueError as e:
            raise InputError(f"{opt}: {e}") from None
        if kind == "serial":
            key = ("serial", os.path.realpath(host), 0)
        elif port == 0:
            continue  # the system picks a free port: never a clash
        else:
            try:
                addr = socket.gethostbyname(host)
            except OSError:
                addr = host
            if addr.startswith("127.") or addr == "0.0.0.0":
                addr = "local"
            key = ("udp" if kind.startswith("udp") else "tcp", addr, port)
        if key in seen:
            raise InputError(f"{opt} {url} and {seen[key][0]} {seen[key][1]} are one endpoint "
                           "(give each link its own port or device)")
        seen[key] = (opt, url)


# --------------------------------------------------------------------------- library chatter


@contextlib.contextmanager
def _fd_capture():
    """Redirect file descriptors 1 and 2 (what compiled code prints with printf) into a
    temporary file for the block; yields a list that receives the captured text."""
    import tempfile

    got: list[str] = []
    try:
        saved = (os.dup(1), os.dup(2))
    except OSError:  # no usable descriptors (embedded interpreter): capture nothing
        yield got
        return
    with tempfile.TemporaryFile() as tmp:
        for stream in (sys.__stdout__, sys.__stderr__):
            with contextlib.suppress(Exception):
                stream.flush()
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield got
        finally:
            with contextlib.suppress(Exception):
                import ctypes

                ctypes.CDLL(None).fflush(None)  # C stdio buffers, before the fds go back
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            tmp.seek(0)
            got.append(tmp.read(1 << 20).decode("utf-8", "replace"))


@contextlib.contextmanager
def captured_output(source: str, sink: list, *, fds: bool = False):
    """Capture what library code prints inside the block.

    ``sys.stdout``/``sys.stderr`` writes and warnings, and with ``fds=True`` also
    what compiled code writes to file descriptors 1 and 2 (pymavlink's Cython
    DataFlash indexer prints "bad header ..." with printf). Each printed line
    becomes the warning ``"<source>: <line>"`` appended to ``sink`` (lines alike
    but for their numbers once, with a count; at most 20 kinds), so a command's
    stdout carries only its own output (pure JSON with ``--json``).
    """
    out = io.StringIO()
    old_out, old_err = sys.stdout, sys.stderr
    fd_text: list[str] = []
    with contextlib.ExitStack() as stack:
        if fds:
            fd_text = stack.enter_context(_fd_capture())
        sys.stdout = sys.stderr = out
        caught: list = []
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("default")
                # an unclosed file the garbage collector finds meanwhile is whatever object
                # it was, not what the parser says about this input (the loaders' own files
                # are checked closed in tests/test_logs_damage.py)
                warnings.simplefilter("ignore", ResourceWarning)
                yield sink
        finally:
            sys.stdout, sys.stderr = old_out, old_err
            stack.close()
            lines = [x.strip() for x in out.getvalue().split("\n") if x.strip()]
            lines += [" ".join(str(w.message).split()) for w in caught]
            for chunk in fd_text:
                lines += [x.strip() for x in chunk.splitlines() if x.strip()]
            from steadyaim.io.logs._assemble import group_printed

            sink.extend(group_printed(lines, source))


def _damaged(path, what: str, e: BaseException) -> InputError:
    """The error for a parser's internal failure ``e`` on the file ``path``."""
    detail = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    return InputError(f"{path}: {what}, damaged or not a supported format ({detail[:200]})")


def load_log_checked(path: str, *, progress=None):
    """:func:`steadyaim.io.logs.load_log` behind the CLI's rules.

    ``path`` must be a regular file; what the parsers print becomes warnings of the
    returned log; any failure of a parser on a damaged file becomes an
    :class:`InputError` naming the file (one line, exit 2).
    """
    from steadyaim.io.logs import load_log

    regular_file(path, "log file")
    chatter: list[str] = []
    try:
        # descriptors too, unless a progress bar is drawing on the terminal's stderr
        with captured_output("parser", chatter, fds=progress is None):
            log = load_log(path, progress=progress)
    except (InputError, FileNotFoundError, PermissionError, KeyboardInterrupt, MemoryError):
        raise
    except ValueError as e:  # LogFormatError and the readers' own checks name the problem
        msg = str(e)
        raise InputError(msg if str(path) in msg else f"{path}: {msg}") from None
    except Exception as e:  # a parser's internal failure on a damaged file
        if os.environ.get(DEBUG_ENV):
            raise
        raise _damaged(path, "cannot read the log", e) from None
    if chatter:
        log.warnings.extend(chatter)
    return log


# --------------------------------------------------------------------------- errors


def error_line(e: BaseException) -> str:
    """The one line printed for an input error ``e`` (an OSError as ``file: reason``)."""
    if isinstance(e, OSError) and e.strerror and e.filename:
        return f"{e.filename}: {e.strerror}"
    msg = " ".join(str(e).split())  # one line, whatever the message held
    return msg or type(e).__name__


def print_warnings(messages) -> None:
    """Each message as one ``steadyaim: warning: ...`` line on stderr."""
    for m in messages:
        print(f"steadyaim: warning: {m}", file=sys.stderr)


def internal_error_line(e: BaseException) -> str:
    detail = " ".join(str(e).split())[:300]
    return (f"internal error: {type(e).__name__}{': ' + detail if detail else ''} (a bug in "
            f"steadyaim; {DEBUG_ENV}=1 shows the traceback)")


# --------------------------------------------------------------------------- option checks in run()


def check_option(value, option: str, *, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, hi_open: bool = False, unit: str = ""):
    """``value`` of ``option`` (None passes) finite and within range, else InputError
    naming the option: ``--duration must be > 0 s; got 0``."""
    if value is None:
        return None
    try:
        return finite_number(value, option, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
    except InputError as e:
        msg = str(e)
        if unit and " must be finite" not in msg:
            msg = msg.replace("; got", f" {unit}; got", 1)
        raise InputError(msg) from None


def call_quietly(fn, *args, path=None, what: str = "input file", **kw):
    """``fn(*args, **kw)`` with what it prints (Python and file descriptors) captured;
    returns ``(result, warnings)``. With ``path``, the path is first checked to be a
    regular file, and a failure that is not a ValueError/OSError (a parser's internal
    error on a damaged file) becomes an InputError naming it."""
    if path is not None:
        regular_file(path, what)
    chatter: list[str] = []
    try:
        with captured_output("parser", chatter, fds=True):
            res = fn(*args, **kw)
    except (ValueError, OSError, KeyboardInterrupt, MemoryError):
        raise
    except Exception as e:
        if path is None or os.environ.get(DEBUG_ENV):
            raise
        raise _damaged(path, "cannot be read", e) from None
    return res, chatter
