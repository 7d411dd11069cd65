"""ArduPilot's own gimbal manager (ArduCopter 4.6.2 SITL, ``MNT1_TYPE 6``) drives
``steadyaim gimbal`` (issue 24 (b)).

The real firmware from ``../shared/sitl/arducopter-4.6.2`` (skipped where it is absent),
on loopback only (``run-copter.sh --loopback-only`` with every serial port an explicit
``udpclient:127.0.0.1`` port this test holds), ``--wipe``, a temporary work directory;
every process is ended. The ground station is this test (pymavlink's parser on a bound
socket). The oracle of every pointing check is the command sent and the vehicle's own
position and attitude as ArduPilot reports them, read with scipy and pymap3d, against the
device's GIMBAL_DEVICE_ATTITUDE_STATUS as ArduPilot forwards it to the ground station.

Timing: the boot (discovery after 10 s, arming once EKF3 uses GPS) runs at ``--speedup
3``; the pointing checks at speed-up 1 (``SIM_SPEEDUP``).
"""

from __future__ import annotations

import math
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _live import M, bound_udp_socket, elevation_azimuth_deg, listening_ports

pymap3d = pytest.importorskip("pymap3d")

SITL = Path(__file__).resolve().parents[1].parent / "shared" / "sitl" / "arducopter-4.6.2"
pytestmark = pytest.mark.skipif(not (SITL / "run-copter.sh").exists(),
                                reason=f"ArduCopter SITL not found at {SITL}")
GCS_IDS = (255, 190)
GDF_RETRACT = M.GIMBAL_DEVICE_FLAGS_RETRACT
GDF_VEHICLE = M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME


class Gcs:
    """A ground station on a bound UDP socket (ArduPilot's SERIAL0 sends to it)."""

    def __init__(self):
        self.sock = bound_udp_socket()
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.peer = None
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.enc = M.MAVLink(None, srcSystem=GCS_IDS[0], srcComponent=GCS_IDS[1])
        self.last: dict = {}  # (type, src component) -> newest message
        self.texts: list[str] = []
        self.acks: list = []
        self._next_hb = 0.0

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
                if t == "STATUSTEXT":
                    self.texts.append(m.text)
                elif t == "COMMAND_ACK":
                    self.acks.append(m)

    def send(self, msg):
        self.sock.sendto(msg.pack(self.enc, force_mavlink1=False), self.peer)
        self.enc.seq = (self.enc.seq + 1) % 256

    def command(self, cmd, *p, timeout=3.0):
        """COMMAND_LONG to 1/1; its ACK's result (None: no ACK)."""
        p = list(p) + [0.0] * (7 - len(p))
        self.acks.clear()
        self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        try:
            self.pump(timeout, lambda: any(a.command == cmd for a in self.acks), f"ACK {cmd}")
        except AssertionError:
            return None
        return next(a.result for a in self.acks if a.command == cmd)

    def command_int(self, cmd, frame, p1, p2, p3, p4, x, y, z, timeout=3.0):
        self.acks.clear()
        self.send(M.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z))
        self.pump(timeout, lambda: any(a.command == cmd for a in self.acks), f"ACK {cmd}")
        return next(a.result for a in self.acks if a.command == cmd)

    def param(self, name, value):
        self.send(M.MAVLink_param_set_message(1, 1, name.encode(), float(value),
                                              M.MAV_PARAM_TYPE_REAL32))


def _free_instance() -> int:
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


def _angdiff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _stop(proc):
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def test_ardupilot_drives_steadyaim_gimbal(tmp_path):
    t_start = time.monotonic()
    gcs = Gcs()
    spare = bound_udp_socket()  # SERIAL1 goes here (nothing listens on TCP)
    parm = tmp_path / "extra.parm"
    # boot-time stream rates for this ground station; log while disarmed too (MNT records)
    parm.write_text("SR0_EXTRA1 10\nSR0_POSITION 5\nSR0_EXTRA3 2\nLOG_DISARMED 1\n")
    gimbal = sitl = None
    try:
        gimbal = subprocess.Popen(
            [sys.executable, "-m", "steadyaim", "gimbal", "--link", "udpin:127.0.0.1:0",
             "--duration", "150"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")
                 + os.pathsep + os.environ.get("PYTHONPATH", "")})
        gport = listening_ports(gimbal.stderr.fileno(), 1)["link"]
        sitl = subprocess.Popen(
            [str(SITL / "run-copter.sh"), "--loopback-only", "--wipe", "-I",
             str(_free_instance()), "--workdir", str(tmp_path / "sitl"), "--speedup", "3",
             "--serial0", f"udpclient:127.0.0.1:{gcs.port}",
             "--serial1", f"udpclient:127.0.0.1:{spare.getsockname()[1]}",
             "--gimbal-udp", str(gport), "--params", str(parm)],
            stdout=open(tmp_path / "sitl.out", "w"), stderr=subprocess.STDOUT)
        # 1. discovery: ArduPilot asks for GIMBAL_DEVICE_INFORMATION and prints the answer
        gcs.pump(40, lambda: any(t.startswith("Mount: steadyaim") for t in gcs.texts),
                 "Mount: steadyaim ... (the device information)")
        t_found = time.monotonic() - t_start
        gcs.pump(5, lambda: ("GIMBAL_DEVICE_ATTITUDE_STATUS", 154) in gcs.last,
                 "the device's attitude status, forwarded")
        # 2. healthy: arming is allowed (GUIDED; retry while EKF3 is not yet using GPS)
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4) == 0
        armed = None
        end = time.monotonic() + 40
        while armed != M.MAV_RESULT_ACCEPTED and time.monotonic() < end:
            armed = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if armed != M.MAV_RESULT_ACCEPTED:
                gcs.pump(1.0)
        assert armed == M.MAV_RESULT_ACCEPTED, gcs.texts[-10:]
        t_armed = time.monotonic() - t_start
        assert not any("Mount" in t and "PreArm" in t for t in gcs.texts), gcs.texts
        gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        gcs.param("SIM_SPEEDUP", 1)  # the pointing checks at real time

        def reported():
            s = gcs.last[("GIMBAL_DEVICE_ATTITUDE_STATUS", 154)]
            return s, elevation_azimuth_deg(s.q)

        def heading():
            return math.degrees(gcs.last[("ATTITUDE", 1)].yaw)

        def follows(pitch, yaw_vehicle, tol=0.5, what=""):
            def ok():
                s, (p, y) = reported()
                return s.flags & GDF_VEHICLE and abs(p - pitch()) < tol and \
                    _angdiff(y, yaw_vehicle()) < tol
            t0 = time.monotonic()
            gcs.pump(10, ok, what)
            return time.monotonic() - t0

        # 3. an angle command, RC-free: pitch -30, yaw 20 relative to the vehicle (flags 0)
        r = gcs.command(M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -30, 20, math.nan, math.nan, 0,
                        0, 0)
        assert r == M.MAV_RESULT_ACCEPTED
        t_angle = follows(lambda: -30.0, lambda: 20.0, what="pitch -30, yaw 20")
        # the older DO_MOUNT_CONTROL (mode MAVLINK_TARGETING): pitch -45, yaw 30
        r = gcs.command(M.MAV_CMD_DO_MOUNT_CONTROL, -45, 0, 30, 0, 0, 0,
                        M.MAV_MOUNT_MODE_MAVLINK_TARGETING)
        assert r == M.MAV_RESULT_ACCEPTED
        follows(lambda: -45.0, lambda: 30.0, what="pitch -45, yaw 30")
        # 4. an ROI 100 m east and 20 m below home: the line of sight from the vehicle's
        # own position (pymap3d), yaw in earth frame minus the vehicle's heading
        gp = gcs.last[("GLOBAL_POSITION_INT", 1)]
        lat0, lon0, h0 = gp.lat * 1e-7, gp.lon * 1e-7, gp.alt * 1e-3
        lat, lon, _ = pymap3d.enu2geodetic(100.0, 0.0, 0.0, lat0, lon0, h0)
        rel_alt = gp.relative_alt * 1e-3
        r = gcs.command_int(M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                            0, 0, 0, 0, int(round(lat * 1e7)), int(round(lon * 1e7)), -20.0)
        assert r == M.MAV_RESULT_ACCEPTED

        def roi():
            g = gcs.last[("GLOBAL_POSITION_INT", 1)]
            e, n, u = pymap3d.geodetic2enu(lat, lon, h0 - 20.0 - rel_alt, g.lat * 1e-7,
                                           g.lon * 1e-7, g.alt * 1e-3)
            return math.degrees(math.atan2(u, math.hypot(e, n))), math.degrees(
                math.atan2(e, n))

        t_roi = follows(lambda: roi()[0], lambda: roi()[1] - heading(), tol=0.5,
                        what="the ROI")
        errs = []  # angle between the reported and the true line of sight, for 2 s
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            gcs.pump(0.1)
            s, (p, y) = reported()
            p0, y0 = roi()
            errs.append(_angle(p, y + heading(), p0, y0))
        errs.sort()
        roi_median, roi_max = errs[len(errs) // 2], errs[-1]
        assert roi_median < 0.3, errs
        # 5. retract: the joints stowed at zero (not stabilised), flagged RETRACT
        r = gcs.command(M.MAV_CMD_DO_MOUNT_CONTROL, 0, 0, 0, 0, 0, 0,
                        M.MAV_MOUNT_MODE_RETRACT)
        assert r == M.MAV_RESULT_ACCEPTED

        def retracted():
            s, (p, y) = reported()
            a = gcs.last[("ATTITUDE", 1)]
            return s.flags & GDF_RETRACT and abs(p - math.degrees(a.pitch)) < 0.5 and \
                _angdiff(y, 0.0) < 0.5
        gcs.pump(10, retracted, "retracted")
        gcs.pump(1.0)
        assert retracted()  # it stays there (ArduPilot's zero attitude sent with RETRACT)
        # 6. neutral: level, straight ahead (MNT1_NEUTRAL_* = 0)
        r = gcs.command(M.MAV_CMD_DO_MOUNT_CONTROL, 0, 0, 0, 0, 0, 0,
                        M.MAV_MOUNT_MODE_NEUTRAL)
        assert r == M.MAV_RESULT_ACCEPTED
        follows(lambda: 0.0, lambda: 0.0, what="neutral")
        # 7. a rate, RC-free: pitch -10 deg/s (ArduPilot sends rate set-points, q NaN)
        r = gcs.command(M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, math.nan, math.nan, -10.0, 0.0,
                        0, 0, 0)
        assert r == M.MAV_RESULT_ACCEPTED
        gcs.pump(0.5)
        t0, p0 = time.monotonic(), reported()[1][0]
        gcs.pump(1.5)
        rate = (reported()[1][0] - p0) / (time.monotonic() - t0)
        assert abs(rate + 10.0) < 1.5, rate
        wall = time.monotonic() - t_start
        print(f"\nSITL gimbal: discovered {t_found:.1f} s, armed {t_armed:.1f} s, angle "
              f"reached in {t_angle:.2f} s, ROI in {t_roi:.2f} s (error median "
              f"{roi_median:.3f}, max {roi_max:.3f} deg over {len(errs)} samples), pitch "
              f"rate {rate:.2f} deg/s, whole test {wall:.1f} s")
    finally:
        _stop(sitl)
        _stop(gimbal)
        gcs.close()
        spare.close()
    assert gimbal.returncode == 0 or gimbal.returncode == -15
    # the DataFlash log has MNT records of the moving gimbal (the device's own attitude)
    from pymavlink import DFReader

    logs = sorted((tmp_path / "sitl" / "logs").glob("*.BIN"))
    assert logs, "no DataFlash log"
    log = DFReader.DFReader_binary(str(logs[-1]))
    pitch = []
    while (m := log.recv_match(type="MNT")) is not None:
        pitch.append(m.Pitch)
    print(f"MNT records: {len(pitch)}, pitch {min(pitch):.1f}..{max(pitch):.1f} deg")
    assert len(pitch) > 100 and min(pitch) < -30 and max(pitch) > -5  # it moved


def _angle(p1, y1, p2, y2):
    """Angle between two lines of sight given as (pitch, yaw) in degrees, degrees."""
    p1, y1, p2, y2 = map(math.radians, (p1, y1, p2, y2))
    c = math.sin(p1) * math.sin(p2) + math.cos(p1) * math.cos(p2) * math.cos(y1 - y2)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
