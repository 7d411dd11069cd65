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
    """tlog reading on one set of files: pymavlink loops against the fast reader, then the
    loader on each reader (interleaved repeats)."""
    import statistics
    import time

    from pymavlink import mavutil

    from steadyaim.io.logs._series import LogFormatError
    from steadyaim.io.logs.tlog import _TYPES, load_tlog
    from steadyaim.io.logs.tlog_fast import read_records

    mb = sum(p.stat().st_size for p in files) / 1e6
    print(f"  {label}: {len(files)} files, {mb:.2f} MB: {', '.join(p.name for p in files)}")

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
    t_fast = median_time(lambda: [read_records(p, _TYPES) for p in files], repeat=rep)
    load("fast")
    times: dict[str, list[float]] = {"fast": [], "pymavlink": []}
    for _ in range(reps):
        for reader in ("pymavlink", "fast"):
            times[reader].append(load(reader))
    t_lpm, t_lf = statistics.median(times["pymavlink"]), statistics.median(times["fast"])
    out = [
        row(f"{label}: bare pymavlink loop (every message)", t_bare, per="all files",
            mb_per_s=mb / t_bare),
        row(f"{label}: pymavlink mavmmaplog recv_match(type)", t_mmap, per="all files",
            mb_per_s=mb / t_mmap),
        row(f"{label}: steadyaim tlog_fast.read_records", t_fast, per="all files",
            mb_per_s=mb / t_fast, ratio_vs_mmaplog=t_mmap / t_fast,
            ratio_vs_bare=t_bare / t_fast),
        row(f"{label}: load_tlog(reader='pymavlink')", t_lpm, per="all files",
            mb_per_s=mb / t_lpm),
        row(f"{label}: load_tlog(reader='fast') (default)", t_lf, per="all files",
            mb_per_s=mb / t_lf, ratio_vs_pymavlink=t_lpm / t_lf),
    ]
    print(f"  {label}: loader {mb / t_lf:.1f} MB/s on the fast reader, {mb / t_lpm:.1f} MB/s "
          f"on pymavlink ({t_lpm / t_lf:.1f}x); goal >= 20 MB/s")
    return out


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
