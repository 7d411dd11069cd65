"""The DataFlash loader on its fast record reader equals the loader on pymavlink (the oracle).

``load_dataflash(p, reader="fast")`` reads the records with
``steadyaim.io.logs.dataflash_fast`` (numpy columns of whole message types);
``reader="pymavlink"`` steps through pymavlink's ``DFReader`` record by record, as
the loader did before. Everything after the record reading is the same code, so
the two must give the same ``FlightLog`` **bit for bit**: the fast reader's
values equal pymavlink's exactly (``tests/test_dataflash_fast.py``: float32
fields widened to float64, scaled fields divided by the same float64 constant,
integers as integers), and the record order (``seq``) that places untimed
records and boot sessions is the same. So every array is compared with
``np.array_equal`` (NaN equal to NaN), every other field with ``==`` —
attitude, positions and their altitude source, GPS fixes and flags, gyro,
gimbals, per-stream statistics, boot sessions, metadata and the warnings, in
order (the fast reader reports skipped bytes in pymavlink's printed words).

Logs: every DataFlash ``.bin`` in tests/data (and the full shared one where
../shared sits beside the checkout), ArduCopter 3.1 (2014) records in binary
form, with and without a time field in ATT, two logs in one file (two boot
sessions), and damaged copies: cut mid-record, junk inserted, junk overwriting
records, zeros, an undefined message type, garbage at the end — fixed ones and
seeded random ones.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
from test_logs_dataflash_old import OLD, text_to_bin

from steadyaim.cli import main
from steadyaim.io.logs import LogFormatError, load_log
from steadyaim.io.logs import dataflash as df
from steadyaim.io.logs._assemble import captured_output, group_printed
from steadyaim.io.logs.dataflash import load_dataflash, read_dataflash
from steadyaim.io.logs.dataflash_fast import read_records

DATA = Path(__file__).parent / "data"
ARDU = DATA / "ardupilot"
_ROOT = Path(__file__).resolve().parents[1]
SHARED = next((d / "shared" / "data" / "ardupilot" for d in (_ROOT.parent, _ROOT.parent.parent)
               if (d / "shared" / "data" / "ardupilot").is_dir()), _ROOT / "no-shared")
BINS = sorted(ARDU.glob("*.bin")) + sorted(
    p for p in (SHARED.glob("*.bin") if SHARED.is_dir() else ()) if not (ARDU / p.name).exists())
SMALL = ARDU / "center_0003_first200k.bin"
UOB = ARDU / "uob_2023-07-06_10-12-18_first1200k.bin"
PILOT = ARDU / "pilot_0004.bin"


def assert_same(a, b, where="log"):
    """``a`` and ``b`` equal field by field, arrays exactly (NaN == NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, (where, a.shape, b.shape, a.dtype,
                                                           b.dtype)
        eq = np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
        assert eq, f"{where}: differ at {np.flatnonzero(~np.isclose(a, b, equal_nan=True))[:5]}" \
            if a.dtype.kind in "fc" else where
    elif dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, list(a), list(b))
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), (where, a, b)
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b), where
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


_SKIPPED = re.compile(r"parser: Skipped (\d+) bad bytes in log at offset (\d+)")
_SKIPPED_SUM = re.compile(r"corrupted log: (\d+) bad byte\(s\) skipped while reading")
_BAD = re.compile(r"corrupted log: (\d+) byte\(s\) that do not start a DataFlash record "
                  r"skipped between offsets (\d+) and (\d+)")


def equivalent_warnings(ref: list[str], fast: list[str]) -> list[str]:
    """``ref`` (pymavlink's) without what only pymavlink's clock set-up prints, after checking
    that the fast reader's warnings report the same bytes.

    pymavlink's ``init_clock`` reads the start of the file record by record, not through
    its index; junk there also gets ``Skipped N bad bytes at offset X`` (a second report
    of bytes its indexer already printed as ``bad header``). Those lines must lie inside
    the ``bad header`` range both readers report; the rest must be identical.
    """
    bad = [tuple(map(int, m.groups())) for w in fast if (m := _BAD.match(w))]
    out = []
    for w in ref:
        m = _SKIPPED.match(w) or _SKIPPED_SUM.match(w)
        if m is None:
            out.append(w)
            continue
        assert bad, (w, fast)
        n_bad, lo, hi = bad[0]
        if m.re is _SKIPPED:
            n, at = map(int, m.groups())
            assert lo <= at and at + n - 1 <= hi, (w, bad)
        else:
            assert int(m.group(1)) <= n_bad, (w, bad)
    return out


def both(path):
    """(pymavlink, fast) FlightLogs of ``path``, asserted equal (warnings: equivalent)."""
    ref = load_dataflash(path, reader="pymavlink")
    fast = load_dataflash(path, reader="fast")
    ref.warnings = equivalent_warnings(ref.warnings, fast.warnings)
    assert_same(fast, ref)
    return ref, fast


def test_the_comparison_can_fail():
    a = load_dataflash(SMALL, reader="fast")
    b = load_dataflash(SMALL, reader="fast")
    assert_same(a, b)
    b.time[-1] = np.nextafter(b.time[-1], np.inf)  # one ulp
    with pytest.raises(AssertionError, match="time"):
        assert_same(a, b)
    b = load_dataflash(SMALL, reader="fast")
    b.warnings.append("x")
    with pytest.raises(AssertionError):
        assert_same(a, b)


@pytest.mark.parametrize("path", BINS, ids=lambda p: p.name)
def test_every_binary_log_loads_the_same_on_both_readers(path):
    ref, fast = both(path)
    assert len(fast) > (0 if path.name.startswith("truncated") else 100)
    # and the default (auto) loader is the fast one on a binary log
    assert_same(load_log(path), ref)


def test_auto_uses_the_fast_reader_on_binary_and_pymavlink_on_text(monkeypatch):
    calls = []
    real_fast, real_pm = df._collect_fast, df._collect_pymavlink
    monkeypatch.setattr(df, "_collect_fast", lambda *a: calls.append("fast") or real_fast(*a))
    monkeypatch.setattr(df, "_collect_pymavlink",
                        lambda *a: calls.append("pymavlink") or real_pm(*a))
    load_log(SMALL)
    load_log(DATA / OLD)
    assert calls == ["fast", "pymavlink"]
    monkeypatch.setenv(df.READER_ENV, "pymavlink")
    load_log(SMALL)
    assert calls[-1] == "pymavlink"
    monkeypatch.setenv(df.READER_ENV, "quick")
    with pytest.raises(ValueError, match="STEADYAIM_DATAFLASH_READER"):
        load_log(SMALL)
    with pytest.raises(ValueError, match="'slow'.*auto, fast, pymavlink"):
        load_dataflash(SMALL, reader="slow")


def test_text_log_is_read_by_pymavlink_and_refused_by_the_fast_reader():
    auto = load_dataflash(DATA / OLD)
    assert_same(auto, load_dataflash(DATA / OLD, reader="pymavlink"))
    assert auto.meta["dataflash_form"] == "text"
    with pytest.raises(LogFormatError, match="binary logs only"):
        load_dataflash(DATA / OLD, reader="fast")


def _old_text():
    return (DATA / OLD).read_text()


def _untimed_att(text: str) -> str:
    """The ArduCopter 3.1 log with ATT's time field removed (3.0/3.1 format), as
    test_logs_dataflash_old does to its text form."""
    out = []
    for ln in text.splitlines():
        parts = [p.strip() for p in ln.split(",")]
        if parts[0] == "FMT" and len(parts) > 3 and parts[3] == "ATT":
            ln = "FMT, 1, 15, ATT, ccccCC, DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw"
        elif parts[0] == "ATT":
            ln = ", ".join(["ATT"] + parts[2:])
        out.append(ln)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("form", ["gps-week-time", "att-untimed", "cut"])
def test_old_firmware_binary_logs(tmp_path, form):
    # ArduCopter 3.1: GPS TimeMS is GPS time of week, the boot clock is GPS.T
    text = _untimed_att(_old_text()) if form == "att-untimed" else _old_text()
    raw = text_to_bin(text)
    p = tmp_path / "old.bin"
    p.write_bytes(raw[: len(raw) - 7] if form == "cut" else raw)
    ref, fast = both(p)
    assert fast.meta["gps_time_base"].startswith("GPS.T")
    assert fast.meta["firmware"] == "ArduCopter V3.1.1 (681dafcf)"
    # the GPS fixes are on the boot clock (T), not 15.7 h away at the GPS week time
    assert abs(fast.gps.time[0] - fast.time[0]) < 60
    if form == "att-untimed":
        assert any("no time field" in w for w in fast.warnings)
    if form == "cut":
        assert any("truncat" in w or "mid-record" in w for w in fast.warnings)


def test_two_logs_in_one_file_are_the_same_two_sessions(tmp_path):
    p = tmp_path / "two.bin"
    p.write_bytes(PILOT.read_bytes() + SMALL.read_bytes())
    ref, fast = both(p)
    assert len(fast.sessions) == 2 and fast.sessions[1]["placed_by"] == "reference clock"
    assert_same(fast.session, ref.session)


def _insert(raw, at, b):
    return raw[:at] + b + raw[at:]


def _overwrite(raw, at, b):
    return raw[:at] + b + raw[at + len(b):]


def _fixed_damage(raw: bytes, o: int) -> dict:
    rng = np.random.default_rng(11)
    junk = rng.integers(0, 256, 300, dtype=np.uint8).tobytes()
    return {
        "cut mid-record": raw[: o + 7],
        "cut in the last 3 bytes of a record header": raw[: o + 2],
        "cut inside an FMT record": raw[:150],
        "junk inserted between records": _insert(raw, o, bytes(range(7)) * 5),
        "random junk inserted": _insert(raw, o, junk),
        "junk overwriting records": _overwrite(raw, o + 5, junk),
        "a header inside a record": _insert(raw, o + 10, b"\xa3\x95" + bytes(30)),
        "a block of zeros": _insert(raw, o, bytes(4096)),
        "an undefined message type": _insert(raw, o, b"\xa3\x95\xfe" + bytes(20)),
        "an undefined type in the last 528 bytes": raw + b"\xa3\x95\xfe" + bytes(20),
        "garbage at the end": raw + junk * 3,
        "short garbage at the end": raw + junk[:100],
        "zeros at the end (unused flash)": raw + bytes(8192),
    }


@pytest.mark.parametrize("damage", list(_fixed_damage(b"", 0)))
def test_damaged_copies_load_the_same(tmp_path, damage):
    raw = UOB.read_bytes()
    o = int(read_records(UOB).offsets["ATT"][100])
    p = tmp_path / "damaged.bin"
    p.write_bytes(_fixed_damage(raw, o)[damage])
    try:
        load_dataflash(p, reader="pymavlink")
    except LogFormatError as e:  # too little left: both refuse with the same words
        with pytest.raises(LogFormatError) as f:
            load_dataflash(p, reader="fast")
        assert str(f.value) == str(e)
        return
    _, fast = both(p)
    if "junk" in damage or "zeros" in damage.split(" (")[0] or "undefined message" in damage:
        assert any("corrupted log" in w for w in fast.warnings), fast.warnings


def test_seeded_random_damage_loads_the_same(tmp_path):
    # 24 seeded damages of a real log: cut, insert, overwrite or zero a random span
    raw = SMALL.read_bytes()
    rng = np.random.default_rng(20261215)
    kinds = []
    for k in range(24):
        kind = ("cut", "insert", "overwrite", "zeros")[k % 4]
        at = int(rng.integers(2_000, len(raw) - 100))
        n = int(rng.integers(1, 600))
        junk = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        bad = {"cut": raw[:at], "insert": _insert(raw, at, junk),
               "overwrite": _overwrite(raw, at, junk), "zeros": _overwrite(raw, at, bytes(n))}[kind]
        p = tmp_path / f"d{k}.bin"
        p.write_bytes(bad)
        try:
            ref = load_dataflash(p, reader="pymavlink")
        except LogFormatError as e:
            with pytest.raises(LogFormatError, match="."):
                load_dataflash(p, reader="fast")
            kinds.append((kind, str(e)[:40]))
            continue
        fast = load_dataflash(p, reader="fast")
        ref.warnings = equivalent_warnings(ref.warnings, fast.warnings)
        assert_same(fast, ref, f"{kind} at {at} ({n} bytes)")
        kinds.append((kind, len(ref)))
    assert sum(isinstance(x[1], int) for x in kinds) >= 20


def test_records_and_their_warnings_equal_at_the_record_level(tmp_path):
    # read_dataflash alone: the pymavlink records plus what load_dataflash makes of its prints
    raw = UOB.read_bytes()
    o = int(read_records(UOB).offsets["ATT"][100])
    p = tmp_path / "d.bin"
    p.write_bytes(_overwrite(raw, o + 5, np.random.default_rng(3).integers(
        0, 256, 400, dtype=np.uint8).tobytes()))
    with captured_output() as printed:
        ref = read_dataflash(p, reader="pymavlink")
    assert any(ln.startswith("bad header") for ln in printed)
    ref.warnings += df.summarize_pymavlink(printed) + group_printed(printed)
    fast = read_dataflash(p, reader="fast")
    ref.warnings = equivalent_warnings(ref.warnings, fast.warnings)
    assert_same(fast, ref)


def test_a_log_the_fast_reader_refuses_is_read_by_pymavlink_under_auto(tmp_path):
    # GPS's FMT record says its records are one byte longer than its format string packs:
    # the fast reader cannot lay them out; auto reads the log as pymavlink does
    raw = bytearray(SMALL.read_bytes())
    r = read_records(SMALL)
    gps = r.formats["GPS"]
    fmt_offsets = [o for o in range(0, 20000) if raw[o:o + 3] == b"\xa3\x95\x80"
                   and raw[o + 3] == gps.type]
    assert fmt_offsets
    for o in fmt_offsets:
        raw[o + 4] = gps.length + 1
    p = tmp_path / "odd.bin"
    p.write_bytes(bytes(raw))
    with pytest.raises(LogFormatError, match="GPS"):
        load_dataflash(p, reader="fast")
    try:
        ref = load_dataflash(p, reader="pymavlink")
    except LogFormatError as e:
        with pytest.raises(LogFormatError) as f:
            load_dataflash(p)
        assert str(f.value) == str(e)
    else:
        assert_same(load_dataflash(p), ref)


def test_a_missing_needed_field_is_the_same_error(tmp_path):
    # the 3.1 log with GPS's NSats column renamed: pymavlink fails on msg.NSats; the fast
    # reader refuses, and auto gives pymavlink's error
    text = _old_text().replace("NSats", "NSatz")
    p = tmp_path / "nosats.bin"
    p.write_bytes(text_to_bin(text))
    with pytest.raises(LogFormatError) as e_pm:
        load_dataflash(p, reader="pymavlink")
    with pytest.raises(LogFormatError) as e_auto:
        load_dataflash(p)
    assert str(e_auto.value) == str(e_pm.value)
    with pytest.raises(LogFormatError, match="NSats"):
        load_dataflash(p, reader="fast")


def test_a_failure_of_the_fast_reader_falls_back_to_pymavlink_and_says_so(monkeypatch):
    def broken(*a, **k):
        raise IndexError("index 9 is out of bounds")

    monkeypatch.setattr("steadyaim.io.logs.dataflash_fast.read_records", broken)
    ref = load_dataflash(SMALL, reader="pymavlink")
    got = load_dataflash(SMALL)
    assert sum(w.startswith("the fast DataFlash reader failed (IndexError: index 9")
               for w in got.warnings) == 1
    got.warnings = [w for w in got.warnings if "fast DataFlash reader failed" not in w]
    assert_same(got, ref)
    with pytest.raises(LogFormatError, match="IndexError"):  # via read_log's one-line error
        load_dataflash(SMALL, reader="fast")


def test_progress_is_reported_up_to_one():
    seen: list[float] = []
    load_dataflash(UOB, reader="fast", progress=lambda done, total: seen.append(done / total))
    assert seen[-1] == 1.0 and seen == sorted(seen) and len(seen) >= 3


def _json_without_timings(capsys, argv):
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    return {k: v for k, v in d.items() if not k.endswith("_time_s")}


def test_info_and_replay_print_the_same_on_either_reader(tmp_path, monkeypatch, capsys):
    two = tmp_path / "two.bin"
    two.write_bytes(PILOT.read_bytes() + SMALL.read_bytes())
    damaged = tmp_path / "damaged.bin"
    damaged.write_bytes(_overwrite(PILOT.read_bytes(), 500_000, bytes(200)))
    old = tmp_path / "old.bin"
    old.write_bytes(text_to_bin(_old_text()))
    for p, target in ((PILOT, "47.0,8.0,400"), (two, "47.0,8.0,400"),
                      (damaged, "47.0,8.0,400"), (old, "14.1110,100.6195,2.0")):
        out = {}
        for how in ("pymavlink", "fast"):
            monkeypatch.setenv(df.READER_ENV, how)
            info = _json_without_timings(capsys, ["info", str(p), "--json"])
            csv = tmp_path / "out.csv"
            rep = _json_without_timings(capsys, ["replay", str(p), "--target", target,
                                                 "--filter", "paper", "--out", str(csv),
                                                 "--json"])
            assert main(["info", str(p)]) == 0
            text = capsys.readouterr().out.replace("\n", "\0")
            text = text[: text.index("parsed in")] + text[text.index(" s\0"):]
            out[how] = (info, rep, csv.read_bytes(), text)
            csv.unlink()
        for k, what in enumerate(("info --json", "replay --json", "replay --out CSV", "info")):
            a, b = out["fast"][k], out["pymavlink"][k]
            if isinstance(a, dict):
                assert_same(a, b, f"{p.name} {what}")
            assert a == b, (p.name, what)
        assert out["fast"][1]["valid_rows"] > 0


def test_public_load_dataflash_takes_the_reader_too():
    """``steadyaim.load_dataflash`` (the re-export users call) passes ``reader`` on: the
    pymavlink reading equals the module's, and a bad name is refused by name."""
    import steadyaim as sa

    assert_same(sa.load_dataflash(SMALL, reader="pymavlink"),
                load_dataflash(SMALL, reader="pymavlink"))
    with pytest.raises(ValueError, match="reader"):
        sa.load_dataflash(SMALL, reader="bogus")


def test_the_index_walk_returns_what_recv_match_returns(tmp_path):
    """The pymavlink reader walks DFReader's own index (``_indexed_next``) instead of
    calling ``recv_match`` per record: the same records (type, offset, fields) in the same
    order, on the real log and on seeded damaged copies of it."""
    from pymavlink import DFReader

    from steadyaim.io.logs.dataflash import _TYPES, _indexed_next

    raw = SMALL.read_bytes()
    rng = np.random.default_rng(7)
    copies = [raw]
    for _ in range(6):
        at, n = int(rng.integers(2_000, len(raw) - 100)), int(rng.integers(1, 600))
        copies.append(_overwrite(raw, at, rng.integers(0, 256, n, dtype=np.uint8).tobytes()))
    types = set(_TYPES) | {"FMT"}
    for k, data in enumerate(copies):
        p = tmp_path / f"c{k}.bin"
        p.write_bytes(data)
        got = []
        for walk in ("recv_match", "index"):
            m = DFReader.DFReader_binary(str(p), zero_time_base=False)
            nxt = _indexed_next(m, types) if walk == "index" else (
                lambda m=m: m.recv_match(type=list(types)))
            out = []
            while (msg := nxt()) is not None:
                if msg.fmt.name in types:
                    out.append((msg.fmt.name, m.offset, repr(msg._elements)))  # NaN == NaN
            m.close()
            got.append(out)
        assert len(got[0]) > 1000 and got[0] == got[1], k
