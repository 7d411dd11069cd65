"""``steadyaim gimbal --link URL`` as a process on loopback: a pymavlink autopilot (system
3, component 1) finds the device, asks for its information and points it through
GIMBAL_DEVICE_SET_ATTITUDE while streaming AUTOPILOT_STATE_FOR_GIMBAL_DEVICE, as ArduPilot
does (tests/test_sitl_gimbal.py runs the real ArduPilot where its SITL is present)."""

from __future__ import annotations

import math
import subprocess
import sys
import time

from _live import Gcs, M, elevation_azimuth_deg, listening_ports, q_ned_from_frd


def test_gimbal_process_takes_the_autopilots_system_id_and_follows_setpoints():
    proc = subprocess.Popen([sys.executable, "-m", "steadyaim", "gimbal", "--link",
                             "udpin:127.0.0.1:0", "--duration", "30"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ap = None
    try:
        port = listening_ports(proc.stderr.fileno(), 1)["link"]
        ap = Gcs(port, sysid=3, compid=1)
        ap.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4)
        hb = ap.wait(lambda m: m.get_type() == "HEARTBEAT", 3.0)
        assert hb is not None and hb.type == M.MAV_TYPE_GIMBAL
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (3, 154)
        ack = ap.command(M.MAV_CMD_REQUEST_MESSAGE, 283, target=(3, 154))
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        heading = math.radians(40.0)
        q_vehicle = q_ned_from_frd(heading, 0.0, 0.0)
        q_set = q_ned_from_frd(math.radians(15.0), math.radians(-35.0), 0.0)
        t0 = time.monotonic()
        last = None
        while time.monotonic() - t0 < 6.0:
            us = int((time.monotonic() - t0) * 1e6)
            ap.mav.autopilot_state_for_gimbal_device_send(3, 0, us, q_vehicle, 0, 0, 0, 0, 0,
                                                          0, 0, 0, 0.0)
            ap.mav.gimbal_device_set_attitude_send(3, 154, 28, q_set, math.nan, math.nan,
                                                   math.nan)  # ArduPilot's earth frame
            m = ap.wait(lambda m: m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS", 0.02)
            if m is not None:
                last = m
                el, az = elevation_azimuth_deg(m.q)  # yaw relative to the vehicle
                if abs(el + 35.0) < 0.2 and abs(az - (15.0 - 40.0)) < 0.2:
                    break
        assert last is not None and last.flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        el, az = elevation_azimuth_deg(last.q)
        assert abs(el + 35.0) < 0.2 and abs(az + 25.0) < 0.2, (el, az)
        assert abs(math.degrees(last.delta_yaw) - 40.0) < 0.01
    finally:
        if ap is not None:
            ap.close()
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
