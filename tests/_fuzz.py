"""Shared machinery of the fuzz suite (tests/test_fuzz_*.py): run one CLI command in
process under a watchdog and check the contract of docs/errors.md for its result.

The contract, for every input however bad:
- exit 0 (or 1, "done, nothing usable") with well-formed output, or exit 2 with exactly
  one ``error:`` line on stderr that names the input (an option or a file given);
- never a traceback, never an internal error (exit 3);
- ``--json``: stdout parses as one JSON object without NaN or Infinity;
- finishes within a time bound (CPU time, and a wider wall-clock bound).

Examples per test: ``STEADYAIM_FUZZ_EXAMPLES`` (default small, for CI); the seed is
fixed (``derandomize=True`` in the profile of tests/conftest.py), so a failure
reproduces.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import signal
import threading
from dataclasses import dataclass

from hypothesis import HealthCheck, settings

#: Examples per fuzz test; raise it for a long run, e.g. STEADYAIM_FUZZ_EXAMPLES=2000.
EXAMPLES = int(os.environ.get("STEADYAIM_FUZZ_EXAMPLES", "0") or 0)


def fuzz_settings(default: int):
    """Hypothesis settings of one fuzz test: ``default`` examples unless the env var says."""
    return settings(
        max_examples=EXAMPLES or default,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                               HealthCheck.function_scoped_fixture],
    )


class Hang(BaseException):
    """Raised by the watchdog; a BaseException so the CLI's catch-all cannot swallow it."""


@dataclass
class Result:
    argv: list
    rc: int
    out: str
    err: str


@contextlib.contextmanager
def watchdog(seconds: float, wall_factor: float = 10.0):
    """Interrupt the block with :class:`Hang` after ``seconds`` of CPU time (SIGPROF:
    a busy loop, independent of how loaded the machine is) or ``wall_factor`` times
    that in wall-clock time (SIGALRM: a read that blocks forever). Main thread only."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal,
                                                                                 "setitimer"):
        yield
        return

    def on_timer(signum, frame):
        kind = "CPU" if signum == signal.SIGPROF else "wall-clock"
        raise Hang(f"did not finish within its {kind} bound")

    old = (signal.signal(signal.SIGALRM, on_timer), signal.signal(signal.SIGPROF, on_timer))
    signal.setitimer(signal.ITIMER_PROF, seconds)
    signal.setitimer(signal.ITIMER_REAL, seconds * wall_factor)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGALRM, old[0])
        signal.signal(signal.SIGPROF, old[1])


def run_cli(argv, *, timeout: float = 30.0) -> Result:
    """``steadyaim.cli.main(argv)`` in process, stdout/stderr captured, under a watchdog
    (``timeout`` s of CPU time, ten times that of wall-clock time).

    argparse's own usage errors exit through SystemExit; its code is the exit code.
    """
    from steadyaim.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), watchdog(timeout):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    return Result([str(a) for a in argv], rc, out.getvalue(), err.getvalue())


def _no_constant(name):
    raise ValueError(f"JSON holds {name}")


def _finite_floats(o, path="$"):
    if isinstance(o, float):
        assert math.isfinite(o), f"non-finite number at {path}"
    elif isinstance(o, dict):
        for k, v in o.items():
            _finite_floats(v, f"{path}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            _finite_floats(v, f"{path}[{i}]")


_ERROR_LINE = re.compile(r"^steadyaim( \w+)?: error: ")


def _input_names(argv) -> list[str]:
    """What an error line may name: the options given and the files / paths given."""
    names = []
    for a in argv[1:]:
        if a.startswith("--"):
            names.append(a.split("=", 1)[0])
        elif os.sep in a or a.endswith((".csv", ".toml", ".ulg", ".bin", ".tlog", ".txt")):
            names.append(a)
            names.append(os.path.basename(a))
    return [n for n in names if n]


def check_contract(r: Result, *, names=None) -> None:
    """Assert the contract of the module docstring for one run."""
    where = f"argv={r.argv!r}\nrc={r.rc}\nstdout={r.out[:800]!r}\nstderr={r.err[:1500]!r}"
    assert "Traceback" not in r.err and "Traceback" not in r.out, where
    assert r.rc in (0, 1, 2), where  # 3 = internal error: a bug
    lines = [x for x in r.err.splitlines() if x.strip()]
    errors = [x for x in lines if _ERROR_LINE.match(x)]
    if r.rc == 2:
        assert len(errors) == 1, where
        others = [x for x in lines if x not in errors and not x.startswith("steadyaim: warning:")]
        assert not others, where
        cands = names if names is not None else _input_names(r.argv)
        assert any(n in errors[0] for n in cands), f"error names none of {cands}\n{where}"
        if "--json" in r.argv:
            assert r.out.strip() == "", where  # no half object before the error
        return
    assert not errors, where
    if "--json" in r.argv:
        try:
            obj = json.loads(r.out, parse_constant=_no_constant)
        except ValueError as e:
            raise AssertionError(f"--json output does not parse ({e})\n{where}") from None
        assert isinstance(obj, dict), where
        _finite_floats(obj)


@contextlib.contextmanager
def unreadable(name: str, content: bytes = b"", *, directory: bool = False):
    """A file (or, ``directory=True``, a directory holding one file of ``content``) that the
    block cannot read: yields its path.

    Mode 000 is enough for an ordinary user. Root reads any file whatever its mode, so as
    root the block also runs with the effective uid of ``nobody`` (the real uid stays 0,
    and the effective one is restored after the block). Everything the block needs must
    then be imported before it: the interpreter and the numba cache are not readable or
    writable by ``nobody``. The path lies in a fresh directory under the system temporary
    directory that everyone may search (pytest's ``tmp_path`` is private to its owner), so
    ``stat`` still works and only opening (listing) fails. Skips when the file turns out
    readable all the same (a platform without these permissions).
    """
    import shutil
    import tempfile
    from pathlib import Path

    base = Path(tempfile.mkdtemp(prefix="steadyaim-unreadable-"))
    p = base / name
    try:
        base.chmod(0o755)
        if directory:
            p.mkdir()
            (p / "log.bin").write_bytes(content)
        else:
            p.write_bytes(content)
        p.chmod(0)
        drop = os.geteuid() == 0
        if drop:
            import pwd

            try:
                nobody = pwd.getpwnam("nobody").pw_uid
            except KeyError:
                nobody = 65534
            os.seteuid(nobody)
        try:
            try:
                if directory:
                    os.listdir(p)
                else:
                    open(p, "rb").close()
            except PermissionError:
                pass
            else:
                import pytest

                pytest.skip("cannot make a file unreadable here")
            yield p
        finally:
            if drop:
                os.seteuid(0)
    finally:
        p.chmod(0o700)
        shutil.rmtree(base, ignore_errors=True)
