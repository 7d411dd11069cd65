"""DataFlash reading: ``steadyaim.io.logs.dataflash_fast.read_records`` and the whole
loader ``load_dataflash`` against pymavlink.

Records: both read the message types replay needs (``REPLAY_TYPES``) from every
shared ArduPilot ``.bin`` log. pymavlink: ``DFReader_binary`` (with its Cython
indexer) and a ``recv_match(type=REPLAY_TYPES)`` loop — once with no field access
(its floor) and once reading every field (``to_dict``, what a loader needs). The
fast reader returns every field of those types as numpy columns.

Loader: ``load_dataflash(p, reader="fast")`` (the default for a binary log, what
``replay``, ``info`` and ``fleet`` call) against ``reader="pymavlink"`` (the
loader before issue 14): the whole ``FlightLog`` — records, time base, sessions,
GPS screening, positions on the attitude times — identical either way
(tests/test_dataflash_reader.py).

Throughput is MB of log file per second; the ratio is fast / pymavlink (goal for
the record reader >= 10x, issue 14).

tlog (issue 25): the tlogs in tests/data, then the SITL tlogs in ../shared (bigger),
each set in the same run: a bare pymavlink loop (``mavlink_connection(path)`` +
``recv_match()`` until None, every message), the tlog stage's pymavlink reader
(``mavmmaplog`` + ``recv_match(type=...)``), ``tlog_fast.read_records`` (the same
messages, tests/test_tlog_fast.py), and the whole ``load_tlog`` on either reader.
"""

from __future__ import annotations

import functools
import io
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

from _timing import median_time, row

from steadyaim.io.logs.dataflash import REPLAY_TYPES
from steadyaim.io.logs.dataflash_fast import read_records

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "ardupilot"


def logs() -> list[Path]:
    """The shared ArduPilot logs (../shared), else the project's test copies."""
    for d in (SHARED, ROOT.parent.parent / "shared" / "data" / "ardupilot",
              ROOT / "tests" / "data" / "ardupilot"):
        found = sorted(d.glob("*.bin")) if d.is_dir() else []
        if found:
            return found
    return []


def _pymavlink(p: Path, fields: bool) -> int:
    from pymavlink import DFReader

    sink = io.StringIO()
    n = 0
    with redirect_stdout(sink), redirect_stderr(sink):
        m = DFReader.DFReader_binary(str(p), zero_time_base=False)
        types = list(REPLAY_TYPES)
        while True:
            msg = m.recv_match(type=types)
            if msg is None:
                break
            if fields:
                msg.to_dict()
            n += 1
    return n


def run(quick: bool = False) -> list[dict]:
    files = logs()
    size = sum(p.stat().st_size for p in files)
    mb = size / 1e6
    rep = 3 if quick else 7
    print(f"  {len(files)} logs, {mb:.2f} MB: {', '.join(p.name for p in files)}")
    read_records(files[0])  # compile / load the scan kernel
    t_fast = median_time(lambda: [read_records(p) for p in files], repeat=rep)
    t_pm = median_time(lambda: [_pymavlink(p, False) for p in files], repeat=max(3, rep // 2),
                       warmup=0)
    t_pmf = median_time(lambda: [_pymavlink(p, True) for p in files], repeat=max(3, rep // 2),
                        warmup=0)
    out = [
        row("pymavlink recv_match (no field access)", t_pm, per="all logs",
            mb_per_s=mb / t_pm),
        row("pymavlink recv_match + every field (to_dict)", t_pmf, per="all logs",
            mb_per_s=mb / t_pmf),
        row("steadyaim dataflash_fast.read_records", t_fast, per="all logs",
            mb_per_s=mb / t_fast, ratio_vs_pymavlink=t_pm / t_fast,
            ratio_vs_pymavlink_fields=t_pmf / t_fast),
    ]
    print(f"  fast reader: {t_pm / t_fast:.1f}x pymavlink's throughput "
          f"({t_pmf / t_fast:.1f}x with the fields read); goal >= 10x")
    out += _loader(files, mb, rep)
    for label, tlogs in _tlogs():
        out += _tlog(label, tlogs, rep)
    return out


def _tlogs() -> list[tuple[str, list[Path]]]:
    """(label, files): the tests/data tlogs, and the shared SITL ones where present."""
    sets = [("tests/data tlogs", sorted((ROOT / "tests" / "data").rglob("*.tlog")))]
    for d in (ROOT.parent / "shared" / "sitl", ROOT.parent.parent / "shared" / "sitl"):
        if d.is_dir():
            sets.append(("shared SITL tlogs", sorted(d.rglob("*.tlog"))))
            break
    return [(label, files) for label, files in sets if files]


def _tlog(label: str, files: list[Path], rep: int) -> list[dict]:
    """tlog reading on one set of files: pymavlink loops against the fast reader and the
    compiled PyPI reader (:func:`_ftp`), then the loader on each reader (interleaved
    repeats), then the same per file (:func:`_tlog_files`)."""
    import statistics
    import time

    from pymavlink import mavutil

    from steadyaim.io.logs._series import LogFormatError
    from steadyaim.io.logs.tlog import _TYPES, load_tlog
    from steadyaim.io.logs.tlog_fast import read_records

    mb = sum(p.stat().st_size for p in files) / 1e6
    print(f"  {label}: {len(files)} files, {mb:.2f} MB: {', '.join(p.name for p in files)}")
    ftp, ftp_note = _ftp()

    def bare():
        for p in files:
            m = mavutil.mavlink_connection(str(p))
            while m.recv_match() is not None:
                pass
            m.close()

    def mmap():
        for p in files:
            m = mavutil.mavmmaplog(str(p))
            while m.recv_match(type=_TYPES) is not None:
                pass
            m.close()

    def load(reader):
        t0 = time.perf_counter()
        for p in files:
            try:
                load_tlog(p, reader=reader)
            except LogFormatError:  # a tlog without vehicle attitude (a gimbal's link)
                pass
        return time.perf_counter() - t0

    read_records(files[0], _TYPES)  # compile / load the kernels
    reps = max(3, rep // 2)
    t_bare = median_time(bare, repeat=reps)
    t_mmap = median_time(mmap, repeat=reps)
    times: dict[str, list[float]] = {"fast": [], "pymavlink": [], "records": [], "ftp": []}

    def timed(key, fn):
        t0 = time.perf_counter()
        fn()
        times[key].append(time.perf_counter() - t0)

    load("fast")
    if ftp:
        _ftp_read(ftp, files[0], _TYPES)
    for _ in range(max(reps, rep)):  # interleaved: a change of the machine's load hits all
        timed("records", lambda: [read_records(p, _TYPES) for p in files])
        if ftp:
            timed("ftp", lambda: [_ftp_read(ftp, p, _TYPES) for p in files])
        times["fast"].append(load("fast"))
    for _ in range(reps):
        times["pymavlink"].append(load("pymavlink"))
    med = {k: statistics.median(v) for k, v in times.items() if v}
    t_fast, t_lpm, t_lf = med["records"], med["pymavlink"], med["fast"]
    out = [
        row(f"{label}: bare pymavlink loop (every message)", t_bare, per="all files",
            mb_per_s=mb / t_bare),
        row(f"{label}: pymavlink mavmmaplog recv_match(type)", t_mmap, per="all files",
            mb_per_s=mb / t_mmap),
        row(f"{label}: steadyaim tlog_fast.read_records", t_fast, per="all files",
            mb_per_s=mb / t_fast, ratio_vs_mmaplog=t_mmap / t_fast,
            ratio_vs_bare=t_bare / t_fast,
            **({"ratio_vs_fasttlogparser": med["ftp"] / t_fast} if ftp else {})),
    ]
    if ftp:
        out.append(row(f"{label}: fasttlogparser {FTP_VERSION} parseTLog(whitelist)",
                       med["ftp"], per="all files", mb_per_s=mb / med["ftp"],
                       ratio_vs_mmaplog=t_mmap / med["ftp"]))
    else:
        out.append({"name": f"{label}: fasttlogparser {FTP_VERSION}", "unavailable": ftp_note})
        print(f"  fasttlogparser not compared: {ftp_note}")
    out += [
        row(f"{label}: load_tlog(reader='pymavlink')", t_lpm, per="all files",
            mb_per_s=mb / t_lpm),
        row(f"{label}: load_tlog(reader='fast') (default)", t_lf, per="all files",
            mb_per_s=mb / t_lf, ratio_vs_pymavlink=t_lpm / t_lf,
            **({"ratio_vs_fasttlogparser": med["ftp"] / t_lf} if ftp else {})),
    ]
    print(f"  {label}: loader {mb / t_lf:.1f} MB/s on the fast reader, {mb / t_lpm:.1f} MB/s "
          f"on pymavlink ({t_lpm / t_lf:.1f}x); goal >= 20 MB/s"
          + (f"; fasttlogparser {mb / med['ftp']:.1f} MB/s: read_records "
             f"{med['ftp'] / t_fast:.2f}x its throughput, the whole loader "
             f"{med['ftp'] / t_lf:.2f}x" if ftp else ""))
    return out + _tlog_files(label, files, rep, ftp)


def _tlog_files(label: str, files: list[Path], rep: int, ftp) -> list[dict]:
    """Per file, interleaved repeats: ``load_log`` (as a user calls it: the format detected,
    ``reader="auto"``), ``tlog_fast.read_records`` and fasttlogparser; and the messages of
    the loader's types each returns against pymavlink's ``mavmmaplog`` (the reference),
    on the file and on seeded bit-flipped copies (:func:`_flipped`)."""
    import statistics
    import tempfile
    import time

    from steadyaim.io.logs import load_log
    from steadyaim.io.logs._series import LogFormatError
    from steadyaim.io.logs.tlog import _TYPES
    from steadyaim.io.logs.tlog_fast import read_records

    out = []
    reps = max(9, 2 * rep)
    for p in files:
        mb = p.stat().st_size / 1e6
        times: dict[str, list[float]] = {"load_log": [], "records": [], "ftp": []}

        refused: list[str] = []

        def load_log_or_none(p=p, refused=refused):
            try:
                load_log(p)
            except LogFormatError as e:  # no vehicle attitude: timed all the same
                refused[:] = [str(e).split(": ", 1)[-1]]

        fns = {"load_log": load_log_or_none, "records": lambda p=p: read_records(p, _TYPES)}
        if ftp:
            fns["ftp"] = lambda p=p: _ftp_read(ftp, p, _TYPES)
        for fn in fns.values():
            fn()
        for _ in range(reps):
            for k, fn in fns.items():
                t0 = time.perf_counter()
                fn()
                times[k].append(time.perf_counter() - t0)
        med = {k: statistics.median(v) for k, v in times.items() if v}
        r = row(f"{label}: {p.name} ({mb * 1e3:.0f} kB): load_log", med["load_log"],
                per="file", mb_per_s=mb / med["load_log"],
                read_records_mb_per_s=mb / med["records"],
                **({"fasttlogparser_mb_per_s": mb / med["ftp"],
                    "load_log_vs_fasttlogparser": med["ftp"] / med["load_log"],
                    "read_records_vs_fasttlogparser": med["ftp"] / med["records"]}
                   if ftp else {}))
        if refused:
            r["load_log_refused"] = refused[0]
            print(f"    (load_log refuses it: {refused[0]})")
        with tempfile.TemporaryDirectory() as tmp:
            r["messages"] = [_recovered(p, "as is", ftp, _TYPES)]
            for seed, q in _flipped(p, Path(tmp)):
                r["messages"].append(_recovered(q, f"{_flips(p)} bit flips, seed {seed}", ftp,
                                                _TYPES))
        for m in r["messages"]:
            print(f"    {m['copy']}: pymavlink {m['pymavlink']} messages; steadyaim "
                  f"{m['steadyaim']} (lost {m['steadyaim_lost']})"
                  + (f"; fasttlogparser {m['fasttlogparser']} (lost "
                     f"{m['fasttlogparser_lost']})" if ftp else ""))
        out.append(r)
    return out


#: bytes of a file per bit flipped in each damaged copy (at least 20 flips), and how many
#: seeded copies
_BYTES_PER_FLIP, _COPIES = 4000, 3


def _flipped(p: Path, tmp: Path) -> list[tuple[int, Path]]:
    """Seeded copies of ``p`` with random bits flipped (:func:`_flips` of them, as
    tests/test_tlog_fast.py damages its copies): ``[(seed, path), ...]``."""
    import numpy as np

    raw = p.read_bytes()
    out = []
    for seed in range(_COPIES):
        rng = np.random.default_rng(seed)
        b = bytearray(raw)
        for _ in range(_flips(p)):
            b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
        q = tmp / f"{p.stem}-flip{seed}.tlog"
        q.write_bytes(bytes(b))
        out.append((seed, q))
    return out


def _flips(p: Path) -> int:
    return max(20, p.stat().st_size // _BYTES_PER_FLIP)


def _recovered(p: Path, copy: str, ftp, types) -> dict:
    """Messages of ``types`` per reader in ``p``: pymavlink's ``mavmmaplog`` +
    ``recv_match(type=...)`` (the reference), the fast reader's, fasttlogparser's, and how
    many of pymavlink's each lacks (per type, summed)."""
    from collections import Counter

    from pymavlink import mavutil

    from steadyaim.io.logs.tlog_fast import read_records

    ref: Counter = Counter()
    try:
        m = mavutil.mavmmaplog(str(p))
        while (msg := m.recv_match(type=types)) is not None:
            ref[msg.get_type()] += 1
        m.close()
    except (AttributeError, IndexError):  # pymavlink's indexer fails on this copy
        return {"copy": copy, "pymavlink": "fails", "steadyaim": "refuses", "steadyaim_lost": 0,
                "fasttlogparser": None, "fasttlogparser_lost": None}
    ours = Counter({t: len(c["_seq"]) for t, c in read_records(p, types).messages.items()})
    out = {"copy": copy, "pymavlink": sum(ref.values()), "steadyaim": sum(ours.values()),
           "steadyaim_lost": sum(max(0, n - ours[t]) for t, n in ref.items())}
    if ftp:
        theirs = Counter({t: len(next(iter(cols.values()))) if cols else 0
                          for t, cols in _ftp_read(ftp, p, types).items()})
        out["fasttlogparser"] = sum(theirs.values())
        out["fasttlogparser_lost"] = sum(max(0, n - theirs[t]) for t, n in ref.items())
    return out


#: The compiled PyPI tlog reader compared (issue 25), the version its figures are for.
FTP_VERSION = "1.1.1"


def _ftp():
    """``(fasttlogparser module or None, note)``. Imported where installed; else built from
    the registry's sdist (its only form there) in a throwaway venv kept under the user's
    cache (``~/.cache/steadyaim-bench``): its CMake build runs ``python -m pip install``
    into the build tree (the mavlink generator's requirements), which pip's isolated build
    environment lacks, so it is built as its README says, ``--no-build-isolation``, after
    its declared build requirements (scikit-build-core, pybind11). The venv's
    ``site-packages`` is appended to ``sys.path`` (the same interpreter: the extension is
    built for it); the note says what failed where it cannot be had."""
    import importlib
    import os
    import subprocess
    import sys

    try:
        return importlib.import_module("fasttlogparser"), "installed"
    except ImportError:
        pass
    tag = f"py{sys.version_info[0]}{sys.version_info[1]}"
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "steadyaim-bench"
    venv = root / f"fasttlogparser-{FTP_VERSION}-{tag}"
    py = venv / "bin" / "python"
    site = (venv / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
            / "site-packages")
    if not (site / "fasttlogparser").is_dir():
        print(f"  building fasttlogparser {FTP_VERSION} from its sdist in {venv} (once, ~2 min)")
        steps = [
            [sys.executable, "-m", "venv", "--clear", str(venv)],
            [str(py), "-m", "pip", "install", "-q", "scikit-build-core", "pybind11"],
            [str(py), "-m", "pip", "install", "-q", "--no-build-isolation",
             f"fasttlogparser=={FTP_VERSION}"],
        ]
        for cmd in steps:
            try:
                r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            except (OSError, subprocess.TimeoutExpired) as e:
                return None, f"`{' '.join(cmd[1:])}` failed: {type(e).__name__}: {e}"
            if r.returncode:
                tail = [ln for ln in (r.stderr or r.stdout).splitlines()
                        if ln.strip() and not ln.startswith("WARNING: Location")][-3:]
                return None, f"`{' '.join(cmd[1:])}` exited {r.returncode}: " + " | ".join(tail)
    sys.path.append(str(site))
    try:
        return importlib.import_module("fasttlogparser"), f"built in {venv}"
    except ImportError as e:
        return None, f"built in {venv}, but it does not import: {e}"


@functools.lru_cache(maxsize=1)
def _libc():
    import ctypes

    return ctypes.CDLL(None)


def _ftp_read(ftp, p: Path, types) -> dict:
    """``fasttlogparser.parseTLog(p, whitelist=types)``'s messages (name -> field -> array);
    what it prints (``BAD_CRC`` lines, to the C++ stdout) goes to /dev/null."""
    import os
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        return ftp.parseTLog(str(p), whitelist=list(types))[0]
    finally:
        _libc().fflush(None)  # its lines still in C's stdout buffer go to /dev/null too
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def _loader(files: list[Path], mb: float, rep: int) -> list[dict]:
    """The whole DataFlash loader on each reader, interleaved repeats (a change of the
    machine's load hits both)."""
    import statistics
    import time

    from steadyaim.io.logs.dataflash import load_dataflash

    def load_all(reader: str) -> float:
        t0 = time.perf_counter()
        for p in files:
            load_dataflash(p, reader=reader)
        return time.perf_counter() - t0

    def bare_all() -> float:
        t0 = time.perf_counter()
        for p in files:
            _pymavlink(p, False)
        return time.perf_counter() - t0

    load_all("fast")  # warm: compiled kernels, imports
    load_all("pymavlink")
    times: dict[str, list[float]] = {"fast": [], "pymavlink": [], "bare": []}
    for _ in range(max(5, rep)):
        times["bare"].append(bare_all())
        for reader in ("pymavlink", "fast"):
            times[reader].append(load_all(reader))
    t_pm, t_fast = statistics.median(times["pymavlink"]), statistics.median(times["fast"])
    t_bare = statistics.median(times["bare"])
    out = [
        row("load_dataflash(reader='pymavlink') (whole loader)", t_pm, per="all logs",
            mb_per_s=mb / t_pm, ratio_vs_bare_pymavlink_loop=t_pm / t_bare,
            bare_pymavlink_loop_s=t_bare),
        row("load_dataflash(reader='fast') (whole loader, default)", t_fast, per="all logs",
            mb_per_s=mb / t_fast, ratio_vs_pymavlink=t_pm / t_fast),
    ]
    print(f"  loader: {t_pm / t_fast:.1f}x with the fast reader "
          f"(pymavlink {mb / t_pm:.0f} MB/s, fast {mb / t_fast:.0f} MB/s)")
    print(f"  reader='pymavlink' / a bare recv_match loop over the same types, no field "
          f"access (interleaved): {t_pm / t_bare:.2f} (issue 25: <= 1)")
    return out


if __name__ == "__main__":
    run()
