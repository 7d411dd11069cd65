"""Shared helpers of the ArduCopter SITL tests (``tests/test_sitl_*.py``) and of
``benchmarks/bench_sitl.py``: where the SITL is, starting it on loopback, a ground station on
a bound loopback socket, a free instance number, a circle mission, the pointing error
against SITL's true position (SIMSTATE), ending a process.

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

import pymap3d
import pytest
from _live import M, bound_udp_socket, elevation_azimuth_deg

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

    def command_int(self, cmd, frame, p1, p2, p3, p4, x, y, z, timeout=3.0, target=(1, 1)):
        self.acks.clear()
        self.send(M.MAVLink_command_int_message(*target, frame, cmd, 0, 0, p1, p2, p3, p4,
                                                x, y, z))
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


_HANDED_OUT: set[int] = set()


def free_instance() -> int:
    """A SITL instance whose RC-input UDP port (5501 + 10 N, SITL binds it on every
    interface) is free now, and not handed out before by this process (a SITL started a
    moment ago may not have bound its port yet); TCP is not used (every serial port is a
    udpclient)."""
    for n in random.sample(range(1, 60), 59):
        if n in _HANDED_OUT:
            continue
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", 5501 + 10 * n))
            _HANDED_OUT.add(n)
            return n
        except OSError:
            continue
        finally:
            s.close()
    pytest.skip("no free SITL instance")


def start_sitl(workdir, serial0, spare, params, *, home=None, speedup=3, gimbal_udp=None):
    """ArduCopter SITL on loopback only (``--loopback-only``, every serial port an explicit
    ``udpclient:127.0.0.1`` port), ``--wipe``, in ``workdir`` (its output in
    ``workdir.out``), on a free instance. SERIAL0 goes to ``serial0``, SERIAL1 and SERIAL2 to
    the bound sockets ``spare`` (SERIAL2 to ``gimbal_udp`` with ``MNT1_TYPE 6`` when given,
    and ``spare`` has one socket); ``home`` (lat, lon, h MSL) or the script's default."""
    workdir = Path(workdir)
    serials = ["--serial0", f"udpclient:127.0.0.1:{serial0}",
               "--serial1", f"udpclient:127.0.0.1:{spare[0].getsockname()[1]}"]
    if gimbal_udp is None:
        serials += ["--serial2", f"udpclient:127.0.0.1:{spare[1].getsockname()[1]}"]
    else:
        serials += ["--gimbal-udp", str(gimbal_udp)]
    if home is not None:
        serials += ["--home", f"{home[0]:.7f},{home[1]:.7f},{home[2]:g},0"]
    return subprocess.Popen(
        [str(SITL / "run-copter.sh"), "--loopback-only", "--wipe", "-I", str(free_instance()),
         "--workdir", str(workdir), "--speedup", str(speedup), *serials,
         "--params", str(params)],
        stdout=open(workdir.with_name(workdir.name + ".out"), "w"), stderr=subprocess.STDOUT)


def circle_mission(system, home, centre, radius, alt=20.0, turns=10):
    """Mission items for ``system``: home, take off to ``alt`` m, then ``turns`` circles of
    ``radius`` m around ``centre`` (lat, lon) at ``alt`` (NAV_LOITER_TURNS, flown in AUTO)."""
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return [M.MAVLink_mission_item_int_message(
        system, 1, seq, frame, cmd, 0, 1, *p, int(round(la * 1e7)), int(round(lo * 1e7)),
        a, M.MAV_MISSION_TYPE_MISSION) for seq, frame, cmd, p, la, lo, a in [
        (0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), *home[:2], 0),
        (1, rel, M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0), 0, 0, alt),
        (2, rel, M.MAV_CMD_NAV_LOITER_TURNS, (turns, 0, radius, 0), *centre[:2], alt)]]


def true_position(gcs, system=1):
    """(lat, lon, h MSL) of ``system``'s true position as SITL simulates it: SIMSTATE
    lat/lon, and GLOBAL_POSITION_INT altitude (SIMSTATE has none)."""
    ss = gcs.of[("SIMSTATE", system, 1)]
    g = gcs.of[("GLOBAL_POSITION_INT", system, 1)]
    return ss.lat * 1e-7, ss.lng * 1e-7, g.alt * 1e-3


def true_los(gcs, target, system=1):
    """(elevation, azimuth) deg from ``system``'s true position to ``target`` (lat, lon, h
    MSL), exact WGS-84 with pymap3d."""
    e, n, u = pymap3d.geodetic2enu(*target, *true_position(gcs, system))
    return math.degrees(math.atan2(u, math.hypot(e, n))), math.degrees(math.atan2(e, n))


def reported_boresight(gcs, status, system=1):
    """(elevation, azimuth) deg of the boresight a GIMBAL_DEVICE_ATTITUDE_STATUS reports, in
    the earth frame. A yaw in the vehicle frame is turned with the heading the device
    reports with it (common.xml: ``q_earth = q_delta_yaw * q_vehicle``), or, where
    ``delta_yaw`` is NaN, the autopilot's (ATTITUDE), as ArduPilot reads every device."""
    p, y = elevation_azimuth_deg(status.q)
    if not status.flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME:
        assert status.flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, status.flags
        dy = status.delta_yaw
        y += math.degrees(dy if math.isfinite(dy) else gcs.of[("ATTITUDE", system, 1)].yaw)
    return p, y


def roi_error(gcs, status, target, system=1):
    """The ROI error: angle (deg) between the boresight a GIMBAL_DEVICE_ATTITUDE_STATUS
    reports (:func:`reported_boresight`) and the true line of sight from ``system`` to
    ``target`` (:func:`true_los`)."""
    return los_angle(*reported_boresight(gcs, status, system), *true_los(gcs, target, system))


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
