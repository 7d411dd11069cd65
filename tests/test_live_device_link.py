"""``steadyaim serve --gimbal URL``: what a real (external) gimbal device receives.

A pymavlink "device" (1/154) on the gimbal link reads GIMBAL_DEVICE_SET_ATTITUDE and
AUTOPILOT_STATE_FOR_GIMBAL_DEVICE; the vehicle is a pymavlink stream. Checked: the
set-point rate, the autopilot-state rate and its measured delay, the nadir (no NaN, no
flip while the line of sight crosses the turntable's nadir), link loss (hold, flag,
STATUSTEXT, recovery) and that routing reaches the device and the ground station.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from _live import FakeVehicle, Gcs, M, serve
from scipy.spatial.transform import Rotation

NAN = float("nan")


def _attitude(t):
    # slow yaw, and a pitch wobble of +-3 deg so the straight-down line of sight crosses the
    # turntable's nadir back and forth
    return 0.3 * t, math.radians(3.0) * math.sin(2 * math.pi * 0.5 * t), 0.0


@pytest.fixture(scope="module")
def rig():
    with serve("--gimbal", "udpin:127.0.0.1:0", "--rate", "100", duration=40.0) as (
            proc, ap, (g1,)):
        gport = proc.ports["gimbal"]
        with FakeVehicle(ap, _attitude, rate=100.0) as veh:
            dev = Gcs(gport, 1, 154)
            gcs = Gcs(g1)
            dev.mav.heartbeat_send(M.MAV_TYPE_GIMBAL, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            # a device whose pitch passes the nadir (+-135 deg), so no azimuth flip is needed
            dev.mav.gimbal_device_information_send(0, b"test", b"fake", b"", 1, 1, 0, 0, 0,
                                                   0, 0, -2.356, 2.356, -math.pi, math.pi, 0)
            try:
                assert gcs.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 5.0)
                yield proc, veh, dev, gcs
            finally:
                dev.close()
                gcs.close()


def _collect(dev, seconds, types):
    while dev.conn.recv_msg() is not None:  # what was sent before now is not asked about
        pass
    out = {t: [] for t in types}
    end = time.monotonic() + seconds
    next_hb = 0.0
    while time.monotonic() < end:
        if time.monotonic() > next_hb:  # a device heartbeats; the router learns it is here
            dev.mav.heartbeat_send(M.MAV_TYPE_GIMBAL, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            next_hb = time.monotonic() + 0.5
        m = dev.conn.recv_match(blocking=True, timeout=0.02)
        if m is not None and m.get_type() in out:
            out[m.get_type()].append((time.monotonic(), m))
    return out


def test_setpoints_and_autopilot_state_reach_the_device(rig):
    _, _, dev, gcs = rig
    got = _collect(dev, 2.0, ("GIMBAL_DEVICE_SET_ATTITUDE", "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE",
                              "ATTITUDE_QUATERNION"))
    sp = got["GIMBAL_DEVICE_SET_ATTITUDE"]
    aps = got["AUTOPILOT_STATE_FOR_GIMBAL_DEVICE"]
    assert sp and aps  # their rates are tested in process (test_gimbal_manager_protocol.py)
    assert all(m.target_component == 154 for _, m in sp)
    assert len(got["ATTITUDE_QUATERNION"]) > 100  # broadcasts are routed to the device link
    m = aps[-1][1]
    # the delay is measured: positive and below 50 ms on 127.0.0.1 (PX4 sends 0)
    assert 0 < m.q_estimated_delay_us < 50_000
    # the vehicle attitude it carries is the vehicle's (scipy's ZYX of the quaternion)
    w, x, y, z = m.q
    yaw = Rotation.from_quat([x, y, z, w]).as_euler("ZYX")[0]
    assert abs(math.remainder(yaw - 0.3 * (time.monotonic() - rig[1].t0), 2 * math.pi)) < 0.05


def test_nadir_gives_no_nan_and_no_flip(rig):
    _, _, dev, gcs = rig
    assert gcs.command(1001, -2, -2, -1, -1).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(1000, -90, 0, NAN, NAN, 0, 0, 0).result == M.MAV_RESULT_ACCEPTED
    time.sleep(0.1)
    sp = _collect(dev, 2.0, ("GIMBAL_DEVICE_SET_ATTITUDE",))["GIMBAL_DEVICE_SET_ATTITUDE"]
    qs = np.array([m.q for _, m in sp])
    assert len(qs) > 20 and np.all(np.isfinite(qs))  # (the rate is tested in process)
    R = Rotation.from_quat(qs[:, [1, 2, 3, 0]])
    fwd = R.apply([1.0, 0.0, 0.0])
    assert np.degrees(np.arccos(np.clip(fwd[:, 2], -1, 1))).max() < 0.1  # straight down
    # consecutive set-points differ by a small rotation: no 180 deg flip about the boresight
    step = np.degrees((R[1:] * R[:-1].inv()).magnitude())
    assert step.max() < 3.0


def test_link_loss_holds_flags_and_recovers(rig):
    _, veh, dev, gcs = rig
    assert gcs.command(1001, -2, -2, -1, -1).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(1000, -30, 0, NAN, NAN, 0, 0, 0).result == M.MAV_RESULT_ACCEPTED
    time.sleep(0.3)
    veh.paused = True
    t0 = time.monotonic()
    txt = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "no vehicle attitude" in m.text,
                   2.0)
    assert txt is not None
    assert 0.3 < time.monotonic() - t0 < 1.5
    sp = _collect(dev, 0.5, ("GIMBAL_DEVICE_SET_ATTITUDE",))["GIMBAL_DEVICE_SET_ATTITUDE"]
    qs = np.array([m.q for _, m in sp])
    assert len(qs) > 20 and np.ptp(qs, axis=0).max() < 1e-6  # hold: the same set-point
    veh.paused = False
    txt = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "attitude received" in m.text, 2.0)
    assert txt is not None



def test_sigterm_ends_the_service_cleanly(rig):
    import signal

    proc = rig[0]
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(5) == 0
