"""The fast DataFlash record reader against pymavlink (the oracle): every field of every record
of the types replay reads, on every shared ArduPilot log, and on damaged copies of one."""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink import DFReader

from steadyaim.io.logs import LogFormatError
from steadyaim.io.logs.dataflash import REPLAY_TYPES
from steadyaim.io.logs.dataflash_fast import decode, read_records

DATA = Path(__file__).parent / "data" / "ardupilot"
_ROOT = Path(__file__).resolve().parents[1]
# ../shared beside the checkout (CI, /work/main) or beside its worktree folder
SHARED = next((d / "shared" / "data" / "ardupilot" for d in (_ROOT.parent, _ROOT.parent.parent)
               if (d / "shared" / "data" / "ardupilot").is_dir()), _ROOT / "no-shared")
# the project's own copies, and (where this checkout sits beside ../shared) the full logs
LOGS = sorted(DATA.glob("*.bin")) + sorted(
    p for p in (SHARED.glob("*.bin") if SHARED.is_dir() else ())
    if not (DATA / p.name).exists())
TRIMMED = DATA / "uob_2023-07-06_10-12-18_first1200k.bin"


def _pymavlink(path, types) -> dict:
    """{type: [DFMessage, ...]} in file order, as the DataFlash loader reads them."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        m = DFReader.DFReader_binary(str(path), zero_time_base=False)
        out: dict = {}
        with m:  # closed here: an open reader's ResourceWarning would land in a later test
            while True:
                msg = m.recv_match(type=list(types))
                if msg is None:
                    break
                out.setdefault(msg.get_type(), []).append(msg)
    return out


def _assert_equal(path, types) -> int:
    ref = _pymavlink(path, types)
    fast = read_records(path, types)
    assert set(fast.messages) == set(ref)
    n = 0
    for t, msgs in ref.items():
        cols = fast.messages[t]
        assert list(cols) == [c for c in msgs[0].fmt.columns if c in cols]
        for name, arr in cols.items():
            assert arr.shape[0] == len(msgs), (t, name)
            for i, msg in enumerate(msgs):
                a, b = getattr(msg, name), arr[i]
                if isinstance(a, bytes):  # FILE.Data: raw bytes (numpy drops trailing NULs)
                    ok = a.rstrip(b"\0") == bytes(b)
                elif isinstance(a, str):
                    ok = a == decode(bytes(b))
                elif isinstance(a, float):
                    ok = a == b or (math.isnan(a) and math.isnan(b))
                elif isinstance(a, int):
                    ok = a == int(b) and arr.dtype.kind in "iu"
                else:  # 'a' arrays
                    ok = list(a) == [int(x) for x in b]
                assert ok, f"{path.name} {t}[{i}].{name}: pymavlink {a!r}, fast {b!r}"
                n += 1
    assert fast.counts.get(types[0], 0) >= len(ref.get(types[0], ()))
    return n


@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_equals_pymavlink_on_every_shared_log(path):
    assert _assert_equal(path, REPLAY_TYPES) > 1000 or path.name.startswith("truncated")


def test_every_message_type_of_a_log_equals_pymavlink():
    types = tuple(read_records(TRIMMED, None).formats)
    assert len(types) > 100
    assert _assert_equal(TRIMMED, types) > 200_000


@pytest.mark.parametrize("damage", ["junk between records", "junk inside a record",
                                    "a block of zeros", "an undefined message type",
                                    "cut mid-record"])
def test_damaged_logs_equal_pymavlink(tmp_path, damage):
    raw = TRIMMED.read_bytes()
    r = read_records(TRIMMED)
    o = int(r.offsets["ATT"][100])
    bad = {
        "junk between records": raw[:o] + bytes(range(7)) * 5 + raw[o:],
        "junk inside a record": raw[:o + 10] + b"\xa3\x95" + bytes(30) + raw[o + 10:],
        "a block of zeros": raw[:o] + bytes(4096) + raw[o:],
        "an undefined message type": raw[:o] + b"\xa3\x95\xfe" + bytes(20) + raw[o:],
        "cut mid-record": raw[: o + 7],
    }[damage]
    p = tmp_path / "damaged.bin"
    p.write_bytes(bad)
    _assert_equal(p, REPLAY_TYPES)
    d = read_records(p)
    if damage == "cut mid-record":
        assert d.end == o < d.data_len  # the partial record is not returned
        assert d.messages["ATT"]["TimeUS"].shape[0] == 100
    if damage == "an undefined message type":  # pymavlink's indexer stops there too
        assert d.messages["ATT"]["TimeUS"].shape[0] == 100
    if damage in ("junk between records", "a block of zeros"):
        assert d.skipped == len(bad) - len(raw)
        assert np.array_equal(d.messages["ATT"]["Roll"], r.messages["ATT"]["Roll"])


def test_scaled_fields_and_types():
    r = read_records(TRIMMED, ("GPS", "PARM"))
    g = r.messages["GPS"]
    assert r.formats["GPS"].format[r.formats["GPS"].columns.index("Lat")] == "L"
    assert g["Lat"].dtype == np.float64 and np.all(np.abs(g["Lat"]) <= 90)
    assert g["NSats"].dtype == np.int64
    # 21 satellites (PROVENANCE.md)
    assert int(np.median(g["NSats"])) == 21
    names = {decode(bytes(n)) for n in r.messages["PARM"]["Name"]}
    assert "AHRS_TRIM_X" in names


def test_not_a_dataflash_log(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"")
    with pytest.raises(LogFormatError, match="empty file"):
        read_records(p)
    p.write_bytes(b"hello world" * 100)
    with pytest.raises(LogFormatError, match="no DataFlash FMT records"):
        read_records(p)
    with pytest.raises(FileNotFoundError):
        read_records(tmp_path / "missing.bin")


def test_reads_the_types_the_dataflash_loader_reads():
    from steadyaim.io.logs import dataflash

    assert set(REPLAY_TYPES) == set(dataflash._TYPES)


def _damaged(raw: np.ndarray, rng) -> list[np.ndarray]:
    """Copies of ``raw`` cut, with junk or zeros inserted or written over records, an
    undefined type, garbage at the end (in and beyond the quiet tail), and tiny files."""
    def junk(k):
        return rng.integers(0, 256, k).astype(np.uint8)

    cat = np.concatenate
    out = [raw[:k] for k in (0, 2, 3, 4, 7, 90, 150, 5003)]
    for _ in range(12):
        at, k = int(rng.integers(100, raw.size - 700)), int(rng.integers(1, 600))
        over = raw.copy()
        over[at:at + k] = junk(k)
        zero = raw.copy()
        zero[at:at + k] = 0
        out += [raw[:at], cat([raw[:at], junk(k), raw[at:]]), over, zero]
    out += [cat([raw[:5000], np.frombuffer(b"\xa3\x95\xfe" + bytes(20), np.uint8), raw[5000:]]),
            cat([raw, junk(100)]), cat([raw, junk(900)]), cat([raw, np.zeros(8192, np.uint8)]),
            cat([raw[:4000], np.frombuffer(b"\xa3\x95" * 40, np.uint8), raw[4000:]]),
            np.frombuffer(b"\xa3\x95\x80abc", np.uint8), junk(5000)]
    return out


def test_python_scan_equals_the_compiled_scan():
    """The reader's two scans (``_scan_py`` for one small log in a fresh process, without
    loading numba's kernels; ``_scan`` compiled) give the same records, skipped bytes, stop
    and bad-byte tallies on every log and on damaged copies; the gathers the same bytes."""
    from steadyaim.io.logs import dataflash_fast as dff

    rng = np.random.default_rng(27)
    for path in LOGS:
        raw = np.fromfile(path, dtype=np.uint8)
        for data in [raw, *(_damaged(raw, rng) if path == TRIMMED else [])]:
            py = dff._scan_py(data, dff.FMT_LEN, dff.QUIET_TAIL)
            nb = dff._scan(data, dff.FMT_LEN, dff.QUIET_TAIL)
            for name, a, b in zip(("offsets", "types", "end", "skipped", "stop", "bad"), py, nb):
                assert np.array_equal(a, b), (path.name, data.size, name)
            offs = py[0][py[0] + 40 <= data.size]
            assert np.array_equal(dff._gather_np(data, offs, 37), dff._gather(data, offs, 37))


def test_read_records_is_the_same_on_either_scan(monkeypatch):
    from steadyaim.io.logs import dataflash_fast as dff

    monkeypatch.setattr(dff, "_compiled_loaded", lambda: False)  # as in a fresh process
    py = read_records(TRIMMED)
    monkeypatch.setattr(dff, "PY_SCAN_MAX_BYTES", -1)  # the compiled scan and gather
    nb = read_records(TRIMMED)
    assert (py.end, py.skipped, py.counts, py.formats, py.stopped_at, py.bad_bytes) == \
        (nb.end, nb.skipped, nb.counts, nb.formats, nb.stopped_at, nb.bad_bytes)
    for t in nb.messages:
        assert np.array_equal(py.offsets[t], nb.offsets[t])
        for c, v in nb.messages[t].items():
            assert py.messages[t][c].dtype == v.dtype
            assert np.array_equal(py.messages[t][c], v, equal_nan=v.dtype.kind == "f"), (t, c)
