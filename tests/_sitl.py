"""Shared helpers of the ArduCopter SITL tests (``tests/test_sitl_*.py``): where the SITL
is, a ground station on a bound loopback socket, a free instance number, ending a process.

The SITL is the real firmware in ``../shared/sitl/arducopter-4.6.2`` (its README has the
recipe); a test module sets ``pytestmark = SKIP_WITHOUT_SITL``.
"""

from __future__ import annotations

import collections
import math
import random
import socket
import subprocess
import time
from pathlib import Path

import pytest
from _live import M, bound_udp_socket

SITL = Path(__file__).resolve().parents[1].parent / "shared" / "sitl" / "arducopter-4.6.2"
SKIP_WITHOUT_SITL = pytest.mark.skipif(not (SITL / "run-copter.sh").exists(),
                                       reason=f"ArduCopter SITL not found at {SITL}")
GCS_IDS = (255, 190)


class Gcs:
    """A ground station on a bound UDP socket (ArduPilot's SERIAL0 sends to it)."""

    def __init__(self, peer=None):
        self.sock = bound_udp_socket()
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.peer = peer  # None: whoever sends first (a SITL serial port's udpclient)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.enc = M.MAVLink(None, srcSystem=GCS_IDS[0], srcComponent=GCS_IDS[1])
        self.last: dict = {}  # (type, src component) -> newest message
        self.of: dict = {}  # (type, src system, src component) -> newest message
        self.texts: list[str] = []
        self.acks: list = []
        self.history: dict = {}  # type -> its recent messages, for the types keep() names
        self._next_hb = 0.0

    def keep(self, *types, n=100):
        """Keep the last ``n`` messages of each of ``types`` in :attr:`history`."""
        for t in types:
            self.history.setdefault(t, collections.deque(maxlen=n))

    def close(self):
        self.sock.close()

    def pump(self, seconds=0.0, until=None, what="condition"):
        """Read for ``seconds``, or until ``until()`` is true (AssertionError after
        ``seconds``: every wait has its deadline)."""
        end = time.monotonic() + seconds
        while True:
            if until is not None and until():
                return
            if self.peer is not None and time.monotonic() >= self._next_hb:
                # ArduPilot forwards (the device's status) only to links it heard a system on
                self._next_hb = time.monotonic() + 1.0
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                      0, 0, M.MAV_STATE_ACTIVE, 3))
            if time.monotonic() >= end:
                if until is not None:
                    raise AssertionError(f"timed out after {seconds:g} s waiting for {what}; "
                                         f"statustext: {self.texts[-8:]}")
                return
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            self.peer = addr
            for m in self.parser.parse_buffer(data) or []:
                t = m.get_type()
                self.last[(t, m.get_srcComponent())] = m
                self.of[(t, m.get_srcSystem(), m.get_srcComponent())] = m
                if t in self.history:
                    self.history[t].append(m)
                if t == "STATUSTEXT":
                    self.texts.append(m.text)
                elif t == "COMMAND_ACK":
                    self.acks.append(m)

    def send(self, msg):
        self.sock.sendto(msg.pack(self.enc, force_mavlink1=False), self.peer)
        self.enc.seq = (self.enc.seq + 1) % 256

    def command(self, cmd, *p, timeout=3.0, target=(1, 1)):
        """COMMAND_LONG to ``target``; the result of its ACK from that system (None: no
        ACK)."""
        p = list(p) + [0.0] * (7 - len(p))
        self.acks.clear()
        self.send(M.MAVLink_command_long_message(*target, cmd, 0, *p))

        def mine(a):
            return a.command == cmd and a.get_srcSystem() == target[0]
        try:
            self.pump(timeout, lambda: any(mine(a) for a in self.acks), f"ACK {cmd}")
        except AssertionError:
            return None
        return next(a.result for a in self.acks if mine(a))

    def command_int(self, cmd, frame, p1, p2, p3, p4, x, y, z, timeout=3.0):
        self.acks.clear()
        self.send(M.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z))
        self.pump(timeout, lambda: any(a.command == cmd for a in self.acks), f"ACK {cmd}")
        return next(a.result for a in self.acks if a.command == cmd)

    def upload_mission(self, items, timeout=10.0, target=(1, 1)):
        """Upload ``items`` (MAVLink_mission_item_int_message each, addressed to ``target``)
        by the mission protocol, answering the autopilot's requests; its MISSION_ACK type."""
        ack_key = ("MISSION_ACK", *target)
        self.of.pop(ack_key, None)
        self.send(M.MAVLink_mission_count_message(*target, len(items),
                                                  M.MAV_MISSION_TYPE_MISSION))
        answered = None
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            req = self.of.get(("MISSION_REQUEST_INT", *target)) or \
                self.of.get(("MISSION_REQUEST", *target))
            if req is not None and req is not answered and req.target_system == GCS_IDS[0]:
                answered = req
                self.send(items[req.seq])
            ack = self.of.get(ack_key)
            if ack is not None and ack.target_system == GCS_IDS[0]:
                return ack.type
            self.pump(0.05)
        raise AssertionError(f"mission upload timed out; statustext: {self.texts[-8:]}")

    def arm(self, target=(1, 1), within=40.0):
        """GUIDED, then arming retried every second while EKF3 does not yet use GPS (the
        README's recipe); AssertionError when not armed ``within`` s."""
        assert self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4,
                            target=target) == M.MAV_RESULT_ACCEPTED
        armed = None
        end = time.monotonic() + within
        while armed != M.MAV_RESULT_ACCEPTED and time.monotonic() < end:
            armed = self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=target)
            if armed != M.MAV_RESULT_ACCEPTED:
                self.pump(1.0)
        assert armed == M.MAV_RESULT_ACCEPTED, self.texts[-10:]

    def param(self, name, value, target=(1, 1)):
        self.send(M.MAVLink_param_set_message(*target, name.encode(), float(value),
                                              M.MAV_PARAM_TYPE_REAL32))


def free_instance() -> int:
    """A SITL instance whose RC-input UDP port (5501 + 10 N, SITL binds it on every
    interface) is free now; TCP is not used (every serial port is a udpclient)."""
    for n in random.sample(range(1, 60), 59):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", 5501 + 10 * n))
            return n
        except OSError:
            continue
        finally:
            s.close()
    pytest.skip("no free SITL instance")


def angdiff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def stop(proc):
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def los_angle(p1, y1, p2, y2):
    """Angle between two lines of sight given as (pitch, yaw) in degrees, degrees."""
    p1, y1, p2, y2 = map(math.radians, (p1, y1, p2, y2))
    c = math.sin(p1) * math.sin(p2) + math.cos(p1) * math.cos(p2) * math.cos(y1 - y2)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
