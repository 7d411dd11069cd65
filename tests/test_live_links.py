"""Links (UDP, TCP client/server, serial through a pty), URL errors and the routing rules."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from _live import M, bound_udp_socket

from steadyaim.io.mavlink import Link, Router, parse_url
from steadyaim.io.mavlink.codec import new_encoder


def _hb(sysid=7, compid=1):
    m = M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
    return m.pack(new_encoder(sysid, compid))


def _read_until(link, n=1, timeout=2.0):
    out = []
    end = time.monotonic() + timeout
    while time.monotonic() < end and len(out) < n:
        out += link.read()
        time.sleep(0.005)
    return out


def _pair(a, b):
    try:
        # b must hear a first where b is a server (udpin/tcpin learn their peers)
        for _ in range(50):
            a.send(_hb(7))
            got = _read_until(b, 1, 0.05)
            if got:
                break
        assert got and got[0].get_srcSystem() == 7
        b.send(_hb(8))
        back = _read_until(a, 1)
        assert back and back[0].get_srcSystem() == 8
    finally:
        a.close()
        b.close()


def test_udp_link_pair():
    srv = Link("udpin:127.0.0.1:0", "srv")  # port 0: the system's choice, held by srv
    assert srv.port > 0
    _pair(Link(f"udpout:127.0.0.1:{srv.port}", "cli"), srv)


def test_tcp_link_pair():
    srv = Link("tcpin:127.0.0.1:0", "srv")
    assert srv.port > 0
    cli = Link(f"tcp:127.0.0.1:{srv.port}", "cli")
    time.sleep(0.1)
    srv.read()  # accept
    _pair(cli, srv)


def test_serial_link_through_a_pty():
    master, slave = os.openpty()
    try:
        ln = Link(f"{os.ttyname(slave)}:115200", "serial")
        os.write(master, _hb(9))
        got = _read_until(ln)
        assert got and got[0].get_srcSystem() == 9
        ln.send(_hb(10))
        data = os.read(master, 1024)
        assert data[0] == 0xFD and data[5] == 10  # MAVLink 2 frame from system 10
        ln.close()
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("url", ["udpin:127.0.0.1", "udpout:127.0.0.1:0", "tcp:127.0.0.1:0",
                                 "udpin:127.0.0.1:65536", "foo:1:2", "udpout:host:x",
                                 "/dev/ttyS0:fast", "tcp::14550"])
def test_bad_urls_are_named(url):
    with pytest.raises(ValueError, match="link"):
        parse_url(url)


@pytest.mark.parametrize("decode_only", [None, ("ATTITUDE",)])
def test_a_message_id_outside_the_dialect_is_passed_on_whole_as_a_broadcast(decode_only):
    """A frame whose id pymavlink's ardupilotmega does not define (no CRC extra to check
    it, no target offsets) is read as pymavlink reads it, ``UNKNOWN_<id>``, keeps its bytes
    (what the service forwards) and goes to every other endpoint."""
    msgid = 0x9999
    assert msgid not in M.mavlink_map  # the oracle: the dialect's own table
    frame = bytearray(_hb(7))  # a packed HEARTBEAT from 7/1
    frame[7:10] = msgid.to_bytes(3, "little")
    srv = Link("udpin:127.0.0.1:0", "srv")
    cli = Link(f"udpout:127.0.0.1:{srv.port}", "cli")
    try:
        srv.decode_only(decode_only)
        cli.send(bytes(frame))
        got = _read_until(srv, 1)
        assert [m.get_type() for m in got] == [f"UNKNOWN_{msgid}"]
        assert bytes(got[0].get_msgbuf()) == bytes(frame) and srv.stats.bad_frames == 0
        r = Router()
        for e in ("ap", "gcs1", "gcs2"):
            r.add(e)
        assert sorted(r.destinations(got[0], "ap")) == ["gcs1", "gcs2"]
    finally:
        cli.close()
        srv.close()


def test_routing_rules():
    r = Router()
    ap, gcs1, gcs2, mgr = "ap", "gcs1", "gcs2", "mgr"
    for e in (mgr, ap, gcs1, gcs2):
        r.add(e)
    enc_ap, enc_gcs = new_encoder(1, 1), new_encoder(255, 190)

    def msg(m, enc):
        m.pack(enc)
        return m

    # a broadcast goes to every other endpoint, never back
    hb = msg(M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3), enc_ap)
    assert sorted(r.destinations(hb, ap)) == sorted([mgr, gcs1, gcs2])
    r.learn(1, 191, mgr)
    # a GCS's command to the autopilot goes only where (1, 1) was heard
    cmd = msg(M.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0), enc_gcs)
    assert r.destinations(cmd, gcs1) == [ap]
    # ... to the manager only to the manager; to component 0 of system 1: every link of it
    cmd2 = msg(M.MAVLink_command_long_message(1, 191, 400, 0, 0, 0, 0, 0, 0, 0, 0), enc_gcs)
    assert r.destinations(cmd2, gcs1) == [mgr]
    cmd0 = msg(M.MAVLink_command_long_message(1, 0, 400, 0, 0, 0, 0, 0, 0, 0, 0), enc_gcs)
    assert sorted(r.destinations(cmd0, gcs1)) == sorted([ap, mgr])
    # an unseen component of a known system: the system's links
    cmd3 = msg(M.MAVLink_command_long_message(1, 100, 400, 0, 0, 0, 0, 0, 0, 0, 0), enc_gcs)
    assert sorted(r.destinations(cmd3, gcs1)) == sorted([ap, mgr])
    # an unknown system: nowhere
    cmd4 = msg(M.MAVLink_command_long_message(42, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0), enc_gcs)
    assert r.destinations(cmd4, gcs1) == []
    # the autopilot's ACK to the GCS goes to the link the GCS was heard on, only
    ack = msg(M.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190), enc_ap)
    assert r.destinations(ack, ap) == [gcs1]
    # never echoed: a message addressed to a component on its own source link
    ack2 = msg(M.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190), new_encoder(3, 1))
    assert r.destinations(ack2, gcs1) == []


def test_replay_loop_restarts_with_increasing_boot_time():
    from steadyaim.io.mavlink.link import new_parser, parse_frames
    from steadyaim.live.vehicle import VehiclePlayer, play

    C = np.repeat(np.eye(3)[None], 3, axis=0)
    nan = np.full(3, np.nan)
    p = VehiclePlayer([0.0, 0.02, 0.04], C, nan, nan, nan)
    s = bound_udp_socket()
    port = s.getsockname()[1]
    s.settimeout(0.1)
    try:
        play(p, f"udpout:127.0.0.1:{port}", loop=True, duration=0.35)
        parser = new_parser()
        ms = []
        while True:
            try:
                data = s.recv(65536)
            except TimeoutError:
                break
            ms += [m.time_boot_ms for m in parse_frames(parser, data)
                   if m.get_type() == "ATTITUDE_QUATERNION"]
    finally:
        s.close()
    assert len(ms) >= 12  # at least four passes of three samples
    assert all(b > a for a, b in zip(ms, ms[1:]))  # the clock never goes back


def test_one_round_reads_a_burst_until_the_socket_is_empty(monkeypatch):
    # issue 22 item 10: a round read at most 4 KB per link, so a burst beyond that waited
    # in the kernel buffer (and overflowed it under load); a round now drains the socket
    # (within READ_TIME, lifted here so that a loaded machine cannot cut the round short)
    import socket

    from steadyaim.io.mavlink.codec import new_encoder
    from steadyaim.live import Service, ServiceConfig, service
    from steadyaim.live.outputs import pack_next

    monkeypatch.setattr(service, "READ_TIME", 60.0)
    svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gimbal=None))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        enc = new_encoder(1, 1)
        for k in range(300):
            m = M.MAVLink_attitude_message(k, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)  # 40 B frames
            tx.sendto(pack_next(m, enc), ("127.0.0.1", svc.autopilot.port))
        svc.step(0.0)
        assert svc.autopilot.stats.rx_msgs == 300
    finally:
        tx.close()
        svc.close()


def test_links_that_cannot_open_raise_link_error_and_touch_nothing(tmp_path):
    """A serial URL must name a tty; a refused tcp: or a busy port is an error at once
    (issue 28): the file stays as it was, the FIFO a FIFO."""
    import socket
    import stat

    from steadyaim.io.mavlink import LinkError

    user = tmp_path / "flight.csv"
    user.write_text("time,a\n0,1\n")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for dev in ("/dev/null", "/dev/zero", str(user), str(fifo), str(tmp_path)):
        with pytest.raises(LinkError, match="serial port|cannot open") as ei:
            Link(f"{dev}:57600", "x")
        assert ei.value.url == f"{dev}:57600"
    assert user.read_text() == "time,a\n0,1\n" and stat.S_ISFIFO(os.stat(fifo).st_mode)
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there now
    with pytest.raises(LinkError, match="cannot connect"):
        Link(f"tcp:127.0.0.1:{port}", "x")
    held = bound_udp_socket()
    try:
        with pytest.raises(LinkError, match="cannot bind"):
            Link(f"udpin:127.0.0.1:{held.getsockname()[1]}", "x")
    finally:
        held.close()


def test_service_that_fails_to_start_closes_what_it_opened(tmp_path):
    """A busy port of the second link: the first is closed again, the error is the link's
    (it was ``AttributeError: 'Service' object has no attribute '_rec'``)."""
    from steadyaim.io.mavlink import LinkError
    from steadyaim.live import Service, ServiceConfig

    held = bound_udp_socket()
    try:
        busy = f"udpin:127.0.0.1:{held.getsockname()[1]}"
        with pytest.raises(LinkError) as ei:
            Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gcs=[busy], gimbal="sim",
                                  record=str(tmp_path / "rec")))
        assert ei.value.url == busy
    finally:
        held.close()
    assert not (tmp_path / "rec").exists()  # nothing recorded for a service never started
