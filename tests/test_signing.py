"""MAVLink 2 signing as the spec gives it (issue 23 findings 5-7).

* outgoing time stamps come from the clock (10 µs units since 2015-01-01 GMT), strictly
  increasing: a strict pymavlink receiver joining 90 s after start-up accepts every frame
  (an injectable clock stands in for the 90 s);
* incoming frames are checked per (link id, system, component) stream: a replayed capture
  is refused on the same link, on a new TCP connection and after a restart (the state
  file, or the clock alone for a capture older than a minute);
* the key comes from a file or the environment, never from the command line.

The oracle for the receive side is pymavlink's own signer; for the send side pymavlink's
own strict check (``allow_unsigned_callback`` refusing everything).
"""

from __future__ import annotations

import hashlib
import socket
import time

import pytest
from _live import M, bound_udp_socket, read_until

from steadyaim.io.mavlink import Link, signing_timestamp
from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.io.mavlink.signing import NEW_STREAM_WINDOW, SIGNING_EPOCH, SigningState
from steadyaim.live import Service, ServiceConfig

PASS = "correct horse battery staple"
KEY = hashlib.sha256(PASS.encode()).digest()


def _signed(msg, ts, sysid=245, compid=190, link_id=0, key=KEY):
    """``msg`` signed by pymavlink with time stamp ``ts`` (10 µs units)."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = ts
    return bytes(msg.pack(mav))


def _cmd():
    return M.MAVLink_command_long_message(1, 191, 512, 0, 280, 0, 0, 0, 0, 0, 0)


def _strict_receiver(now_unix):
    """pymavlink's parser with a strict signing check, its clock at ``now_unix``."""
    rx = M.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    rx.signing.allow_unsigned_callback = lambda *_: False
    rx.signing.timestamp = signing_timestamp(now_unix)
    return rx


def test_signing_timestamp_is_10_us_units_since_2015_gmt():
    assert SIGNING_EPOCH == 1420070400  # 2015-01-01T00:00:00Z
    assert signing_timestamp(SIGNING_EPOCH + 1.5) == 150000


def test_outgoing_time_stamps_follow_the_clock_and_strictly_increase():
    t = [1.7e9]
    enc = new_encoder(1, 191, key=KEY, clock=lambda: t[0])
    hb = M.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)

    def stamp():
        return int.from_bytes(bytes(hb.pack(enc))[-12:-6], "little")

    a, b = stamp(), stamp()
    assert a == signing_timestamp(t[0]) and b > a  # two in the same 10 µs: still increasing
    t[0] += 90.0
    c = stamp()
    assert c == signing_timestamp(t[0])  # 90 s later: the clock's, not a + 2
    t[0] -= 30.0  # the clock steps back: never a time stamp already used
    assert stamp() > c


def test_strict_pymavlink_joining_90_s_after_start_up_accepts_every_frame():
    """Finding 5: serve's time stamps were frozen at start-up; a receiver that starts
    checking more than a minute later refused all of them."""
    t = [time.time()]
    svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gcs=["udpin:127.0.0.1:0"],
                                gimbal="sim", key=KEY), clock=lambda: t[0])
    gcs = bound_udp_socket()
    gcs.setblocking(False)
    try:
        for _ in range(20):
            svc.step(0.0)
        t[0] += 90.0  # 90 s of uptime later a ground station joins, checking strictly
        rx = _strict_receiver(t[0])
        hello = _signed(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
                        signing_timestamp(t[0]))
        gcs.sendto(hello, ("127.0.0.1", svc.links[1].port))
        good, bad = [], 0
        end = time.monotonic() + 20.0
        while len(good) < 30 and time.monotonic() < end:
            svc.step(0.005)
            while True:
                try:
                    data = gcs.recv(65536)
                except BlockingIOError:
                    break
                for m in rx.parse_buffer(data) or []:
                    if m.get_type() == "BAD_DATA":
                        bad += 1
                    else:
                        good.append(m)
        assert bad == 0 and len(good) >= 30
        assert {m.get_type() for m in good} >= {"HEARTBEAT", "GIMBAL_MANAGER_STATUS"}
    finally:
        gcs.close()
        svc.close()


def test_the_spec_rules_per_stream():
    t = [1.7e9]
    st = SigningState(clock=lambda: t[0])
    now = signing_timestamp(t[0])
    assert not st.accept(0, 245, 190, now - NEW_STREAM_WINDOW - 1)  # new, over a minute old
    assert st.accept(0, 245, 190, now - NEW_STREAM_WINDOW + 1)  # new, within the minute
    assert not st.accept(0, 245, 190, now - NEW_STREAM_WINDOW + 1)  # not above its last
    assert st.accept(0, 245, 190, now - NEW_STREAM_WINDOW + 2)
    assert st.accept(1, 245, 190, now)  # another link id: another stream
    assert st.accept(0, 245, 191, now)  # another component: another stream


def test_replayed_capture_is_refused_on_the_same_link():
    link = Link("udpin:127.0.0.1:0", "gcs0", key=KEY, require_signing=True)
    tx = bound_udp_socket()
    try:
        frame = _signed(_cmd(), signing_timestamp())
        later = _signed(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), signing_timestamp() + 5)
        tx.sendto(frame, ("127.0.0.1", link.port))
        assert read_until(link, lambda m: m.get_type() == "COMMAND_LONG")
        tx.sendto(frame, ("127.0.0.1", link.port))  # the replay, then a fresh frame
        tx.sendto(later, ("127.0.0.1", link.port))
        got = read_until(link, lambda m: m.get_type() == "HEARTBEAT")
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert link.stats.badsig_dropped == 1
    finally:
        tx.close()
        link.close()


def test_replayed_capture_is_refused_on_a_new_tcp_connection_and_old_ones_on_a_fresh_one():
    """Finding 6: each TCP client had its own parser whose clock started at zero."""
    link = Link("tcpin:127.0.0.1:0", "gcs0", key=KEY, require_signing=True)
    now = signing_timestamp()
    frame = _signed(_cmd(), now)
    old = _signed(_cmd(), now - 600 * 100_000, sysid=246)  # 10 minutes old, new stream
    fresh = _signed(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), now + 5)
    try:
        with socket.create_connection(("127.0.0.1", link.port), timeout=5) as c1:
            c1.sendall(frame)
            assert read_until(link, lambda m: m.get_type() == "COMMAND_LONG")
        with socket.create_connection(("127.0.0.1", link.port), timeout=5) as c2:
            c2.sendall(frame + old + fresh)
            got = read_until(link, lambda m: m.get_type() == "HEARTBEAT")
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert link.stats.badsig_dropped == 2
    finally:
        link.close()


@pytest.mark.parametrize("state_file", [True, False])
def test_replayed_capture_is_refused_after_a_restart(tmp_path, state_file):
    """Finding 6: after a restart the last-seen time stamps started from zero. With the
    state file a capture of seconds ago is refused; without it the clock refuses one of
    three minutes ago."""
    t = [time.time()]
    path = str(tmp_path / "key.timestamps") if state_file else None
    frame = _signed(_cmd(), signing_timestamp(t[0]))

    def run(clock_offset):
        t[0] += clock_offset
        svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gcs=["udpin:127.0.0.1:0"],
                                    gimbal="sim", key=KEY, require_signing="gcs",
                                    signing_state=path), clock=lambda: t[0])
        tx = bound_udp_socket()
        try:
            gcs = svc.links[1]
            tx.sendto(frame, ("127.0.0.1", gcs.port))
            end = time.monotonic() + 5.0
            while time.monotonic() < end and gcs.stats.rx_msgs + gcs.stats.badsig_dropped < 1:
                svc.step(0.01)
            return gcs.stats.rx_msgs, gcs.stats.badsig_dropped
        finally:
            tx.close()
            svc.close()

    assert run(0.0) == (1, 0)
    assert run(5.0 if state_file else 180.0) == (0, 1)


def test_the_key_never_comes_from_the_command_line(capsys, tmp_path):
    from steadyaim.cli import main

    assert main(["serve", "--autopilot", "udpin:127.0.0.1:0", "--signing-key", PASS]) == 2
    err = capsys.readouterr().err
    assert "--signing-key-file" in err and "STEADYAIM_SIGNING_KEY" in err and PASS not in err
