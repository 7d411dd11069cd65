"""The fast tlog reader returns pymavlink's messages, message for message (the oracle).

``steadyaim.io.logs.tlog_fast.read_records`` against pymavlink's own ``mavmmaplog`` +
``recv_match(type=...)`` loop, the reader the tlog stage used before: the same messages in
the same order, each with the same type, system and component id, receive stamp and
every field value, on every tlog in tests/data (and the SITL tlogs in ../shared where it
sits beside the checkout) and on damaged copies made here — cut at random offsets,
random bit flips, two files spliced, junk inserted, zeros written — seeded, so the same
copies every run. Where pymavlink's indexer fails on a copy (a first message of a type
cut by the end of the file), the fast reader refuses it too. The compiled byte walk equals
``walk_tlog``, and the whole ``FlightLog`` is the same on either reader, bit for bit.

pymavlink decodes with the MAVLink 1 module of its dialect until it sees a MAVLink 2
frame (or ``$MAVLINK20`` is set); the fast reader always decodes as its MAVLink 2 module,
so the comparisons run pymavlink on that module (``v2`` fixture).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_dataflash_reader import assert_same

from steadyaim.io.logs import LogFormatError, load_log
from steadyaim.io.logs import tlog as tl
from steadyaim.io.logs.tlog import load_tlog, walk_tlog
from steadyaim.io.logs.tlog_fast import read_records, walk

DATA = Path(__file__).parent / "data"
_ROOT = Path(__file__).resolve().parents[1]
_SITL = next((d / "shared" / "sitl" for d in (_ROOT.parent, _ROOT.parent.parent)
              if (d / "shared" / "sitl").is_dir()), _ROOT / "no-shared")
TLOGS = sorted(DATA.rglob("*.tlog")) + sorted(_SITL.rglob("*.tlog"))
SMALL = DATA / "ardupilot" / "fs-batt.tlog"


@pytest.fixture(scope="module")
def v2():
    """pymavlink on the MAVLink 2 module of its dialect for this module's tests, then as
    it was."""
    from pymavlink import mavutil

    had = os.environ.get("MAVLINK20")
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(mavutil.current_dialect)
    yield
    if had is None:
        del os.environ["MAVLINK20"]
    else:
        os.environ["MAVLINK20"] = had
    mavutil.set_dialect(mavutil.current_dialect)


def pymavlink_messages(p) -> list:
    """What the tlog stage's pymavlink reader returns (``tlog._messages``' loop)."""
    from pymavlink import mavutil

    m = mavutil.mavmmaplog(str(p))
    try:
        out = []
        while (msg := m.recv_match(type=tl._TYPES)) is not None:
            out.append(msg)
        return out
    finally:
        m.close()


def assert_same_messages(ref: list, p) -> int:
    """The fast reader's messages of ``p`` equal ``ref`` (pymavlink's), field by field."""
    r = read_records(p, tl._TYPES)
    assert list(r.order) == [m.get_type() for m in ref]
    for typ, cols in r.messages.items():
        msgs = [m for m in ref if m.get_type() == typ]
        assert [m.get_srcSystem() for m in msgs] == cols["_sysid"].tolist(), typ
        assert [m.get_srcComponent() for m in msgs] == cols["_compid"].tolist(), typ
        assert [m._timestamp for m in msgs] == cols["_timestamp"].tolist(), typ
        for name in msgs[0].get_fieldnames():
            assert _same([getattr(m, name) for m in msgs], cols[name].tolist()), (typ, name)
    return len(ref)


def _same(a, b) -> bool:
    """Equal values of the same Python type, lists element by element, NaN equal to NaN."""
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    return type(a) is type(b) and (a == b or (a != a and b != b))


def _damaged(raw: bytes, others: list[bytes], rng) -> tuple[str, bytes]:
    b = bytearray(raw)
    kind = ("cut", "flip", "splice", "junk", "zeros")[rng.integers(5)]
    if kind == "cut":
        b = b[:rng.integers(1, len(b))]
    elif kind == "flip":
        for _ in range(int(rng.choice([1, 3, 20, 200]))):
            b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
    elif kind == "splice":
        o = others[rng.integers(len(others))]
        b = b[:rng.integers(len(b))] + o[rng.integers(len(o)):]
    elif kind == "junk":
        i = int(rng.integers(len(b)))
        b[i:i] = rng.integers(0, 256, int(rng.integers(1, 500)), dtype=np.uint8).tobytes()
    else:
        i, n = int(rng.integers(len(b))), int(rng.integers(1, 300))
        b[i:i + n] = bytes(n)
    return kind, bytes(b)


def test_the_comparison_can_fail(v2, tmp_path):
    ref = pymavlink_messages(SMALL)
    ref[3] = ref[4]
    with pytest.raises(AssertionError):
        assert_same_messages(ref, SMALL)
    ref = pymavlink_messages(SMALL)
    ref[7]._timestamp = np.nextafter(ref[7]._timestamp, np.inf)
    with pytest.raises(AssertionError):
        assert_same_messages(ref, SMALL)


@pytest.mark.parametrize("path", TLOGS, ids=lambda p: p.name)
def test_every_tlog_reads_message_for_message_as_pymavlink(v2, path):
    assert assert_same_messages(pymavlink_messages(path), path) > 50


@pytest.mark.parametrize("seed", range(4))
def test_damaged_copies_read_message_for_message_as_pymavlink(v2, tmp_path, seed):
    rng = np.random.default_rng(seed)
    raws = [p.read_bytes() for p in TLOGS if p.stat().st_size < 300_000] or [SMALL.read_bytes()]
    kinds: dict[str, int] = {}
    refused = 0
    for i in range(40):
        kind, data = _damaged(raws[i % len(raws)], raws, rng)
        p = tmp_path / f"{seed}_{i}_{kind}.tlog"
        p.write_bytes(data)
        b = np.frombuffer(data, dtype=np.uint8)
        packets, end, corrupt = walk(b)
        w = walk_tlog(data)
        assert (w["packets"], w["end"], w["corrupt"]) == (packets, end,
                                                          [tuple(c) for c in corrupt.tolist()])
        try:
            ref = pymavlink_messages(p)
        except (AttributeError, IndexError):  # pymavlink's indexer fails on this copy
            with pytest.raises(LogFormatError, match="indexer fails"):
                read_records(p, tl._TYPES)
            refused += 1
            continue
        assert_same_messages(ref, p)
        kinds[kind] = kinds.get(kind, 0) + 1
    assert len(kinds) >= 3 and refused < 20, (kinds, refused)


@pytest.mark.parametrize("path", TLOGS, ids=lambda p: p.name)
def test_the_flight_log_is_the_same_on_both_readers(v2, path, monkeypatch):
    try:
        ref = load_tlog(path, reader="pymavlink")
    except LogFormatError as e:  # e.g. a gimbal's own link: no vehicle attitude
        with pytest.raises(LogFormatError) as f:
            load_tlog(path, reader="fast")
        assert str(f.value) == str(e)
        return
    fast = load_tlog(path, reader="fast")
    assert_same(fast, ref)
    assert_same(load_tlog(path), fast)  # auto is the fast reader
    monkeypatch.setenv(tl.READER_ENV, "pymavlink")
    assert_same(load_log(path), ref)
    monkeypatch.setenv(tl.READER_ENV, "fast")
    assert_same(load_log(path), fast)


def test_damaged_flight_logs_are_the_same_on_both_readers(v2, tmp_path):
    raw = SMALL.read_bytes()
    rng = np.random.default_rng(11)
    loaded = 0
    for i in range(12):
        kind, data = _damaged(raw, [raw], rng)
        p = tmp_path / f"{i}_{kind}.tlog"
        p.write_bytes(data)
        try:
            ref = load_tlog(p, reader="pymavlink")
        except LogFormatError:
            with pytest.raises(LogFormatError):
                load_tlog(p, reader="fast")
            continue
        assert_same(load_tlog(p, reader="fast"), ref)
        loaded += 1
    assert loaded >= 6


def test_reader_choice(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="tlog reader 'slow'"):
        load_tlog(SMALL, reader="slow")
    monkeypatch.setenv(tl.READER_ENV, "quick")
    with pytest.raises(ValueError, match="STEADYAIM_TLOG_READER"):
        load_tlog(SMALL)
    monkeypatch.delenv(tl.READER_ENV)
    # a copy the fast reader refuses: 'auto' asks pymavlink, which says why
    p = tmp_path / "cut.tlog"
    p.write_bytes(SMALL.read_bytes()[:40])
    with pytest.raises(LogFormatError, match="too short or damaged"):
        load_tlog(p)


def _written_tlog(p, signed_every: int = 2) -> dict:
    """A tlog written with pymavlink's own MAVLink 2 packer: every second frame signed,
    payloads truncated where their trailing bytes are zero, MAVLink 1 frames between;
    how many frames of each kind it wrote."""
    from pymavlink.dialects.v20 import all as v20

    signer = v20.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    plain = v20.MAVLink(None, srcSystem=1, srcComponent=1)
    rng = np.random.default_rng(5)
    out = bytearray()
    t_us = 1_700_000_000_000_000
    kinds = {"signed": 0, "truncated": 0, "v1": 0}
    for i in range(300):
        q = rng.normal(size=4)
        msgs = [
            v20.MAVLink_attitude_message(100 * i, *(rng.normal(size=6) * (i % 3 != 0))),
            v20.MAVLink_attitude_quaternion_message(100 * i, *(q / np.linalg.norm(q)), 0, 0,
                                                     0, [0.0] * 4),
            v20.MAVLink_global_position_int_message(100 * i, 473977000 + i, 85455000, 500000,
                                                     0, 0, 0, 0, 0),
            v20.MAVLink_gimbal_device_attitude_status_message(
                0, 0, 100 * i, 12, list(q / np.linalg.norm(q)), 0, 0, 0, 0,
                float("nan") if i % 5 else 0.1, 0.0, i % 2),
        ]
        for j, m in enumerate(msgs):
            mav = signer if (i + j) % signed_every == 0 else plain
            buf = m.pack(mav, force_mavlink1=(j == 2 and i % 4 == 0))
            t_us += 5000
            out += t_us.to_bytes(8, "big") + buf
            if buf[0] == 0xFE:
                kinds["v1"] += 1
            else:
                kinds["signed"] += buf[2] & 1
                kinds["truncated"] += buf[1] < m.unpacker.size
    p.write_bytes(bytes(out))
    return kinds


def test_signed_truncated_and_mixed_frames_read_as_pymavlink(v2, tmp_path):
    p = tmp_path / "written.tlog"
    kinds = _written_tlog(p)
    assert kinds["signed"] > 500 and kinds["truncated"] > 300 and kinds["v1"] > 50, kinds
    raw = p.read_bytes()
    ref = pymavlink_messages(p)
    assert sum(getattr(m, "_signed", False) is False for m in ref) == len(ref)  # no key set
    assert assert_same_messages(ref, p) == 1200
    r = read_records(p, tl._TYPES)
    assert np.all(r.messages["ATTITUDE"]["roll"][::3] == 0.0)
    rng = np.random.default_rng(2)
    for i in range(10):
        kind, data = _damaged(raw, [raw], rng)
        q = tmp_path / f"{i}_{kind}.tlog"
        q.write_bytes(data)
        try:
            ref = pymavlink_messages(q)
        except (AttributeError, IndexError):
            continue
        assert_same_messages(ref, q)


def test_auto_reads_small_tlogs_with_pymavlink_until_the_kernels_pay(monkeypatch):
    # in a process without the kernels loaded, 'auto' reads small tlogs with pymavlink
    # until it has read PY_READ_MAX_BYTES so, then with the fast reader
    monkeypatch.setattr(tl, "_fast_loaded", lambda: False)
    monkeypatch.setattr(tl, "_PY_READ", {"bytes": 0})
    used = []
    for name in ("_decode", "_decode_fast"):
        real = getattr(tl, name)
        monkeypatch.setattr(tl, name, lambda *a, real=real, name=name: (used.append(name),
                                                                          real(*a))[1])
    size = SMALL.stat().st_size
    n_py = -(-tl.PY_READ_MAX_BYTES // size)
    for _ in range(n_py + 2):
        tl.load_tlog(SMALL)
    assert used == ["_decode"] * n_py + ["_decode_fast"] * 2
    used.clear()
    tl.load_tlog(SMALL, reader="pymavlink")
    assert used == ["_decode"]


def test_fields_limits_the_columns_returned_not_the_messages():
    full = read_records(SMALL, tl._TYPES)
    some = read_records(SMALL, tl._TYPES, fields={"ATTITUDE": ("roll", "no_such_field")})
    assert list(some.order) == list(full.order)
    assert set(some.messages["ATTITUDE"]) == {"roll", "_sysid", "_compid", "_timestamp", "_seq"}
    for t, cols in full.messages.items():
        for k, v in some.messages[t].items():
            assert np.array_equal(v, cols[k]), (t, k)
        if t != "ATTITUDE":
            assert set(some.messages[t]) == set(cols)
