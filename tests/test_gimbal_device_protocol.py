"""The simulated gimbal device (``steadyaim gimbal``, ``serve --gimbal sim``) against
common.xml's Gimbal Protocol v2 device messages, in process, table by table.

No sockets and no clock: a :class:`DeviceRig` feeds the I/O-free
:class:`~steadyaim.live.SimGimbalDevice` what ArduPilot's driver (``MNT1_TYPE 6``) feeds a
device: AUTOPILOT_STATE_FOR_GIMBAL_DEVICE at 50 Hz from ``(1, 1)`` (no
ATTITUDE_QUATERNION) and GIMBAL_DEVICE_SET_ATTITUDE at 50 Hz. Enum values, command
parameter indices and flag names come from pymavlink's common.xml (``_mavlink_spec``);
the expected pointing from scipy (``_live.elevation_azimuth_deg``, ``q_ned_from_frd``).
"""

from __future__ import annotations

import math

import _mavlink_spec as S
import pytest
from _live import M, elevation_azimuth_deg, q_ned_from_frd
from scipy.spatial.transform import Rotation

from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live import SimGimbalDevice
from steadyaim.live.device import RETRACT_HOLD
from steadyaim.live.inputs import RATE_TIMEOUT

NAN = float("nan")
AUTOPILOT, MANAGER = (1, 1), (1, 1)
GDF = S.enum("GIMBAL_DEVICE_FLAGS")
CAPS = S.enum("GIMBAL_DEVICE_CAP_FLAGS")
RES = S.enum("MAV_RESULT")
RETRACT, NEUTRAL = GDF["GIMBAL_DEVICE_FLAGS_RETRACT"], GDF["GIMBAL_DEVICE_FLAGS_NEUTRAL"]
ROLL_LOCK, PITCH_LOCK, YAW_LOCK = (GDF["GIMBAL_DEVICE_FLAGS_ROLL_LOCK"],
                                   GDF["GIMBAL_DEVICE_FLAGS_PITCH_LOCK"],
                                   GDF["GIMBAL_DEVICE_FLAGS_YAW_LOCK"])
IN_VEHICLE, IN_EARTH = (GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME"],
                        GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME"])
AP_EARTH = ROLL_LOCK | PITCH_LOCK | YAW_LOCK  # ArduPilot's 28
HEADING = -60.0  # deg
_ENC: dict = {}


def _pack(msg, sender):
    enc = _ENC.setdefault(sender, new_encoder(*sender))
    msg.pack(enc)
    return msg


def _angdiff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _q(pitch_deg, yaw_deg):
    return q_ned_from_frd(math.radians(yaw_deg), math.radians(pitch_deg), 0.0)


class DeviceRig:
    """The device on a manual clock (1 ms steps), a vehicle at ``HEADING`` (turning at
    ``yaw_rate`` deg/s) heard through AUTOPILOT_STATE_FOR_GIMBAL_DEVICE at 50 Hz, and
    ``setpoint(t) -> GIMBAL_DEVICE_SET_ATTITUDE messages`` sent at 50 Hz."""

    def __init__(self, setpoint=lambda t: [], yaw_rate=0.0, **kw):
        self.dev = SimGimbalDevice(**kw)
        self.t = 0.0
        self.k = 0
        self.setpoint = setpoint
        self.yaw_rate = yaw_rate
        self.out: list = []

    def heading(self, t=None):
        return HEADING + self.yaw_rate * (self.t if t is None else t)

    def send(self, msg, sender=MANAGER):
        out = self.dev.handle(_pack(msg, sender), self.t)
        self.out += out
        return out

    def run(self, seconds):
        out = []
        for _ in range(round(seconds / 1e-3)):
            self.t += 1e-3
            self.k += 1
            if self.k % 20 == 0:
                q = q_ned_from_frd(math.radians(self.heading()), math.radians(3.0),
                                   math.radians(-2.0))
                self.send(M.MAVLink_autopilot_state_for_gimbal_device_message(
                    0, 0, int(self.t * 1e6), q, 0, 0, 0, 0, 0, 0, 0, 0,
                    math.radians(self.yaw_rate)), AUTOPILOT)
                for m in self.setpoint(self.t):
                    self.send(m)
            out += self.dev.update(self.t)
        self.out += out
        return out

    def status(self):
        return [m for m in self.out if m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS"][-1]

    def pointing(self):
        """(pitch, yaw) of the reported boresight, deg; yaw in the earth frame."""
        s = self.status()
        p, y = elevation_azimuth_deg(s.q)
        return p, y + (self.heading() if s.flags & IN_VEHICLE else 0.0)


def _set(flags, q=(NAN,) * 4, rates=(NAN, NAN, NAN), target=(1, 154)):
    return M.MAVLink_gimbal_device_set_attitude_message(*target, flags, list(q), *rates)


# ------------------------------------------------------------------ HEARTBEAT, ids
def test_heartbeat_is_a_gimbal_and_the_system_id_is_the_autopilots():
    dev = SimGimbalDevice(None)  # steadyaim gimbal without --sysid
    assert dev.update(0.0) == [] and dev.sysid is None  # nothing before the autopilot
    gcs_hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    dev.handle(_pack(gcs_hb, (255, 190)), 0.0)
    assert dev.sysid is None
    ap_hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                        0, 0, 4, 3)
    dev.handle(_pack(ap_hb, (7, 1)), 0.0)
    assert dev.sysid == 7
    hbs = [m for k in range(300) for m in dev.update(k * 0.01) if m.get_type() == "HEARTBEAT"]
    assert len(hbs) == 3 and all(m.type == M.MAV_TYPE_GIMBAL for m in hbs)  # (minimal.xml)


# ------------------------------------------------------------ GIMBAL_DEVICE_INFORMATION
def test_device_information_answers_request_message_per_common_xml():
    rig = DeviceRig()
    out = rig.send(M.MAVLink_command_long_message(
        1, 154, S.command_id("MAV_CMD_REQUEST_MESSAGE"), 0,
        *S.params("MAV_CMD_REQUEST_MESSAGE", Message_ID=283)))
    ack, info = out
    assert ack.result == RES["MAV_RESULT_ACCEPTED"] and (ack.target_system,
                                                        ack.target_component) == MANAGER
    assert info.get_type() == "GIMBAL_DEVICE_INFORMATION"
    assert info.cap_flags & ~S.all_bits("GIMBAL_DEVICE_CAP_FLAGS") == 0
    for cap in ("HAS_RETRACT", "HAS_NEUTRAL", "HAS_PITCH_AXIS", "HAS_YAW_AXIS", "HAS_YAW_LOCK"):
        assert info.cap_flags & CAPS[f"GIMBAL_DEVICE_CAP_FLAGS_{cap}"]
    assert not info.cap_flags & CAPS["GIMBAL_DEVICE_CAP_FLAGS_HAS_ROLL_AXIS"]
    # separate component: gimbal_device_id 0 ("must be set to 0", common.xml)
    assert "must be set to 0" in S.field_doc("GIMBAL_DEVICE_INFORMATION", "gimbal_device_id")
    assert info.gimbal_device_id == 0
    assert info.pitch_min < 0 < info.pitch_max and info.yaw_min == -math.pi == -info.yaw_max
    assert info.vendor_name == "steadyaim"


# ------------------------------------------------------------ GIMBAL_DEVICE_SET_ATTITUDE
@pytest.mark.parametrize("flags, pitch, yaw, want_yaw_earth", [
    (IN_EARTH, -30.0, 20.0, 20.0),
    (AP_EARTH, -30.0, 20.0, 20.0),  # ArduPilot, earth-frame yaw (legacy YAW_LOCK)
    (0, -30.0, 20.0, HEADING + 20.0),  # ArduPilot, vehicle-frame yaw: pitch still level
    (IN_VEHICLE | PITCH_LOCK, -30.0, 20.0, HEADING + 20.0),
], ids=["in_earth", "ardupilot_28", "ardupilot_0", "in_vehicle"])
def test_angle_setpoints_pitch_from_the_horizon_yaw_in_the_flagged_frame(flags, pitch, yaw,
                                                                         want_yaw_earth):
    # common.xml: without PITCH_LOCK the pitch would follow the vehicle; the device has no
    # pitch follow (its capabilities say so) and ArduPilot means the horizon (flags 0)
    assert not SimGimbalDevice().information_message(0).cap_flags & \
        CAPS["GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_FOLLOW"]
    rig = DeviceRig(lambda t: [_set(flags, _q(pitch, yaw))])
    rig.run(1.5)
    p, y = rig.pointing()
    assert abs(p - pitch) < 0.2 and _angdiff(y, want_yaw_earth) < 0.2


@pytest.mark.parametrize("flags, rates_deg, frame", [
    (0, (0.0, -10.0, 0.0), "vehicle"),  # ArduPilot's rate target (q NaN)
    (0, (0.0, 0.0, 15.0), "vehicle"),
    (AP_EARTH, (0.0, 0.0, 15.0), "earth"),
], ids=["pitch_rate", "yaw_rate_vehicle", "yaw_rate_earth"])
def test_rate_setpoints_turn_at_that_rate(flags, rates_deg, frame):
    rates = [math.radians(r) for r in rates_deg]
    rig = DeviceRig(lambda t: [_set(flags, rates=rates)], yaw_rate=5.0)
    rig.run(0.5)
    p0, y0 = rig.pointing()
    h0 = rig.heading()
    rig.run(1.0)
    p1, y1 = rig.pointing()
    dh = rig.heading() - h0 if frame == "vehicle" else 0.0  # the frame turns with the vehicle
    assert abs((p1 - p0) - rates_deg[1]) < 0.5
    assert abs(((y1 - y0 + 180) % 360 - 180) - (rates_deg[2] + dh)) < 0.5


def test_a_rate_not_refreshed_stops():
    rig = DeviceRig(lambda t: [_set(AP_EARTH, rates=(NAN, 0.0, math.radians(20.0)))]
                    if t < 0.03 else [])  # one message
    rig.run(1.0)
    assert _angdiff(rig.pointing()[1], -60.0) > 15.0  # it turns...
    rig.run(RATE_TIMEOUT)
    y0 = rig.pointing()[1]
    rig.run(1.0)
    assert _angdiff(rig.pointing()[1], y0) < 0.2


def test_retract_stows_the_joints_even_with_ardupilots_zero_attitude_each_cycle():
    # ArduPilot while retracted: {q NaN, rates 0, RETRACT} then {q identity, flags 0}
    pair = [_set(RETRACT, rates=(0.0, 0.0, 0.0)), _set(0, (1.0, 0.0, 0.0, 0.0))]
    rig = DeviceRig(lambda t: [_set(AP_EARTH, _q(-40.0, 50.0))] if t < 1.0 else pair)
    rig.run(3.0)
    s = rig.status()
    assert s.flags & RETRACT
    # joints at zero, not stabilised: the boresight is the vehicle's nose
    p, y = rig.pointing()
    assert abs(p - 3.0) < 0.2 and _angdiff(y, rig.heading()) < 0.2
    # after RETRACT_HOLD without RETRACT, set-points are taken again
    rig.setpoint = lambda t: [_set(AP_EARTH, _q(-10.0, 10.0))]
    rig.run(RETRACT_HOLD + 1.5)
    p, y = rig.pointing()
    assert not rig.status().flags & RETRACT and abs(p + 10.0) < 0.2 and _angdiff(y, 10) < 0.2


def test_neutral_is_level_ahead_and_stabilised():
    rig = DeviceRig(lambda t: [_set(NEUTRAL, _q(-40.0, 50.0))])
    rig.run(1.5)
    p, y = rig.pointing()
    assert rig.status().flags & NEUTRAL and abs(p) < 0.2 and _angdiff(y, HEADING) < 0.2


@pytest.mark.parametrize("msg", [
    _set(IN_EARTH | IN_VEHICLE, _q(-40.0, 50.0)),  # "other conditions ... are not allowed"
    _set(AP_EARTH),  # neither an attitude nor a rate
    _set(AP_EARTH, _q(-40.0, 50.0), target=(1, 155)),  # another device
    _set(AP_EARTH, (0.0, 0.0, 0.0, 0.0)),  # not a rotation
], ids=["both_frames", "all_nan", "other_device", "zero_q"])
def test_setpoints_that_mean_nothing_are_ignored(msg):
    rig = DeviceRig(lambda t: [_set(AP_EARTH, _q(-10.0, 10.0))] if t < 1.0 else [msg])
    rig.run(2.5)
    p, y = rig.pointing()
    assert abs(p + 10.0) < 0.2 and _angdiff(y, 10.0) < 0.2


# ------------------------------------------------------------ AUTOPILOT_STATE_FOR_GIMBAL_DEVICE
def test_the_vehicles_turn_from_autopilot_state_is_compensated():
    # the vehicle yaws at 30 deg/s (q and angular_velocity_z of AUTOPILOT_STATE); an
    # earth-frame set-point stays on its azimuth
    rig = DeviceRig(lambda t: [_set(AP_EARTH, _q(-20.0, 100.0))], yaw_rate=30.0)
    rig.run(1.5)
    worst = 0.0
    for _ in range(10):
        rig.run(0.1)
        p, y = rig.pointing()
        worst = max(worst, abs(p + 20.0), _angdiff(y, 100.0))
    assert worst < 0.3


# ------------------------------------------------------------ GIMBAL_DEVICE_ATTITUDE_STATUS
def test_status_in_the_vehicle_frame_relates_to_the_earth_frame_by_delta_yaw():
    # common.xml: q_earth = q_delta_yaw * q_vehicle; the device reports either frame, flagged
    sp = [_set(AP_EARTH, _q(-25.0, 40.0))]
    a, b = DeviceRig(lambda t: sp), DeviceRig(lambda t: sp, report_frame="vehicle")
    a.run(1.5)
    b.run(1.5)
    sa, sb = a.status(), b.status()
    assert sa.flags & IN_EARTH and not sa.flags & IN_VEHICLE
    assert sb.flags & IN_VEHICLE and not sb.flags & IN_EARTH
    assert abs(math.degrees(sb.delta_yaw) - HEADING) < 1e-3
    assert abs(math.degrees(sa.delta_yaw) - HEADING) < 1e-3

    def rot(q):
        return Rotation.from_quat([q[1], q[2], q[3], q[0]])

    q_earth = Rotation.from_euler("Z", sb.delta_yaw) * rot(sb.q)
    assert (q_earth.inv() * rot(sa.q)).magnitude() < 1e-4
    assert sa.flags & PITCH_LOCK and sa.flags & YAW_LOCK and not sa.flags & ROLL_LOCK
    # a new time stamp on every status (ArduPilot ignores a repeated one)
    st = [m for m in b.out if m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS"]
    assert all(x.time_boot_ms < y.time_boot_ms for x, y in zip(st, st[1:]))
    assert 70 <= len(st) <= 80  # 50 Hz over 1.5 s
