"""ArduPilot's own gimbal manager (ArduCopter 4.6.2 SITL, ``MNT1_TYPE 6``) drives
``steadyaim gimbal`` (issue 24 (b)).

The real firmware from ``../shared/sitl/arducopter-4.6.2`` (skipped where it is absent),
on loopback only (``run-copter.sh --loopback-only`` with every serial port an explicit
``udpclient:127.0.0.1`` port this test holds), ``--wipe``, a temporary work directory;
every process is ended. The ground station is this test (pymavlink's parser on a bound
socket). The oracle of every pointing check is the command sent and the vehicle's attitude
as ArduPilot reports it, and for the ROI the line of sight from SITL's true position
(SIMSTATE, ``_sitl.roi_error``), read with scipy and pymap3d, against the device's
GIMBAL_DEVICE_ATTITUDE_STATUS as ArduPilot forwards it to the ground station.

Timing: the boot (discovery after 10 s, arming once EKF3 uses GPS) runs at ``--speedup
3``; the pointing checks at speed-up 1 (``SIM_SPEEDUP``).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _live import M, bound_udp_socket, elevation_azimuth_deg, listening_ports
from _sitl import SKIP_WITHOUT_SITL, Gcs, angdiff, roi_error, start_sitl, stop, true_los

pymap3d = pytest.importorskip("pymap3d")

pytestmark = SKIP_WITHOUT_SITL
GDF_RETRACT = M.GIMBAL_DEVICE_FLAGS_RETRACT
GDF_VEHICLE = M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME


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
        sitl = start_sitl(tmp_path / "sitl", gcs.port, [spare], parm, gimbal_udp=gport)
        # 1. discovery: ArduPilot asks for GIMBAL_DEVICE_INFORMATION and prints the answer
        gcs.pump(40, lambda: any(t.startswith("Mount: steadyaim") for t in gcs.texts),
                 "Mount: steadyaim ... (the device information)")
        t_found = time.monotonic() - t_start
        gcs.pump(5, lambda: ("GIMBAL_DEVICE_ATTITUDE_STATUS", 154) in gcs.last,
                 "the device's attitude status, forwarded")
        # 2. healthy: arming is allowed (GUIDED; retry while EKF3 is not yet using GPS)
        gcs.arm()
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
                    angdiff(y, yaw_vehicle()) < tol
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

        target = (lat, lon, h0 - 20.0 - rel_alt)

        def roi():
            return true_los(gcs, target)

        t_roi = follows(lambda: roi()[0], lambda: roi()[1] - heading(), tol=0.5,
                        what="the ROI")
        errs = []  # angle between the reported and the true line of sight, for 2 s
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            gcs.pump(0.1)
            errs.append(roi_error(gcs, reported()[0], target))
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
                angdiff(y, 0.0) < 0.5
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
        stop(sitl)
        stop(gimbal)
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

