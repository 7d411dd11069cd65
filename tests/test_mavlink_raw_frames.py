"""Frames routed undecoded (``Link.decode_only``): the same messages, ids, targets, bytes and
bad-frame count as pymavlink's own robust parser on the same bytes (the oracle), for every
message type of the dialect, MAVLink 1 and 2, split anywhere, and for corrupted streams."""

from __future__ import annotations

import random

import pytest

from steadyaim.io.mavlink.codec import mavlink2 as M
from steadyaim.io.mavlink.link import LinkStats, RawFrame, new_parser, parse_frames


def _sample(cls, rng):
    """A message of ``cls`` with random field values (targets among them)."""
    args = []
    for name in cls.fieldnames:
        i = cls.ordered_fieldnames.index(name)
        n = cls.array_lengths[i]
        t = cls.fieldtypes[cls.fieldnames.index(name)]
        if t == "char":
            v = bytes(rng.randrange(97, 123) for _ in range(max(n, 1)))
        elif t in ("float", "double"):
            v = [rng.uniform(-1, 1) for _ in range(n)] if n else rng.uniform(-1, 1)
        else:
            bits = int("".join(c for c in t if c.isdigit()) or 8)
            lo, hi = (-(1 << bits - 1), (1 << bits - 1) - 1) if t.startswith("int") else (
                0, (1 << bits) - 1)
            v = [rng.randint(lo, hi) for _ in range(n)] if n else rng.randint(lo, hi)
        args.append(v)
    return cls(*args)


def _stream(rng, v1=False):
    enc = M.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=rng.randint(1, 255))
    out = bytearray()
    classes = [c for c in M.mavlink_map.values() if not v1 or c.id < 256]
    for cls in classes:
        enc.srcSystem = rng.randint(0, 255)
        out += cls.pack(_sample(cls, rng), enc, force_mavlink1=v1)
        enc.seq = (enc.seq + 1) % 256
    return bytes(out)


def _both(data, cuts, decode):
    a, b = new_parser(), new_parser()
    b.decode_only = frozenset(decode)
    sa, sb = LinkStats(), LinkStats()
    ma, mb = [], []
    edges = [0, *sorted(cuts), len(data)]
    for lo, hi in zip(edges, edges[1:]):
        ma += parse_frames(a, data[lo:hi], sa)
        mb += parse_frames(b, data[lo:hi], sb)
    return ma, mb, sa, sb


def _same(ma, mb, decode):
    assert len(ma) == len(mb)
    for x, y in zip(ma, mb):
        assert y.get_type() == x.get_type()
        assert bytes(y.get_msgbuf()) == bytes(x.get_msgbuf())
        hx, hy = x._header, y._header
        assert (hy.srcSystem, hy.srcComponent, hy.seq) == (hx.srcSystem, hx.srcComponent, hx.seq)
        assert getattr(y, "target_system", 0) == getattr(x, "target_system", 0)
        assert getattr(y, "target_component", 0) == getattr(x, "target_component", 0)
        assert isinstance(y, RawFrame) == (x.get_type() not in decode
                                           and not x.get_type().startswith("UNKNOWN"))


@pytest.mark.parametrize("v1", [False, True])
@pytest.mark.parametrize("seed", range(3))
def test_every_type_as_pymavlink(seed, v1):
    rng = random.Random(seed)
    data = _stream(rng, v1)
    decode = {"HEARTBEAT", "COMMAND_LONG", "ATTITUDE"}
    cuts = [rng.randrange(len(data)) for _ in range(50)]
    ma, mb, sa, sb = _both(data, cuts, decode)
    assert len(ma) == len(M.mavlink_map) or v1
    _same(ma, mb, decode)
    assert sa.bad_frames == sb.bad_frames == 0


@pytest.mark.parametrize("seed", range(20))
def test_corrupted_stream_as_pymavlink(seed):
    rng = random.Random(100 + seed)
    data = bytearray(_stream(rng) + _stream(rng, True))
    for _ in range(rng.choice([1, 10, 200])):  # flipped bytes: bad CRCs, lengths, magic
        data[rng.randrange(len(data))] = rng.randrange(256)
    data[rng.randrange(len(data)):rng.randrange(len(data))] = bytes(
        rng.randrange(256) for _ in range(rng.randrange(100)))
    cuts = [rng.randrange(len(data)) for _ in range(rng.choice([0, 5, 500]))]
    decode = {"HEARTBEAT", "SYS_STATUS"}
    ma, mb, sa, sb = _both(bytes(data), cuts, decode)
    _same(ma, mb, decode)
    assert sb.bad_frames == sa.bad_frames


def _service(**kw):
    from steadyaim.live import Service, ServiceConfig

    return Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gcs=["udpin:127.0.0.1:0"],
                                 gimbal="sim", **kw))


def _frames(msgs, sysid, compid):
    enc = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return b"".join(bytes(m.pack(enc)) for m in msgs)


def test_a_service_decodes_only_what_its_components_read():
    svc = _service()
    try:
        for ln in svc.links:
            want = ln.parser.decode_only
            assert want is not None
            assert svc.manager.HANDLED_TYPES <= want and svc.device.HANDLED_TYPES <= want
            assert {"HEARTBEAT", "MISSION_ITEM_INT", "MISSION_COUNT"} <= want
            assert "RAW_IMU" not in want
    finally:
        svc.close()
    keyed = _service(key=bytes(range(32)))
    try:  # a keyed link: every frame's signature is checked by pymavlink's parser
        assert all(ln.parser.decode_only is None for ln in keyed.links)
    finally:
        keyed.close()


def test_an_undecoded_frame_claiming_the_autopilot_on_a_gcs_link_is_dropped():
    svc = _service()
    try:
        ap, gcs = svc.links
        hb = M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
        imu = M.MAVLink_raw_imu_message(0, 1, 2, 3, 4, 5, 6, 7, 8, 9)
        for m in parse_frames(ap.parser, _frames([hb, imu], 1, 1), ap.stats):
            svc.dispatch(m, ap, 0.0)
        assert svc.vehicle_id == (1, 1)
        spoof = parse_frames(gcs.parser, _frames([imu], 1, 1), gcs.stats)
        assert [type(m) for m in spoof] == [RawFrame]
        svc.dispatch(spoof[0], gcs, 0.1)
        assert gcs.stats.identity_dropped == 1
        assert svc.conflicts[(1, 1, "gcs0")]["dropped"] == 1
    finally:
        svc.close()
