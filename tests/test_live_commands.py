"""Gimbal-manager commands over MAVLink, driven by pymavlink ground stations.

One ``steadyaim serve --gimbal sim`` process with a pymavlink vehicle at a fixed attitude
and position; the checks read the ACKs, GIMBAL_MANAGER_STATUS and the simulated device's
GIMBAL_DEVICE_ATTITUDE_STATUS (boresight via scipy, target direction via pymap3d).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pymap3d
import pytest
from _live import FakeVehicle, Gcs, M, boresight_ned, elevation_azimuth_deg, serve

YAW, PITCH, ROLL = math.radians(-60.0), math.radians(4.0), math.radians(2.0)
POS = (47.3977, 8.5456, 520.0)  # the vehicle, MSL; home is 20 m below
NAN = float("nan")


@pytest.fixture(scope="module")
def rig():
    with serve(duration=60.0, gcs=2) as (proc, ap, (g1, g2)):
        with FakeVehicle(ap, lambda t: (YAW, PITCH, ROLL), rate=50.0, position=POS) as veh:
            a, b = Gcs(g1, 245, 190), Gcs(g2, 250, 190)
            try:
                assert a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 5.0)
                b.wait(lambda m: m.get_type() == "HEARTBEAT", 2.0)
                yield proc, veh, a, b
            finally:
                a.close()
                b.close()


def _boresight_after(gcs, seconds, until=None):
    """Device boresight (elevation, azimuth deg) and status: the first one for which
    ``until(el, az, status)`` holds, or the last one heard within ``seconds``."""
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        m = gcs.wait(lambda m: m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS", 1.0)
        if m is None:
            continue
        assert all(math.isfinite(x) for x in m.q)
        last = (elevation_azimuth_deg(m.q), m)
        if until is not None and until(*last[0], m):
            return last
    assert last is not None
    return last


def _near(el_want, az_want, tol=0.1):
    return lambda el, az, _m: abs(el - el_want) < tol and _angdiff(az, az_want) < tol


def _on(target, tol=0.1):
    return lambda _el, _az, m: _direction_error_deg(m.q, target, POS) < tol


def _angdiff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_information_and_unsupported_requests(rig):
    _, _, a, _ = rig
    t0 = time.monotonic()
    ack = a.command(512, 280)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    info = a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_INFORMATION", 1.0)
    assert info.gimbal_device_id == 154 and info.get_srcComponent() == 191
    ack = a.command(512, 147)  # BATTERY_STATUS: not the manager's to serve
    assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
    assert time.monotonic() - t0 < 1.0
    ack = a.command(31337)  # unknown command
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    # the streams' rates are tested in process (test_gimbal_manager_protocol.py)


def test_only_the_primary_moves_the_gimbal(rig):
    _, _, a, b = rig
    assert a.command(1001, -2, -2, -1, -1, 0, 0, 0).result == M.MAV_RESULT_ACCEPTED
    st = a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 1.0)
    assert (st.primary_control_sysid, st.primary_control_compid) == (245, 190)
    ack = b.command(1000, -20, 10, NAN, NAN, 0, 0, 154)
    assert ack.result == M.MAV_RESULT_DENIED
    ack = a.command(1000, -20, 10, NAN, NAN, 0, 0, 154)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    # b asks to release a's control: -3 only releases one's own; stays with a
    assert b.command(1001, -3, -3, -1, -1).result == M.MAV_RESULT_ACCEPTED
    st = a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 1.0)
    assert (st.primary_control_sysid, st.primary_control_compid) == (245, 190)
    # secondary: explicit ids
    assert a.command(1001, -1, -1, 250, 190).result == M.MAV_RESULT_ACCEPTED
    st = a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 1.0)
    assert (st.secondary_control_sysid, st.secondary_control_compid) == (250, 190)
    assert (st.primary_control_sysid, st.primary_control_compid) == (245, 190)
    # a releases; b may take over
    assert a.command(1001, -3, -3, 0, 0).result == M.MAV_RESULT_ACCEPTED
    assert b.command(1001, -2, -2, -1, -1).result == M.MAV_RESULT_ACCEPTED
    assert a.command(1000, 0, 0, NAN, NAN, 0, 0, 0).result == M.MAV_RESULT_DENIED
    assert b.command(1001, -3, -3, -1, -1).result == M.MAV_RESULT_ACCEPTED


def _take(gcs):
    assert gcs.command(1001, -2, -2, -1, -1).result == M.MAV_RESULT_ACCEPTED


def test_pitchyaw_long_and_int_set_attitude_and_set_pitchyaw(rig):
    _, _, a, _ = rig
    _take(a)
    # COMMAND_LONG, yaw lock: earth azimuth
    assert a.command(1000, -25, 100, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 0, 0).result \
        == M.MAV_RESULT_ACCEPTED
    (el, az), st = _boresight_after(a, 2.0, _near(-25, 100))
    assert abs(el + 25) < 0.1 and _angdiff(az, 100) < 0.1
    assert st.flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
    # COMMAND_INT, follow: relative to the heading (-60 deg)
    ack = a.command_int(1000, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, -15, 30, NAN, NAN, 0, 0, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    (el, az), _ = _boresight_after(a, 2.0, _near(-15, -30))
    assert abs(el + 15) < 0.1 and _angdiff(az, -60 + 30) < 0.1
    # GIMBAL_MANAGER_SET_PITCHYAW (radians), lock
    a.mav.gimbal_manager_set_pitchyaw_send(1, 191, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 0,
                                           math.radians(-40), math.radians(10), NAN, NAN)
    (el, az), _ = _boresight_after(a, 2.0, _near(-40, 10))
    assert abs(el + 40) < 0.1 and _angdiff(az, 10) < 0.1
    # GIMBAL_MANAGER_SET_ATTITUDE, rates only (quaternion NaN): yaw 20 deg/s in lock
    a.mav.gimbal_manager_set_attitude_send(1, 191, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 0,
                                           [NAN] * 4, NAN, 0.0, math.radians(20))
    (_, az0), s0 = _boresight_after(a, 0.5)
    t0 = time.monotonic()
    (_, az1), s1 = _boresight_after(a, 0.8)
    rate = ((az1 - az0 + 180) % 360 - 180) / (time.monotonic() - t0)
    assert rate == pytest.approx(20.0, rel=0.1)
    # GIMBAL_MANAGER_SET_ATTITUDE with a quaternion (earth frame): pitch -5, yaw 45
    from _live import q_ned_from_frd

    q = q_ned_from_frd(math.radians(45), math.radians(-5), 0.0)
    a.mav.gimbal_manager_set_attitude_send(1, 191, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 0, q,
                                           NAN, NAN, NAN)
    (el, az), _ = _boresight_after(a, 2.0, _near(-5, 45))
    assert abs(el + 5) < 0.1 and _angdiff(az, 45) < 0.1


def test_neutral_and_retract_flags(rig):
    _, _, a, _ = rig
    _take(a)
    ack = a.command(1000, -30, 30, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_NEUTRAL, 0, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    # neutral: "commonly forward-facing and horizontal" (common.xml), held level
    (el, az), st = _boresight_after(a, 2.0, _near(0.0, math.degrees(YAW)))
    assert st.flags & M.GIMBAL_DEVICE_FLAGS_NEUTRAL
    assert abs(el) < 0.1 and _angdiff(az, math.degrees(YAW)) < 0.1
    ack = a.command(1000, NAN, NAN, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_RETRACT, 0, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    _, st = _boresight_after(a, 0.3)
    assert st.flags & M.GIMBAL_DEVICE_FLAGS_RETRACT
    st = a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 1.0)
    assert st.flags & M.GIMBAL_MANAGER_FLAGS_RETRACT


def _direction_error_deg(q, target_lla, vehicle_lla):
    n, e, d = pymap3d.geodetic2ned(*target_lla, *vehicle_lla)
    want = np.array([n, e, d]) / math.sqrt(n * n + e * e + d * d)
    got = boresight_ned(q)
    return math.degrees(math.atan2(np.linalg.norm(np.cross(got, want)), got @ want))


def test_roi_location_frames_and_roi_none(rig):
    _, veh, a, _ = rig
    _take(a)
    tgt = (47.3990, 8.5440, 430.0)  # ~170 m away, 90 m below the vehicle (MSL)
    # global frame (MSL), COMMAND_INT
    ack = a.command_int(195, M.MAV_FRAME_GLOBAL_INT, 0, NAN, NAN, NAN,
                        int(tgt[0] * 1e7), int(tgt[1] * 1e7), tgt[2])
    assert ack.result == M.MAV_RESULT_ACCEPTED
    _, st = _boresight_after(a, 2.0, _on(tgt))
    assert _direction_error_deg(st.q, tgt, POS) < 0.1
    # away from it, then the same point relative to home (home is 500 m MSL: -70 m)
    assert a.command(197, 0).result == M.MAV_RESULT_ACCEPTED
    _, st = _boresight_after(a, 2.0, lambda _e, _a, m: _direction_error_deg(m.q, tgt, POS) > 5)
    assert _direction_error_deg(st.q, tgt, POS) > 5
    ack = a.command_int(195, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0, NAN, NAN, NAN,
                        int(tgt[0] * 1e7), int(tgt[1] * 1e7), tgt[2] - (POS[2] - 20))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    _, st = _boresight_after(a, 2.0, _on(tgt))
    assert _direction_error_deg(st.q, tgt, POS) < 0.1
    # a relative altitude taken as MSL would be far off: the frame matters
    wrong = (tgt[0], tgt[1], tgt[2] - (POS[2] - 20))
    assert _direction_error_deg(st.q, wrong, POS) > 10
    # COMMAND_LONG: degrees, MSL
    ack = a.command(195, 0, NAN, NAN, NAN, tgt[0], tgt[1], tgt[2])
    assert ack.result == M.MAV_RESULT_ACCEPTED
    # terrain frame: not supported, FAILED with a reason
    ack = a.command_int(195, M.MAV_FRAME_GLOBAL_TERRAIN_ALT, 0, NAN, NAN, NAN,
                        int(tgt[0] * 1e7), int(tgt[1] * 1e7), 10.0)
    assert ack.result == M.MAV_RESULT_FAILED
    assert a.command(197, 0).result == M.MAV_RESULT_ACCEPTED
    st = a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 1.0)
    assert st.flags & M.GIMBAL_MANAGER_FLAGS_NEUTRAL


def test_roi_sysid_follows_another_vehicle(rig):
    _, _, a, _ = rig
    _take(a)
    other = Gcs(a.port, 2, 1)  # system 2 on a's link
    try:
        other_pos = [47.3960, 8.5480, 480.0]
        for _ in range(5):
            other.mav.global_position_int_send(0, int(other_pos[0] * 1e7),
                                               int(other_pos[1] * 1e7), int(other_pos[2] * 1e3),
                                               0, 0, 0, 0, 0)
            time.sleep(0.05)
        assert a.command(198, 2, 0).result == M.MAV_RESULT_ACCEPTED  # system 2, all gimbals
        _, st = _boresight_after(a, 3.0, _on(other_pos))
        assert _direction_error_deg(st.q, other_pos, POS) < 0.1
        other_pos[1] = 8.5430  # it moves west
        for _ in range(5):
            other.mav.global_position_int_send(0, int(other_pos[0] * 1e7),
                                               int(other_pos[1] * 1e7), int(other_pos[2] * 1e3),
                                               0, 0, 0, 0, 0)
            time.sleep(0.05)
        _, st = _boresight_after(a, 3.0, _on(other_pos))
        assert _direction_error_deg(st.q, other_pos, POS) < 0.1
        assert a.command(198, 300, 0).result == M.MAV_RESULT_FAILED
    finally:
        other.close()
