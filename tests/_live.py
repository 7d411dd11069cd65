"""Helpers of the tests/test_live_*.py files: free ports, the serve process, a fake vehicle.

Everything runs on 127.0.0.1 on ports of the system's choice (port 0), held by whoever
bound them for as long as they are used; every process and thread started here is ended
by the caller's ``with`` block.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import subprocess
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported anywhere

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from steadyaim.cli.serve import listening_ports  # noqa: E402


def read_until(link, pred, limit: float = 5.0) -> list:
    """Messages a steadyaim ``Link`` read until one with ``pred`` true arrives (``limit`` s
    at most)."""
    out: list = []
    end = time.monotonic() + limit
    while time.monotonic() < end and not any(pred(m) for m in out):
        out += link.read()
    return out


def bound_udp_socket() -> socket.socket:
    """A UDP socket bound to a free port of 127.0.0.1 (port 0: the system's choice), kept
    open by the caller for as long as the port is used: no other process can take it."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


@contextlib.contextmanager
def serve(*extra, duration=60.0, gcs=1, env=None):
    """Run ``steadyaim serve`` with udpin autopilot/gcs links; yields (proc, ap_port, gcs_ports).

    Every udpin/tcpin link given as ``...:0`` (the autopilot's and the gcs links always
    are; ``extra`` may add ``--gimbal udpin:127.0.0.1:0``) binds a port of the system's
    choice, which serve prints at start-up; ``proc.ports`` maps link names to them.
    """
    cmd = [sys.executable, "-m", "steadyaim", "serve", "--autopilot", "udpin:127.0.0.1:0",
           "--quiet", "--duration", str(duration)]
    cmd += ["--gcs", "udpin:127.0.0.1:0"] * gcs
    cmd += list(extra)
    listeners = sum(a.startswith(("udpin:", "tcpin:")) and a.endswith(":0") for a in cmd)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, **(env or {})})
    try:
        proc.ports = listening_ports(proc.stderr.fileno(), listeners)
        yield proc, proc.ports["autopilot"], [proc.ports[f"gcs{i}"] for i in range(gcs)]
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def q_ned_from_frd(yaw, pitch, roll):
    """MAVLink attitude quaternion (wxyz) of aerospace ZYX angles (rad), via scipy."""
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return [w, x, y, z]


class FakeVehicle:
    """A pymavlink vehicle (sysid 1, compid 1) streaming a fixed or scripted attitude.

    ``attitude(t) -> (yaw, pitch, roll)`` rad; sends HEARTBEAT, ATTITUDE_QUATERNION and
    ATTITUDE at ``rate`` Hz, GLOBAL_POSITION_INT and HOME_POSITION at 5 Hz (``position``
    lat, lon, alt MSL) unless ``home`` is False. ``paused`` stops the attitude stream.
    """

    def __init__(self, port, attitude=lambda t: (0.0, 0.0, 0.0), *, rate=100.0,
                 position=(47.0, 8.0, 500.0), home=True, key=None):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1, dialect="ardupilotmega")
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.attitude = attitude
        self.rate = rate
        self.position = position
        self.home = home
        self.paused = False
        self.stop = False
        self.t0 = time.monotonic()
        self.received: list = []
        self._th = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._th.start()
        return self

    def __exit__(self, *a):
        self.stop = True
        self._th.join(5)
        self.conn.close()

    def _run(self):
        mav = self.conn.mav
        next_slow = 0.0
        k = 0
        while not self.stop:
            t = time.monotonic() - self.t0
            ms = int(t * 1000)
            if t >= next_slow:
                next_slow += 0.2
                mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 4)
                la, lo, al = self.position
                mav.global_position_int_send(ms, int(la * 1e7), int(lo * 1e7), int(al * 1e3),
                                             int(20 * 1e3), 0, 0, 0, 0)
                if self.home:
                    mav.home_position_send(int(la * 1e7), int(lo * 1e7), int((al - 20) * 1e3),
                                           0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
            if not self.paused:
                y, p, r = self.attitude(t)
                q = q_ned_from_frd(y, p, r)
                mav.attitude_quaternion_send(ms, *q, 0.0, 0.0, 0.0)
                mav.attitude_send(ms, r, p, y, 0.0, 0.0, 0.0)
            while True:
                m = self.conn.recv_msg()
                if m is None:
                    break
                self.received.append(m)
                if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and \
                        m.target_system == 1 and m.target_component == 1:
                    # an autopilot ACKs what it cannot do, or the client stalls
                    mav.command_ack_send(m.command, M.MAV_RESULT_UNSUPPORTED, 0, 0,
                                         m.get_srcSystem(), m.get_srcComponent())
            k += 1
            time.sleep(max(0.0, self.t0 + k / self.rate - time.monotonic()))


class Gcs:
    """A pymavlink ground station (245/190 unless told) on a udpin port of the service."""

    def __init__(self, port, sysid=245, compid=190, key=None):
        self.port = port
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="ardupilotmega")
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.mav = self.conn.mav

    def close(self):
        self.conn.close()

    def hello(self):
        self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)

    def wait(self, pred, timeout=3.0):
        """First message with ``pred(m)`` true within ``timeout`` s (None otherwise)."""
        end = time.monotonic() + timeout
        next_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_hb:
                self.hello()
                next_hb = time.monotonic() + 0.5
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is not None and m.get_type() != "BAD_DATA" and pred(m):
                return m
        return None

    def command(self, cmd, *params, target=(1, 191), timeout=1.5, tries=3):
        """COMMAND_LONG, the COMMAND_ACK for it (or None); resent like a GCS does."""
        p = list(params) + [0.0] * (7 - len(params))
        for i in range(tries):
            self.mav.command_long_send(target[0], target[1], cmd, i, *p)
            m = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout)
            if m is not None:
                return m
        return None

    def command_int(self, cmd, frame, p1, p2, p3, p4, x, y, z, target=(1, 191), timeout=1.5,
                    tries=3):
        for _ in range(tries):
            self.mav.command_int_send(target[0], target[1], frame, cmd, 0, 0, p1, p2, p3, p4,
                                      x, y, z)
            m = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout)
            if m is not None:
                return m
        return None


def boresight_ned(q):
    """Forward axis (NED) of a wxyz quaternion, via scipy."""
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).apply([1.0, 0.0, 0.0])


def elevation_azimuth_deg(q):
    n, e, d = boresight_ned(q)
    return math.degrees(math.atan2(-d, math.hypot(n, e))), math.degrees(math.atan2(e, n))


#: ``SO_TIMESTAMPNS`` / ``SCM_TIMESTAMPNS`` on Linux (the socket module does not name them).
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


def stamp_arrivals(sock: socket.socket) -> None:
    """Have the kernel time-stamp every datagram ``sock`` receives (read with
    :func:`recv_stamped`): arrival times that do not depend on when this process runs."""
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)


def recv_stamped(sock: socket.socket, timeout: float):
    """``(data, address, kernel receive time in s)`` of the next datagram on ``sock`` (set up
    by :func:`stamp_arrivals`), or None if none arrives within ``timeout`` s."""
    import select
    import struct

    if not select.select([sock], [], [], max(timeout, 0.0))[0]:
        return None
    data, anc, _, addr = sock.recvmsg(65536, socket.CMSG_SPACE(16))
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = struct.unpack("qq", payload[:16])
            return data, addr, sec + nsec * 1e-9
    raise RuntimeError("no kernel time stamp on the datagram (SO_TIMESTAMPNS not set?)")
