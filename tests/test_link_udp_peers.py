"""udpout links take replies only from the address they send to; udpin peers expire after a
silence (issue 23 finding 4). Sockets on 127.0.0.1, ports of the system's choice; every
read loop is bounded by a message it waits for, not by a time window."""

from __future__ import annotations

from _live import M, bound_udp_socket, read_until

from steadyaim.io.mavlink import Link
from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live.outputs import pack_next


def _frame(msg, sysid, compid=1):
    return pack_next(msg, new_encoder(sysid, compid))


def _hb():
    return M.MAVLink_heartbeat_message(26, 8, 0, 0, 4, 3)


def test_udpout_drops_datagrams_from_any_other_address():
    gimbal = bound_udp_socket()  # the device the link sends to
    intruder = bound_udp_socket()
    link = Link(f"udpout:127.0.0.1:{gimbal.getsockname()[1]}", "gimbal")
    try:
        link.send(_frame(_hb(), 1, 191))  # the link's ephemeral port exists now
        here = ("127.0.0.1", link._sock.getsockname()[1])
        pitchyaw = M.MAVLink_gimbal_manager_set_pitchyaw_message(1, 191, 0, 0, 0.0, 1.0,
                                                                  0.0, 0.0)
        intruder.sendto(_frame(pitchyaw, 1, 154), here)  # first: claims to be the device
        gimbal.sendto(_frame(_hb(), 1, 154), here)
        got = read_until(link, lambda m: m.get_type() == "HEARTBEAT")
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert link.stats.foreign_dropped == 1
    finally:
        link.close()
        gimbal.close()
        intruder.close()


def test_udpin_peers_expire_after_the_timeout():
    t = [0.0]
    link = Link("udpin:127.0.0.1:0", "gcs0", peer_timeout=10.0, clock=lambda: t[0])
    a, b = bound_udp_socket(), bound_udp_socket()
    try:
        there = ("127.0.0.1", link.port)
        a.sendto(_frame(_hb(), 245, 190), there)
        assert read_until(link, lambda m: m.get_srcSystem() == 245)
        assert link.peers == [a.getsockname()]
        t[0] = 9.0
        b.sendto(_frame(_hb(), 246, 190), there)
        assert read_until(link, lambda m: m.get_srcSystem() == 246)
        assert link.peers == [a.getsockname(), b.getsockname()]
        t[0] = 10.5  # a silent for 10.5 s, b for 1.5 s
        link.send(_frame(_hb(), 1, 191))
        assert link.peers == [b.getsockname()] and link.stats.peers_expired == 1
        b.settimeout(5.0)
        assert b.recv(1024)[5] == 1  # b still receives (from system 1)
        a.setblocking(False)
        try:
            a.recv(1024)
            raise AssertionError("an expired peer was sent to")
        except BlockingIOError:
            pass
        t[0] = 30.0
        assert not link.has_peer
    finally:
        link.close()
        a.close()
        b.close()
