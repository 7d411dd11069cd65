"""Gimbal Protocol v2 (and the older mount commands) against the manager, in process.

No sockets, no sleeps, no clock: a :class:`Rig` feeds the I/O-free manager a vehicle
(yaw -60°, pitch 4°, roll 2°, at POS, home 20 m below) on a manual clock. Commands are
built by parameter *label* and messages by field name; the indices and the enum values
come from pymavlink's common.xml (``_mavlink_spec``, the oracle), the expected pointing
from scipy (``_live.elevation_azimuth_deg``) and pymap3d. Each row is one behaviour;
docs/live.md's conformance table names the test of each rule.
"""

from __future__ import annotations

import dataclasses
import math

import _mavlink_spec as S
import numpy as np
import pymap3d
import pytest
from _live import M, boresight_ned, elevation_azimuth_deg, q_ned_from_frd

from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live import GimbalManager, ManagerConfig, SimGimbalDevice

NAN = float("nan")
YAW, PITCH, ROLL = math.radians(-60.0), math.radians(4.0), math.radians(2.0)
POS = (47.3977, 8.5456, 520.0)
HOME_ALT = 500.0
GCS, OTHER, VEHICLE, DEVICE = (245, 190), (250, 190), (1, 1), (1, 154)
MANAGER = (1, 191)
GMF = S.enum("GIMBAL_MANAGER_FLAGS")
GDF = S.enum("GIMBAL_DEVICE_FLAGS")
RES = S.enum("MAV_RESULT")
ACCEPTED, DENIED, FAILED, UNSUPPORTED = (RES["MAV_RESULT_ACCEPTED"], RES["MAV_RESULT_DENIED"],
                                         RES["MAV_RESULT_FAILED"],
                                         RES["MAV_RESULT_UNSUPPORTED"])
LOCK, IN_VEHICLE, IN_EARTH = (GMF["GIMBAL_MANAGER_FLAGS_YAW_LOCK"],
                              GMF["GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME"],
                              GMF["GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME"])
NEUTRAL, RETRACT = GMF["GIMBAL_MANAGER_FLAGS_NEUTRAL"], GMF["GIMBAL_MANAGER_FLAGS_RETRACT"]
_ENC: dict = {}


def _pack(msg, sender):
    enc = _ENC.setdefault(sender, new_encoder(*sender))
    msg.pack(enc)
    return msg


def _angdiff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


class Rig:
    """The manager on a manual clock with a vehicle streaming attitude at 100 Hz and its
    position at 10 Hz; ``control``: GCS takes primary control first."""

    def __init__(self, control=True, home=True, **cfg):
        self.mgr = GimbalManager(ManagerConfig(**cfg))
        self.t = 0.0
        self.k = 0
        self.attitude = (YAW, PITCH, ROLL)
        self.position = True
        if home:
            self.send(M.MAVLink_home_position_message(int(POS[0] * 1e7), int(POS[1] * 1e7),
                                                      int(HOME_ALT * 1e3), 0, 0, 0,
                                                      [1, 0, 0, 0], 0, 0, 0), VEHICLE)
        self.run(0.1)
        if control:
            assert self.result(self.cmd("MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE", sysid_primary=-2,
                                        compid_primary=-2, sysid_secondary=-1,
                                        compid_secondary=-1)) == ACCEPTED

    def send(self, msg, sender=GCS):
        return self.mgr.handle(_pack(msg, sender), self.t)

    def run(self, seconds):
        """Advance the clock by ``seconds`` in 10 ms steps; everything the manager sent."""
        out = []
        for _ in range(max(1, round(seconds / 0.01))):
            self.t += 0.01
            self.k += 1
            if self.attitude is not None:
                q = q_ned_from_frd(*self.attitude)
                out += self.send(M.MAVLink_attitude_quaternion_message(
                    int(self.t * 1000), *q, 0.0, 0.0, 0.0, [0.0] * 4), VEHICLE)
            if self.position and self.k % 10 == 0:
                out += self.send(M.MAVLink_global_position_int_message(
                    int(self.t * 1000), int(POS[0] * 1e7), int(POS[1] * 1e7),
                    int(POS[2] * 1e3), int((POS[2] - HOME_ALT) * 1e3), 0, 0, 0, 0), VEHICLE)
            out += self.mgr.update(self.t)
        return out

    def cmd(self, name, sender=GCS, target=MANAGER, frame=None, default=0.0, **labels):
        p = S.params(name, default=default, **labels)
        cid = S.command_id(name)
        if frame is None:
            m = M.MAVLink_command_long_message(*target, cid, 0, *p)
        else:
            m = M.MAVLink_command_int_message(*target, frame, cid, 0, 0, *p[:4], int(p[4]),
                                              int(p[5]), p[6])
        return self.send(m, sender)

    @staticmethod
    def result(out):
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        return acks[0].result if acks else None

    def setpoint(self, seconds=0.05):
        sp = [m for m in self.run(seconds) if m.get_type() == "GIMBAL_DEVICE_SET_ATTITUDE"]
        assert sp, "no set-point"
        return sp[-1]

    def aim(self, seconds=0.05):
        """(elevation, azimuth) deg of the last set-point's boresight (scipy)."""
        return elevation_azimuth_deg(self.setpoint(seconds).q)


def _pitchyaw(rig, pitch, yaw, prate=NAN, yrate=NAN, flags=0, device=0, sender=GCS):
    return Rig.result(rig.cmd("MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW", sender=sender,
                              Pitch_angle=pitch, Yaw_angle=yaw, Pitch_rate=prate,
                              Yaw_rate=yrate, Gimbal_manager_flags=flags,
                              Gimbal_device_ID=device))


# ------------------------------------------------------------------ yaw frame
@pytest.mark.parametrize("flags, frame", [
    (0, "vehicle"),  # no flag: relative to the vehicle heading (legacy YAW_LOCK clear)
    (LOCK, "earth"),  # legacy YAW_LOCK: relative to North
    (IN_EARTH, "earth"),
    (IN_VEHICLE, "vehicle"),
    (IN_VEHICLE | LOCK, "vehicle"),  # the frame flag decides, not the legacy lock
    (IN_EARTH | IN_VEHICLE, DENIED),  # contradictory: refused
], ids=["none", "yaw_lock", "in_earth", "in_vehicle", "in_vehicle+lock", "both"])
def test_pitchyaw_yaw_frame_flags(flags, frame):
    rig = Rig()
    res = _pitchyaw(rig, -20.0, 30.0, flags=flags)
    if frame == DENIED:
        assert res == DENIED
        return
    assert res == ACCEPTED
    el, az = rig.aim()
    want = 30.0 if frame == "earth" else math.degrees(YAW) + 30.0
    assert abs(el + 20.0) < 0.05 and _angdiff(az, want) < 0.05


# ------------------------------------------------------------------ gimbal device id
_DEVICE_PARAM = [
    ("MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW", dict(Pitch_angle=-10, Yaw_angle=0, Pitch_rate=NAN,
                                                Yaw_rate=NAN)),
    ("MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE", dict(sysid_primary=-1, compid_primary=-1,
                                                 sysid_secondary=-1, compid_secondary=-1)),
    ("MAV_CMD_DO_SET_ROI_LOCATION", dict(Latitude=47.399, Longitude=8.544, Altitude=430.0)),
    ("MAV_CMD_DO_SET_ROI_NONE", {}),
    ("MAV_CMD_DO_SET_ROI_SYSID", dict(System_ID=2)),
]


@pytest.mark.parametrize("device, result", [(0, ACCEPTED), (154, ACCEPTED), (155, FAILED),
                                            (1, FAILED)], ids=["all", "ours", "other", "1-6"])
@pytest.mark.parametrize("name, extra", _DEVICE_PARAM, ids=[n[8:] for n, _ in _DEVICE_PARAM])
def test_commands_address_only_our_gimbal_device(name, extra, device, result):
    # 0 = all gimbals, else a device's component id; 1-6 name non-MAVLink gimbals the
    # manager would drive itself, and this one drives none
    rig = Rig()
    assert Rig.result(rig.cmd(name, Gimbal_device_ID=device, **extra)) == result


def test_a_broadcast_command_for_another_device_is_not_answered():
    rig = Rig()
    out = rig.cmd("MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW", target=(1, 0), Pitch_angle=-10,
                  Yaw_angle=0, Gimbal_device_ID=155)
    assert Rig.result(out) is None


@pytest.mark.parametrize("kind", ["SET_PITCHYAW", "SET_ATTITUDE"])
@pytest.mark.parametrize("device, moves", [(0, True), (154, True), (155, False), (3, False)])
def test_messages_address_only_our_gimbal_device(kind, device, moves):
    rig = Rig()
    _, az0 = rig.aim()
    assert "gimbal_device_id" in S.message_fields(f"GIMBAL_MANAGER_{kind}")
    if kind == "SET_PITCHYAW":
        m = M.MAVLink_gimbal_manager_set_pitchyaw_message(1, 191, LOCK, device, 0.0,
                                                          math.radians(100.0), NAN, NAN)
    else:
        m = M.MAVLink_gimbal_manager_set_attitude_message(
            1, 191, LOCK, device, q_ned_from_frd(math.radians(100.0), 0.0, 0.0), NAN, NAN, NAN)
    rig.send(m)
    _, az = rig.aim()
    assert (_angdiff(az, 100.0) < 0.05) == moves
    if not moves:
        assert _angdiff(az, az0) < 0.05


# ------------------------------------------------------------------ control
@pytest.mark.parametrize("start, sender, p, primary, secondary", [
    (None, GCS, (-2, -2, -1, -1), GCS, (0, 0)),  # -2: the sender takes control
    (None, GCS, (245, 190, 250, 190), GCS, OTHER),  # explicit ids
    (GCS, GCS, (-1, 191, -1, -1), (245, 191), (0, 0)),  # each id on its own: compid only
    (GCS, GCS, (-1, -1, -2, -1), GCS, (245, 0)),  # secondary sysid only
    (GCS, OTHER, (-3, -3, -1, -1), GCS, (0, 0)),  # -3 from someone not in control: no-op
    (GCS, GCS, (-3, -3, -1, -1), (0, 0), (0, 0)),  # -3 from the controller: released
    (GCS, OTHER, (0, 0, -1, -1), (0, 0), (0, 0)),  # 0: nobody
    (GCS, GCS, (-7, 1000, -1, -1), GCS, (0, 0)),  # out of range: unchanged (as PX4)
], ids=["take", "explicit", "compid-alone", "secondary-sysid", "release-other", "release",
        "nobody", "garbage"])
def test_configure_sentinels_per_id(start, sender, p, primary, secondary):
    rig = Rig(control=False)
    if start is not None:
        rig.cmd("MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE", sender=start, sysid_primary=start[0],
                compid_primary=start[1], sysid_secondary=-1, compid_secondary=-1)
    out = rig.cmd("MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE", sender=sender, sysid_primary=p[0],
                  compid_primary=p[1], sysid_secondary=p[2], compid_secondary=p[3])
    assert Rig.result(out) == ACCEPTED
    st = [m for m in out if m.get_type() == "GIMBAL_MANAGER_STATUS"][-1]  # sent at once
    assert (st.primary_control_sysid, st.primary_control_compid) == primary
    assert (st.secondary_control_sysid, st.secondary_control_compid) == secondary


@pytest.mark.parametrize("who, result", [(GCS, ACCEPTED), (OTHER, ACCEPTED), ((251, 190), DENIED),
                                         ((245, 191), DENIED)],
                         ids=["primary", "secondary", "stranger", "same-sysid"])
def test_primary_and_secondary_may_point_others_are_denied(who, result):
    rig = Rig(control=False)
    rig.cmd("MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE", sysid_primary=245, compid_primary=190,
            sysid_secondary=250, compid_secondary=190)
    assert _pitchyaw(rig, -10.0, 20.0, flags=LOCK, sender=who) == result


def test_nobody_in_control_denies_pitch_yaw_as_px4_does():
    rig = Rig(control=False)
    assert _pitchyaw(rig, -10.0, 20.0) == DENIED
    rig.send(M.MAVLink_gimbal_manager_set_pitchyaw_message(1, 191, LOCK, 0, -0.1, 0.3, NAN, NAN))
    assert rig.mgr.denied == 2


def test_roi_commands_are_taken_from_anyone_as_px4_and_ardupilot_do():
    rig = Rig()  # GCS is primary; a mission ROI from the autopilot still works
    out = rig.cmd("MAV_CMD_DO_SET_ROI_LOCATION", sender=VEHICLE, Latitude=47.399,
                  Longitude=8.544, Altitude=430.0)
    assert Rig.result(out) == ACCEPTED and rig.mgr.control.kind == "location"


# ------------------------------------------------------------------ pitch / yaw
def test_neutral_and_retract_take_precedence_over_angles():
    rig = Rig()
    assert _pitchyaw(rig, NAN, NAN, flags=NEUTRAL) == ACCEPTED  # NaN angles: still neutral
    sp = rig.setpoint()
    assert sp.flags & GDF["GIMBAL_DEVICE_FLAGS_NEUTRAL"] and list(sp.q) == [1, 0, 0, 0]
    assert _pitchyaw(rig, -30.0, 30.0, flags=RETRACT | NEUTRAL) == ACCEPTED
    assert rig.setpoint().flags & GDF["GIMBAL_DEVICE_FLAGS_RETRACT"]
    st = [m for m in rig.run(0.3) if m.get_type() == "GIMBAL_MANAGER_STATUS"][-1]
    assert st.flags & RETRACT


def test_pitchyaw_without_angles_or_rates_fails():
    assert _pitchyaw(Rig(), NAN, NAN) == FAILED


def test_a_rate_turns_and_stops_when_not_refreshed():
    # common.xml: "an angular rate only will result in continuous turning"; PX4 stops a
    # rate set-point that is not refreshed within 2 s
    rig = Rig()
    assert _pitchyaw(rig, NAN, NAN, 0.0, 20.0, flags=LOCK) == ACCEPTED
    _, a0 = rig.aim(0.01)
    _, a1 = rig.aim(1.0)
    assert (a1 - a0) % 360 == pytest.approx(20.0, abs=0.5)
    _, a2 = rig.aim(3.0)  # 2 s after the command it stopped
    _, a3 = rig.aim(1.0)
    assert (a2 - a0) % 360 == pytest.approx(40.0, abs=0.5) and _angdiff(a3, a2) < 1e-6


def test_an_angle_with_a_rate_is_reached_at_that_rate():
    # common.xml: "an angle as well as a desired angular rate can be used to get to this
    # angle at a certain angular rate"
    assert "at a certain angular rate" in S._command(
        "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW").findtext("description")
    rig = Rig()
    a0 = math.degrees(YAW)  # neutral: the nose (its q is in the vehicle frame)
    assert _pitchyaw(rig, 0.0, 90.0, NAN, 30.0, flags=LOCK) == ACCEPTED
    _, a1 = rig.aim(1.0)
    assert _angdiff(a1, a0 + 30.0) < 0.5
    _, a2 = rig.aim(5.0)
    assert _angdiff(a2, 90.0) < 0.05


def test_command_long_command_int_and_set_pitchyaw_are_one_path():
    # the same request by each path gives the same set-point (angles, mixed, neutral)
    requests = [(-25.0, 40.0, NAN, NAN, LOCK), (-25.0, NAN, NAN, 10.0, 0),
                (NAN, NAN, NAN, NAN, NEUTRAL)]
    for pitch, yaw, pr, yr, flags in requests:
        qs = []
        for path in ("long", "int", "message"):
            rig = Rig()
            if path == "message":
                rig.send(M.MAVLink_gimbal_manager_set_pitchyaw_message(
                    1, 191, flags, 0, math.radians(pitch), math.radians(yaw),
                    math.radians(pr), math.radians(yr)))
            else:
                out = rig.cmd("MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW",
                              frame=None if path == "long" else M.MAV_FRAME_GLOBAL,
                              Pitch_angle=pitch, Yaw_angle=yaw, Pitch_rate=pr, Yaw_rate=yr,
                              Gimbal_manager_flags=flags, Gimbal_device_ID=0)
                assert Rig.result(out) == ACCEPTED
            qs.append(np.array(rig.setpoint(0.5).q))
        assert np.abs(qs[0] - qs[1]).max() < 1e-6 and np.abs(qs[0] - qs[2]).max() < 1e-6


def test_set_attitude_quaternion_points_the_boresight():
    rig = Rig()
    rig.send(M.MAVLink_gimbal_manager_set_attitude_message(
        1, 191, LOCK, 0, q_ned_from_frd(math.radians(45), math.radians(-5), 0.0), NAN, NAN, NAN))
    el, az = rig.aim()
    assert abs(el + 5) < 0.05 and _angdiff(az, 45) < 0.05


def test_set_attitude_rates_alone_turn():
    rig = Rig()
    rig.send(M.MAVLink_gimbal_manager_set_attitude_message(1, 191, LOCK, 0, [NAN] * 4, NAN,
                                                           0.0, math.radians(20)))
    _, a0 = rig.aim(0.01)
    _, a1 = rig.aim(1.0)
    assert (a1 - a0) % 360 == pytest.approx(20.0, abs=0.5)


def test_set_attitude_honours_rates_with_a_quaternion():
    rig = Rig()
    a0 = math.degrees(YAW)  # neutral: the nose
    rig.send(M.MAVLink_gimbal_manager_set_attitude_message(
        1, 191, LOCK, 0, q_ned_from_frd(math.radians(90), 0.0, 0.0), NAN, 0.0,
        math.radians(30)))
    _, a1 = rig.aim(1.0)
    assert _angdiff(a1, a0 + 30) < 0.5  # on its way at 30 deg/s, not there at once
    _, a2 = rig.aim(5.0)
    assert _angdiff(a2, 90) < 0.05


def test_a_stream_of_set_attitude_rates_keeps_turning():
    # MAVProxy's "gimbal rate" streams GIMBAL_MANAGER_SET_ATTITUDE at 1 Hz: each refresh
    # keeps the turn going past the 2 s timeout
    rig = Rig()
    a0 = math.degrees(YAW)  # neutral: the nose
    for _ in range(4):
        rig.send(M.MAVLink_gimbal_manager_set_attitude_message(1, 191, LOCK, 0, [NAN] * 4,
                                                               NAN, 0.0, math.radians(10)))
        _, a1 = rig.aim(1.0)
    assert (a1 - a0) % 360 == pytest.approx(40.0, abs=1.0)


# ------------------------------------------------------------------ locations
def _direction_error_deg(q, target):
    n, e, d = pymap3d.geodetic2ned(*target, *POS)
    want = np.array([n, e, d]) / math.sqrt(n * n + e * e + d * d)
    got = boresight_ned(q)
    return math.degrees(math.atan2(np.linalg.norm(np.cross(got, want)), got @ want))


TGT = (47.3990, 8.5440, 430.0)


@pytest.mark.parametrize("frame, alt, result", [
    (None, TGT[2], ACCEPTED),  # COMMAND_LONG: degrees, MSL
    (M.MAV_FRAME_GLOBAL_INT, TGT[2], ACCEPTED),
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, TGT[2] - HOME_ALT, ACCEPTED),
    (M.MAV_FRAME_GLOBAL_TERRAIN_ALT, 10.0, FAILED),
], ids=["long-msl", "int-msl", "int-rel-home", "terrain"])
def test_roi_location_frames(frame, alt, result):
    rig = Rig()
    lat, lon = (TGT[0], TGT[1]) if frame is None else (TGT[0] * 1e7, TGT[1] * 1e7)
    out = rig.cmd("MAV_CMD_DO_SET_ROI_LOCATION", frame=frame, Latitude=lat, Longitude=lon,
                  Altitude=alt)
    assert Rig.result(out) == result
    if result == ACCEPTED:
        assert _direction_error_deg(rig.setpoint().q, TGT) < 0.05


def test_roi_relative_without_home_fails_and_asks_for_home():
    rig = Rig(home=False)
    out = rig.cmd("MAV_CMD_DO_SET_ROI_LOCATION", frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                  Latitude=TGT[0] * 1e7, Longitude=TGT[1] * 1e7, Altitude=10.0)
    assert Rig.result(out) == FAILED
    req = [m for m in out if m.get_type() == "COMMAND_LONG"]
    assert req and req[0].param1 == 242 and (req[0].target_system, req[0].target_component) == \
        VEHICLE


def test_roi_none_is_neutral():
    rig = Rig()
    _pitchyaw(rig, -30.0, 0.0, flags=LOCK)
    assert Rig.result(rig.cmd("MAV_CMD_DO_SET_ROI_NONE")) == ACCEPTED
    assert rig.setpoint().flags & GDF["GIMBAL_DEVICE_FLAGS_NEUTRAL"]


@pytest.mark.parametrize("sysid, device, result", [(2, 0, ACCEPTED), (7, 0, ACCEPTED),
                                                   (2, 155, FAILED), (300, 0, FAILED)],
                         ids=["known", "unknown-yet", "other-device", "bad-sysid"])
def test_roi_sysid_param1_is_the_system_param2_the_device(sysid, device, result):
    assert S.param_index("MAV_CMD_DO_SET_ROI_SYSID", "System ID") == 1
    rig = Rig()
    other = (47.3960, 8.5480, 480.0)
    rig.send(M.MAVLink_global_position_int_message(0, int(other[0] * 1e7), int(other[1] * 1e7),
                                                   int(other[2] * 1e3), 0, 0, 0, 0, 0), (2, 1))
    out = rig.cmd("MAV_CMD_DO_SET_ROI_SYSID", System_ID=sysid, Gimbal_device_ID=device)
    assert Rig.result(out) == result
    if sysid == 2 and result == ACCEPTED:
        assert _direction_error_deg(rig.setpoint().q, other) < 0.05


def test_roi_sysid_extrapolates_the_other_system_with_its_velocity():
    # GLOBAL_POSITION_INT vx, vy, vz (cm/s, NED): the set-point leads the last report
    rig = Rig()
    other, v_ned = (47.3960, 8.5480, 480.0), (3.0, -4.0, 1.0)
    t_fix = rig.t
    rig.send(M.MAVLink_global_position_int_message(
        0, int(other[0] * 1e7), int(other[1] * 1e7), int(other[2] * 1e3), 0,
        *(int(v * 100) for v in v_ned), 0), (2, 1))
    assert Rig.result(rig.cmd("MAV_CMD_DO_SET_ROI_SYSID", System_ID=2)) == ACCEPTED
    q = rig.setpoint(0.5).q
    dt = rig.t - t_fix
    moved = pymap3d.ned2geodetic(*(v * dt for v in v_ned), *other)
    assert _direction_error_deg(q, moved) < 0.05 < _direction_error_deg(q, other)


@pytest.mark.parametrize("mode, result, kind", [
    ("MAV_ROI_LOCATION", ACCEPTED, "location"),
    ("MAV_ROI_NONE", ACCEPTED, "neutral"),
    ("MAV_ROI_WPNEXT", UNSUPPORTED, None),
    ("MAV_ROI_TARGET", UNSUPPORTED, None),
])
def test_do_set_roi_201(mode, result, kind):
    rig = Rig()
    out = rig.cmd("MAV_CMD_DO_SET_ROI", frame=M.MAV_FRAME_GLOBAL_INT, ROI_Mode=S.enum(
        "MAV_ROI")[mode], x=TGT[0] * 1e7, y=TGT[1] * 1e7, z=TGT[2])
    assert Rig.result(out) == result
    if kind:
        assert rig.mgr.control.kind == kind
    if kind == "location":
        assert _direction_error_deg(rig.setpoint().q, TGT) < 0.05


# ------------------------------------------------------------------ older mount commands
MMM = S.enum("MAV_MOUNT_MODE")


@pytest.mark.parametrize("mode, result, check", [
    ("MAV_MOUNT_MODE_RETRACT", ACCEPTED, "retract"),
    ("MAV_MOUNT_MODE_NEUTRAL", ACCEPTED, "neutral"),
    ("MAV_MOUNT_MODE_MAVLINK_TARGETING", ACCEPTED, "angles"),
    ("MAV_MOUNT_MODE_GPS_POINT", ACCEPTED, "gps"),
    ("MAV_MOUNT_MODE_HOME_LOCATION", ACCEPTED, "home"),
    ("MAV_MOUNT_MODE_RC_TARGETING", UNSUPPORTED, None),
])
def test_do_mount_control_205(mode, result, check):
    # ArduPilot and PX4: pitch param1 (from the horizon), yaw param3 relative to the
    # vehicle; GPS point at param5/param6 (deg * 1e7, common.xml), altitude param4 above home
    rig = Rig(control=False)  # not arbitrated (as PX4's and ArduPilot's mount input)
    out = rig.cmd("MAV_CMD_DO_MOUNT_CONTROL", pitch=-20.0, roll=5.0, yaw=30.0,
                  WIP__alt=TGT[2] - HOME_ALT, WIP__latitude=TGT[0] * 1e7,
                  WIP__longitude=TGT[1] * 1e7, Mode=MMM[mode])
    assert Rig.result(out) == result
    if check == "angles":
        el, az = rig.aim()
        assert abs(el + 20) < 0.05 and _angdiff(az, math.degrees(YAW) + 30) < 0.05
    elif check == "gps":
        assert _direction_error_deg(rig.setpoint().q, TGT) < 0.05
    elif check == "home":
        assert _direction_error_deg(rig.setpoint().q, (POS[0], POS[1], HOME_ALT)) < 0.05
    elif check in ("neutral", "retract"):
        assert rig.setpoint().flags & GDF[f"GIMBAL_DEVICE_FLAGS_{check.upper()}"]


def test_do_mount_configure_204_switches_between_remembered_targets():
    rig = Rig()
    _pitchyaw(rig, -15.0, 10.0, flags=LOCK)
    assert Rig.result(rig.cmd("MAV_CMD_DO_MOUNT_CONFIGURE",
                              Mode=MMM["MAV_MOUNT_MODE_GPS_POINT"])) == FAILED  # no ROI yet
    rig.cmd("MAV_CMD_DO_SET_ROI_LOCATION", Latitude=TGT[0], Longitude=TGT[1], Altitude=TGT[2])
    for mode, check in (("MAV_MOUNT_MODE_NEUTRAL", "neutral"),
                        ("MAV_MOUNT_MODE_MAVLINK_TARGETING", (-15.0, 10.0)),
                        ("MAV_MOUNT_MODE_GPS_POINT", TGT),
                        ("MAV_MOUNT_MODE_RETRACT", "retract")):
        assert Rig.result(rig.cmd("MAV_CMD_DO_MOUNT_CONFIGURE", Mode=MMM[mode])) == ACCEPTED
        sp = rig.setpoint()
        if isinstance(check, str):
            assert sp.flags & GDF[f"GIMBAL_DEVICE_FLAGS_{check.upper()}"]
        elif len(check) == 2:
            el, az = elevation_azimuth_deg(sp.q)
            assert abs(el - check[0]) < 0.05 and _angdiff(az, check[1]) < 0.05
        else:
            assert _direction_error_deg(sp.q, check) < 0.05
    out = rig.cmd("MAV_CMD_DO_MOUNT_CONFIGURE", Mode=MMM["MAV_MOUNT_MODE_RC_TARGETING"])
    assert Rig.result(out) == UNSUPPORTED


# ------------------------------------------------------------------ requests and streams
def _device_heard(rig):
    rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GIMBAL, M.MAV_AUTOPILOT_INVALID, 0, 0, 4,
                                         3), DEVICE)


@pytest.mark.parametrize("msgid, result, reply", [
    (280, ACCEPTED, "GIMBAL_MANAGER_INFORMATION"),
    (281, ACCEPTED, "GIMBAL_MANAGER_STATUS"),
    (158, ACCEPTED, "MOUNT_STATUS"),
    (283, ACCEPTED, "COMMAND_LONG"),  # the device's: passed on to it
    (285, ACCEPTED, "COMMAND_LONG"),
    (147, UNSUPPORTED, None),
])
def test_request_message(msgid, result, reply):
    rig = Rig()
    _device_heard(rig)
    out = rig.cmd("MAV_CMD_REQUEST_MESSAGE", Message_ID=msgid)
    assert Rig.result(out) == result
    if reply == "COMMAND_LONG":
        fwd = [m for m in out if m.get_type() == "COMMAND_LONG"][0]
        assert (fwd.target_system, fwd.target_component) == DEVICE and fwd.param1 == msgid
    elif reply:
        assert [m.get_type() for m in out][1:] == [reply]


def test_request_for_the_device_without_a_device_fails():
    rig = Rig()
    assert Rig.result(rig.cmd("MAV_CMD_REQUEST_MESSAGE", Message_ID=283)) == FAILED


@pytest.mark.parametrize("msgid, us, expect", [
    (281, 1_000_000, 1.0),  # GIMBAL_MANAGER_STATUS at 1 Hz
    (281, -1, 0.0),  # disabled
    (281, 0, 5.0),  # default rate
    (158, 100_000, 10.0),  # MOUNT_STATUS at 10 Hz
    (280, 500_000, 2.0),  # GIMBAL_MANAGER_INFORMATION streamed at 2 Hz
    (286, 100_000, 10.0),  # the manager's own AUTOPILOT_STATE_FOR_GIMBAL_DEVICE
], ids=["status-1hz", "status-off", "status-default", "mount-10hz", "info-2hz", "aps-10hz"])
def test_set_message_interval(msgid, us, expect):
    rig = Rig()
    assert Rig.result(rig.cmd("MAV_CMD_SET_MESSAGE_INTERVAL", Message_ID=msgid,
                              Interval=us)) == ACCEPTED
    name = {281: "GIMBAL_MANAGER_STATUS", 158: "MOUNT_STATUS", 280: "GIMBAL_MANAGER_INFORMATION",
            286: "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE"}[msgid]
    n = sum(m.get_type() == name for m in rig.run(4.0))
    assert abs(n - expect * 4) <= 1


@pytest.mark.parametrize("msgid, result", [(285, ACCEPTED), (12345, UNSUPPORTED)])
def test_set_message_interval_for_the_device_is_passed_on(msgid, result):
    rig = Rig()
    _device_heard(rig)
    out = rig.cmd("MAV_CMD_SET_MESSAGE_INTERVAL", Message_ID=msgid, Interval=10_000)
    assert Rig.result(out) == result
    fwd = [m for m in out if m.get_type() == "COMMAND_LONG"]
    assert bool(fwd) == (result == ACCEPTED)


def test_unknown_commands_unsupported_broadcast_ones_unanswered():
    rig = Rig()
    assert Rig.result(rig.send(M.MAVLink_command_long_message(1, 191, 31337, 0, *[0] * 7))) \
        == UNSUPPORTED
    assert Rig.result(rig.send(M.MAVLink_command_long_message(1, 0, 31337, 0, *[0] * 7))) \
        is None


# ------------------------------------------------------------------ what the manager sends
def test_status_flags_are_manager_flags_only_even_on_attitude_loss():
    defined = S.all_bits("GIMBAL_MANAGER_FLAGS")
    rig = Rig(on_attitude_loss="neutral")
    _pitchyaw(rig, -10.0, 0.0, flags=LOCK)
    rig.run(0.2)
    rig.attitude = None
    out = rig.run(1.0)
    sts = [m for m in out if m.get_type() == "GIMBAL_MANAGER_STATUS"]
    assert rig.mgr.attitude_lost and sts
    assert all(m.flags & ~defined == 0 for m in sts)
    assert sts[-1].flags & NEUTRAL
    assert not sts[-1].flags & GMF["GIMBAL_MANAGER_FLAGS_ROLL_LOCK"]  # two axes: no roll
    assert any(m.get_type() == "STATUSTEXT" and "no vehicle attitude" in m.text for m in out)


def test_capability_flags_come_from_the_device():
    rig = Rig()
    caps = S.enum("GIMBAL_DEVICE_CAP_FLAGS")
    dev_caps = caps["GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS"] | \
        caps["GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_AXIS"] | caps["GIMBAL_DEVICE_CAP_FLAGS_HAS_ROLL_LOCK"]
    rig.send(M.MAVLink_gimbal_device_information_message(0, b"v", b"m", b"", 1, 1, 0, dev_caps,
                                                         0, 0, 0, -1.2, 0.4, -3, 3, 0), DEVICE)
    info = [m for m in rig.cmd("MAV_CMD_REQUEST_MESSAGE", Message_ID=280)
            if m.get_type() == "GIMBAL_MANAGER_INFORMATION"][0]
    mcaps = S.enum("GIMBAL_MANAGER_CAP_FLAGS")
    assert info.cap_flags == dev_caps | mcaps["GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL"]
    assert info.cap_flags & ~S.all_bits("GIMBAL_MANAGER_CAP_FLAGS") == 0
    assert (info.pitch_min, info.pitch_max) == pytest.approx((-1.2, 0.4))


@pytest.mark.parametrize("sender, taken", [(DEVICE, True), ((1, 155), False), ((2, 154), False)],
                         ids=["device", "other-component", "other-system"])
def test_device_messages_are_taken_by_system_and_component(sender, taken):
    rig = Rig()
    rig.send(M.MAVLink_gimbal_device_information_message(0, b"v", b"m", b"", 1, 1, 0, 0, 0, 0, 0,
                                                         -0.5, 0.5, -3, 3, 0), sender)
    rig.send(M.MAVLink_gimbal_device_attitude_status_message(0, 0, 0, 0, [1, 0, 0, 0], NAN, NAN,
                                                             NAN, 0, NAN, NAN, 0), sender)
    assert (rig.mgr.pitch_limits == (-0.5, 0.5)) == taken
    assert (rig.mgr.device_status is not None) == taken


def _aps(out):
    return [m for m in out if m.get_type() == "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE"]


def test_autopilot_state_fields_mean_what_common_xml_says():
    rig = Rig(filter="paper")
    rig.position = False
    rig.run(1.5)  # the last position is stale now
    m = _aps(rig.run(0.2))[-1]
    assert "NAN if unknown" in S.field_doc("AUTOPILOT_STATE_FOR_GIMBAL_DEVICE", "vx")
    assert all(math.isnan(v) for v in (m.vx, m.vy, m.vz))
    assert "NaN to be ignored" in S.field_doc("AUTOPILOT_STATE_FOR_GIMBAL_DEVICE",
                                              "feed_forward_angular_velocity_z")
    assert math.isnan(m.feed_forward_angular_velocity_z)  # the autopilot's intent: unknown
    assert "0.00001" in S.field_doc("AUTOPILOT_STATE_FOR_GIMBAL_DEVICE", "angular_velocity_z")
    assert m.angular_velocity_z == pytest.approx(1e-5)  # a measured zero
    est = S.enum("ESTIMATOR_STATUS_FLAGS")
    assert m.estimator_status & est["ESTIMATOR_ATTITUDE"]
    assert not m.estimator_status & est["ESTIMATOR_VELOCITY_HORIZ"]
    # the autopilot's attitude as it sent it (not the filtered one)
    want = q_ned_from_frd(YAW, PITCH, ROLL)
    assert abs(abs(np.dot(m.q, want)) - 1) < 1e-6
    assert (m.target_system, m.target_component) == DEVICE
    rig.position = True
    m = _aps(rig.run(0.5))[-1]
    assert m.vx == 0.0 and m.estimator_status & est["ESTIMATOR_VELOCITY_HORIZ"]


def test_no_autopilot_state_while_the_autopilot_sends_its_own():
    rig = Rig()
    assert _aps(rig.run(0.5))
    rig.send(M.MAVLink_autopilot_state_for_gimbal_device_message(
        1, 154, 0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0.1, 0, 0, 0.0), VEHICLE)
    assert not _aps(rig.run(0.5))
    assert _aps(rig.run(1.5))  # it stopped: ours again


def test_mount_status_reports_the_device_angles_relative_to_the_vehicle():
    rig = Rig()
    q = q_ned_from_frd(YAW + math.radians(25), math.radians(-30), 0.0)  # earth frame
    rig.send(M.MAVLink_gimbal_device_attitude_status_message(
        0, 0, 0, GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME"], q, NAN, NAN, NAN, 0, NAN, NAN, 0),
        DEVICE)
    _pitchyaw(rig, -30.0, 25.0)
    ms = [m for m in rig.cmd("MAV_CMD_REQUEST_MESSAGE", Message_ID=158)
          if m.get_type() == "MOUNT_STATUS"][0]
    assert ms.pointing_a == pytest.approx(-3000, abs=2)  # pitch, cdeg
    assert ms.pointing_c == pytest.approx(2500, abs=2)  # yaw relative to the vehicle, cdeg
    assert ms.mount_mode == MMM["MAV_MOUNT_MODE_MAVLINK_TARGETING"]


@pytest.mark.parametrize("rate", [50.0, 100.0])
def test_setpoints_at_the_configured_rate_and_streams_at_theirs(rate):
    rig = Rig(rate=rate)
    out = rig.run(4.0)
    n = {k: sum(m.get_type() == k for m in out) for k in (
        "GIMBAL_DEVICE_SET_ATTITUDE", "HEARTBEAT", "GIMBAL_MANAGER_STATUS", "MOUNT_STATUS",
        "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE")}
    assert abs(n["GIMBAL_DEVICE_SET_ATTITUDE"] - 4 * rate) <= 2
    assert abs(n["HEARTBEAT"] - 4) <= 1 and abs(n["GIMBAL_MANAGER_STATUS"] - 20) <= 1
    assert abs(n["MOUNT_STATUS"] - 4) <= 1 and abs(n["AUTOPILOT_STATE_FOR_GIMBAL_DEVICE"] - 80) <= 1


def test_a_zero_quaternion_from_the_device_reports_nothing():
    # ArduPilot sends GIMBAL_DEVICE_ATTITUDE_STATUS with q = 0 before any gimbal exists
    rig = Rig()
    rig.send(M.MAVLink_gimbal_device_attitude_status_message(
        0, 0, 0, 0, [0, 0, 0, 0], NAN, NAN, NAN, 0, NAN, NAN, 0), DEVICE)
    assert math.isnan(rig.mgr.pointing_error())
    ms = [m for m in rig.cmd("MAV_CMD_REQUEST_MESSAGE", Message_ID=158)
          if m.get_type() == "MOUNT_STATUS"][0]
    assert (ms.pointing_a, ms.pointing_b, ms.pointing_c) == (0, 0, 0)


def test_setpoints_are_earth_frame_flags_per_spec():
    rig = Rig()
    _pitchyaw(rig, -10.0, 0.0, flags=LOCK)
    sp = rig.setpoint()
    assert sp.flags & GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME"]
    assert not sp.flags & GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME"]
    assert (sp.target_system, sp.target_component) == DEVICE


# ------------------------------------------------------------------ the simulated device
def _device_status(dev, t):
    return [m for m in dev.update(t) if m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS"]


@pytest.mark.parametrize("flags, want_az", [
    (GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME"], 30.0),
    (GDF["GIMBAL_DEVICE_FLAGS_YAW_LOCK"], 30.0),  # ArduPilot's flags 28
    (GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME"], -30.0),  # relative to the heading -60
    (0, -30.0),
    (GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME"]
     | GDF["GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME"], None),  # contradictory: ignored
], ids=["in_earth", "yaw_lock", "in_vehicle", "none", "both"])
def test_sim_device_reads_the_yaw_frame_as_the_manager(flags, want_az):
    dev = SimGimbalDevice()
    q = q_ned_from_frd(math.radians(30.0), math.radians(-10.0), 0.0)
    last = None
    for k in range(1500):
        t = k * 1e-3
        if k % 10 == 0:
            dev.handle(_pack(M.MAVLink_attitude_quaternion_message(
                k, *q_ned_from_frd(YAW, PITCH, ROLL), 0, 0, 0, [0] * 4), VEHICLE), t)
            dev.handle(_pack(M.MAVLink_gimbal_device_set_attitude_message(1, 154, flags, q, NAN,
                                                                          NAN, NAN), MANAGER), t)
        for m in _device_status(dev, t):
            last = m
    roll_lock = GDF["GIMBAL_DEVICE_FLAGS_ROLL_LOCK"]
    assert not last.flags & roll_lock  # two joints: roll is not held
    el, az = elevation_azimuth_deg(last.q)
    if want_az is None:
        assert dev.q_target is None
    else:
        assert abs(el + 10.0) < 0.3 and _angdiff(az, want_az) < 0.3


def test_sim_device_status_rate_follows_set_message_interval():
    dev = SimGimbalDevice()
    dev.handle(_pack(M.MAVLink_attitude_quaternion_message(0, 1, 0, 0, 0, 0, 0, 0, [0] * 4),
                     VEHICLE), 0.0)
    out = dev.handle(_pack(M.MAVLink_command_long_message(
        1, 154, S.command_id("MAV_CMD_SET_MESSAGE_INTERVAL"), 0,
        *S.params("MAV_CMD_SET_MESSAGE_INTERVAL", Message_ID=285, Interval=100_000)),
        MANAGER), 0.0)
    assert out[0].result == ACCEPTED
    n = sum(len(_device_status(dev, k * 0.01)) for k in range(1, 201))
    assert abs(n - 20) <= 1  # 10 Hz over 2 s


# ------------------------------------------------------------------ snapshot
@pytest.mark.parametrize("filter", ["none", "cv"])
def test_a_restored_snapshot_continues_exactly(filter):
    # the manager keeps no I/O: its state is a snapshot; a new manager restored from it
    # answers the same inputs with the same outputs
    rig = Rig(filter=filter)
    _pitchyaw(rig, NAN, NAN, 0.0, 15.0, flags=LOCK)  # turning: time-dependent
    rig.run(0.5)
    snap = rig.mgr.state
    other = Rig(control=False, filter=filter)
    other.mgr.restore(snap)
    other.t, other.k = rig.t, rig.k
    a, b = rig.run(1.0), other.run(1.0)
    qa = [m.q for m in a if m.get_type() == "GIMBAL_DEVICE_SET_ATTITUDE"]
    qb = [m.q for m in b if m.get_type() == "GIMBAL_DEVICE_SET_ATTITUDE"]
    assert len(qa) == len(qb) > 40 and np.array_equal(qa, qb)
    assert [m.get_type() for m in a] == [m.get_type() for m in b]


@pytest.mark.parametrize("msgid, with_attitude, result", [
    (283, False, ACCEPTED), (285, True, ACCEPTED), (285, False, FAILED), (147, True, UNSUPPORTED)])
def test_sim_device_answers_requests_for_its_messages(msgid, with_attitude, result):
    dev = SimGimbalDevice()
    if with_attitude:
        dev.handle(_pack(M.MAVLink_attitude_quaternion_message(0, 1, 0, 0, 0, 0, 0, 0, [0] * 4),
                         VEHICLE), 0.0)
    out = dev.handle(_pack(M.MAVLink_command_long_message(
        1, 154, S.command_id("MAV_CMD_REQUEST_MESSAGE"), 0,
        *S.params("MAV_CMD_REQUEST_MESSAGE", Message_ID=msgid)), MANAGER), 0.0)
    assert out[0].result == result
    want = {283: "GIMBAL_DEVICE_INFORMATION", 285: "GIMBAL_DEVICE_ATTITUDE_STATUS"}
    assert [m.get_type() for m in out[1:]] == ([want[msgid]] if result == ACCEPTED else [])


def test_the_manager_is_params_plus_state_groups_read_only_from_outside():
    # frozen params, the vehicle attitude and six state groups; what callers read is a view
    # (the service changes the manager through methods: set_autopilot, take_output_trigger)
    mgr = GimbalManager()
    assert set(vars(mgr)) == {"params", "vehicle", "nav", "dev", "ctl", "sp", "streams",
                              "count"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        mgr.params.period = 1.0
    for name in ("autopilot", "control", "home", "attitude_lost", "errors", "last_joint"):
        with pytest.raises(AttributeError):
            setattr(mgr, name, None)
    mgr.set_autopilot((7, 1))
    assert mgr.autopilot == (7, 1) and mgr.state.nav.autopilot == (7, 1)
    assert mgr.take_output_trigger() is None
