"""The mission protocol and mission ROI items against :class:`MissionFollower`, in process.

No sockets, no clock: the manager of ``test_gimbal_manager_protocol.Rig`` (a vehicle at
POS, home 20 m below) on its manual clock, and the autopilot's side of the mission
protocol played by this test. Commands, parameter places and enum values come from
pymavlink's common.xml (``_mavlink_spec``); the expected lines of sight from pymap3d.
"""

from __future__ import annotations

import math

import _mavlink_spec as S
import numpy as np
import pymap3d
import pytest
from _live import M, boresight_ned, elevation_azimuth_deg
from test_gimbal_manager_protocol import (
    GCS,
    HOME_ALT,
    MANAGER,
    POS,
    VEHICLE,
    YAW,
    Rig,
    _angdiff,
    _pack,
)

from steadyaim.live.mission import RETRIES, RETRY_AFTER, TIMEOUT, UPLOAD_WAIT, MissionFollower

REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION = S.enum("MAV_MISSION_TYPE")["MAV_MISSION_TYPE_MISSION"]
FENCE = S.enum("MAV_MISSION_TYPE")["MAV_MISSION_TYPE_FENCE"]
ACCEPTED_M = S.enum("MAV_MISSION_RESULT")["MAV_MISSION_ACCEPTED"]
ACTIVE = S.enum("MISSION_STATE")["MISSION_STATE_ACTIVE"]
RES = S.enum("MAV_RESULT")
A = (47.3990, 8.5440, 430.0)  # ROI, MSL
B = (47.3985, 8.5470, 530.0)  # waypoints, MSL
C = (47.3965, 8.5462, 525.0)


def _item(seq, name, frame=REL, **labels):
    """A MISSION_ITEM_INT (autopilot -> manager) of command ``name``, params by label;
    a ``loc`` (lat, lon, alt MSL) goes to x, y, z relative to home."""
    loc = labels.pop("loc", None)
    p = S.params(name, **labels)
    x, y = int(p[4]), int(p[5])  # params 5 and 6 are int32 in MISSION_ITEM_INT
    if loc is not None:
        x, y, p[6] = int(round(loc[0] * 1e7)), int(round(loc[1] * 1e7)), loc[2] - HOME_ALT
    return (seq, frame, S.command_id(name), *p[:4], x, y, p[6])


HOME = (0, M.MAV_FRAME_GLOBAL, S.command_id("MAV_CMD_NAV_WAYPOINT"), 0, 0, 0, 0,
        int(POS[0] * 1e7), int(POS[1] * 1e7), HOME_ALT)


def _mission(*rows):
    return [HOME] + [r if isinstance(r, tuple) else r(i + 1) for i, r in enumerate(rows)]


def takeoff(seq):
    return _item(seq, "MAV_CMD_NAV_TAKEOFF", Altitude=20.0)


def wp(loc):
    return lambda seq: _item(seq, "MAV_CMD_NAV_WAYPOINT", loc=loc)


def roi(loc):
    return lambda seq: _item(seq, "MAV_CMD_DO_SET_ROI_LOCATION", loc=loc)


def roi_none(seq):
    return _item(seq, "MAV_CMD_DO_SET_ROI_NONE", frame=M.MAV_FRAME_MISSION)


class Autopilot:
    """The autopilot's end of the mission protocol for a :class:`MissionFollower`."""

    def __init__(self, rig, **kw):
        self.rig = rig
        self.f = MissionFollower(rig.mgr, **kw)

    def send(self, msg, sender=VEHICLE):
        return self.f.handle(_pack(msg, sender), self.rig.t)

    def tick(self, dt=0.0):
        self.rig.t += dt
        return self.f.update(self.rig.t)

    def serve(self, items, out=None):
        """Answer the follower's requests with ``items`` until it ACKs; the requests."""
        out = self.tick() if out is None else out
        seen = []
        for _ in range(3 * len(items) + 5):  # bounded
            reqs = [m for m in out if m.get_type().startswith("MISSION_")]
            if not reqs:
                break
            m = reqs[0]
            seen.append(m)
            t = m.get_type()
            if t == "MISSION_REQUEST_LIST":
                out = self.send(M.MAVLink_mission_count_message(*MANAGER, len(items), MISSION))
            elif t == "MISSION_REQUEST_INT":
                out = self.send(M.MAVLink_mission_item_int_message(
                    *MANAGER, items[m.seq][0], items[m.seq][1], items[m.seq][2], 0, 1,
                    *items[m.seq][3:], MISSION))
            else:
                break
        return seen

    def current(self, seq, total, state=ACTIVE):
        return self.send(M.MAVLink_mission_current_message(seq, total, state, 0))


def _los_error_deg(q, target, pitch_off=0.0, yaw_off=0.0):
    """Angle between the set-point's boresight and the line of sight to ``target`` (its
    elevation and azimuth offset by the given degrees)."""
    e, n, u = pymap3d.geodetic2enu(*target, *POS)
    el = math.atan2(u, math.hypot(e, n)) + math.radians(pitch_off)
    az = math.atan2(e, n) + math.radians(yaw_off)
    want = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])
    got = boresight_ned(q)
    return math.degrees(math.atan2(np.linalg.norm(np.cross(got, want)), got @ want))


# ------------------------------------------------------------------ download
def test_download_requests_count_then_each_item_in_order_then_acks():
    items = _mission(takeoff, roi(A), wp(B), wp(C))
    ap = Autopilot(Rig(control=False))
    seen = ap.serve(items)
    kinds = [m.get_type() for m in seen]
    assert kinds == ["MISSION_REQUEST_LIST"] + ["MISSION_REQUEST_INT"] * len(items) + [
        "MISSION_ACK"]
    assert [m.seq for m in seen[1:-1]] == list(range(len(items)))
    assert seen[-1].type == ACCEPTED_M
    for m in seen:  # addressed to the autopilot, the mission (not fence, not rally)
        assert (m.target_system, m.target_component) == VEHICLE and m.mission_type == MISSION
    assert "mission_type" in S.message_fields("MISSION_REQUEST_INT")
    assert [it.command for it in ap.f.items] == [r[2] for r in items]
    assert ap.f.items[2].p[4] == int(round(A[0] * 1e7))  # the INT form kept: deg * 1e7
    # done: nothing more is asked (only MISSION_CURRENT's interval, while it is not heard)
    assert ap.f.downloads == 1 and ap.f.state == "idle"
    assert all(m.get_type() == "COMMAND_LONG" for m in ap.tick(1.0))


def test_the_last_item_is_acked_accepted():
    items = _mission(takeoff, wp(B))
    ap = Autopilot(Rig(control=False))
    ap.tick()
    ap.send(M.MAVLink_mission_count_message(*MANAGER, len(items), MISSION))
    for it in items:
        out = ap.send(M.MAVLink_mission_item_int_message(*MANAGER, it[0], it[1], it[2], 0, 1,
                                                         *it[3:], MISSION))
    ack = [m for m in out if m.get_type() == "MISSION_ACK"]
    assert len(ack) == 1 and ack[0].type == ACCEPTED_M and ack[0].mission_type == MISSION
    assert (ack[0].target_system, ack[0].target_component) == VEHICLE
    assert ap.f.downloads == 1 and len(ap.f.items) == len(items)


def test_an_empty_mission_is_acked_without_item_requests():
    ap = Autopilot(Rig(control=False))
    ap.tick()
    out = ap.send(M.MAVLink_mission_count_message(*MANAGER, 0, MISSION))
    assert [m.get_type() for m in out] == ["MISSION_ACK"] and ap.f.items == []


@pytest.mark.parametrize("stage", ["count", "item"])
def test_an_unanswered_request_is_repeated_at_the_timeout_then_abandoned(stage):
    ap = Autopilot(Rig(control=False))
    first = ap.tick()
    if stage == "item":
        first = ap.send(M.MAVLink_mission_count_message(*MANAGER, 3, MISSION))
    want = [m for m in first if m.get_type().startswith("MISSION_")]
    assert len(want) == 1
    sent = []
    t_end = ap.rig.t + (RETRIES + 2) * TIMEOUT
    t_abandoned = None
    while ap.rig.t < t_end:  # silence: every 0.1 s for a little over the retries
        sent += [(ap.rig.t, m) for m in ap.tick(0.1) if m.get_type().startswith("MISSION_")]
        if t_abandoned is None and ap.f.failures:
            t_abandoned = ap.rig.t
    assert len(sent) == RETRIES  # repeated RETRIES times, never before TIMEOUT
    assert all(m.get_type() == want[0].get_type() for _, m in sent)
    if stage == "item":
        assert all(m.seq == 0 for _, m in sent)
    gaps = np.diff([t for t, _ in sent])
    assert np.all(gaps >= TIMEOUT - 1e-9) and np.all(gaps <= TIMEOUT + 0.1 + 1e-9)
    assert ap.f.failures == 1 and ap.f.state == "idle"
    assert any("no answer" in t for t in ap.rig.mgr.statustexts)
    # the next attempt only RETRY_AFTER s after giving up, from MISSION_REQUEST_LIST
    later = []
    while ap.rig.t < t_abandoned + RETRY_AFTER - 0.2:
        later += [m for m in ap.tick(0.1) if m.get_type().startswith("MISSION_")]
    assert later == []
    again = []
    while ap.rig.t < t_abandoned + RETRY_AFTER + 0.2:
        again += [m for m in ap.tick(0.1) if m.get_type().startswith("MISSION_")]
    assert again and again[0].get_type() == "MISSION_REQUEST_LIST"


def test_a_lost_item_is_asked_again_and_a_wrong_sequence_ignored():
    items = _mission(takeoff, wp(B))
    ap = Autopilot(Rig(control=False))
    ap.tick()
    ap.send(M.MAVLink_mission_count_message(*MANAGER, len(items), MISSION))
    it = items[1]
    out = ap.send(M.MAVLink_mission_item_int_message(*MANAGER, *it[:3], 0, 1, *it[3:],
                                                     MISSION))  # seq 1 while 0 is asked
    assert out == [] and ap.f.state == "items"
    out = [m for m in ap.tick(TIMEOUT + 0.01) if m.get_type() == "MISSION_REQUEST_INT"]
    assert [m.seq for m in out] == [0]


def test_an_error_ack_abandons_the_download():
    ap = Autopilot(Rig(control=False))
    ap.tick()
    ap.send(M.MAVLink_mission_count_message(*MANAGER, 2, MISSION))
    ap.send(M.MAVLink_mission_ack_message(*MANAGER, M.MAV_MISSION_ERROR, MISSION))
    assert ap.f.state == "idle" and ap.f.failures == 1


def test_fence_and_rally_traffic_is_not_the_mission():
    ap = Autopilot(Rig(control=False))
    ap.serve(_mission(takeoff))
    out = ap.send(M.MAVLink_mission_count_message(*MANAGER, 5, FENCE))
    out += ap.send(M.MAVLink_mission_ack_message(*GCS, ACCEPTED_M, FENCE))
    out += ap.tick(0.1)
    assert not [m for m in out if m.get_type().startswith("MISSION_")]


@pytest.mark.parametrize("trigger", ["upload", "clear", "total"])
def test_downloaded_again_after_an_upload_or_another_total(trigger):
    items = _mission(takeoff, wp(B))
    ap = Autopilot(Rig(control=False))
    ap.serve(items)
    assert not [m for m in ap.tick(1.0) if m.get_type().startswith("MISSION_")]
    if trigger in ("upload", "clear"):  # a ground station's upload through serve's router
        if trigger == "upload":
            ap.send(M.MAVLink_mission_count_message(*VEHICLE, 4, MISSION), sender=GCS)
        else:
            ap.send(M.MAVLink_mission_clear_all_message(*VEHICLE, MISSION), sender=GCS)
        # nothing while the upload runs (it would be read half-written)
        assert not [m for m in ap.tick(1.0) if m.get_type().startswith("MISSION_")]
        ap.send(M.MAVLink_mission_ack_message(*GCS, ACCEPTED_M, MISSION))
    else:  # ArduPilot's total leaves out home (seq == total on the last item): no change
        idle = S.enum("MISSION_STATE")["MISSION_STATE_NOT_STARTED"]
        ap.current(1, len(items) - 1, state=idle)
        assert not [m for m in ap.tick(1.0) if m.get_type().startswith("MISSION_")]
        ap.current(1, len(items), state=idle)  # another mission
    out = [m for m in ap.tick(0.01) if m.get_type().startswith("MISSION_")]
    assert [m.get_type() for m in out] == ["MISSION_REQUEST_LIST"]
    ap.serve(items + [_item(len(items), "MAV_CMD_NAV_WAYPOINT", loc=C)], out)
    assert ap.f.downloads == 2 and len(ap.f.items) == len(items) + 1


def test_an_upload_without_an_ack_is_read_after_the_wait_and_stops_our_download():
    items = _mission(takeoff, wp(B))
    ap = Autopilot(Rig(control=False))
    ap.serve(items)
    ap.current(1, len(items) + 3)  # a total that changes: a download of ours begins
    ap.current(1, len(items) + 4)
    assert [m.get_type() for m in ap.tick(0.01) if m.get_type().startswith("MISSION_")] == [
        "MISSION_REQUEST_LIST"]
    t_up = ap.rig.t
    ap.send(M.MAVLink_mission_count_message(*VEHICLE, 4, MISSION), sender=GCS)
    assert ap.f.state == "idle"  # ours stopped: the autopilot serves one transfer
    quiet = []
    while ap.rig.t < t_up + UPLOAD_WAIT - 0.5:
        quiet += [m for m in ap.tick(0.5) if m.get_type().startswith("MISSION_")]
    assert quiet == []
    later = [m for m in ap.tick(1.0) if m.get_type().startswith("MISSION_")]
    assert [m.get_type() for m in later] == ["MISSION_REQUEST_LIST"]


# ------------------------------------------------------------------ following
def _flying(*rows, control=False):
    rig = Rig(control=control)
    ap = Autopilot(rig)
    items = _mission(*rows)
    ap.serve(items)
    return rig, ap, items


def test_roi_items_become_active_as_the_current_sequence_passes_them():
    # 0 home, 1 takeoff, 2 ROI A, 3 WP B, 4 WP C, 5 ROI_NONE, 6 WP B
    rig, ap, items = _flying(takeoff, roi(A), wp(B), wp(C), roi_none, wp(B))
    kinds = []
    for seq in (1, 3, 4, 6):
        ap.current(seq, len(items))
        ap.current(seq, len(items))  # streamed at 1 Hz: the same seq changes nothing
        kinds.append(rig.mgr.control.kind)
        if seq in (3, 4):
            assert _los_error_deg(rig.setpoint().q, A) < 0.05
    # ArduPilot runs item 2 when NAV item 3 starts, not during the takeoff (item 1)
    assert kinds == ["neutral", "location", "location", "neutral"]
    assert [a[0] for a in ap.f.applied] == [2, 5]
    assert all(a[2] == RES["MAV_RESULT_ACCEPTED"] for a in ap.f.applied)
    assert rig.mgr.control.source == VEHICLE  # applied as the autopilot's


def test_a_zero_roi_location_clears_as_ardupilot_reads_it():
    zero = lambda seq: _item(seq, "MAV_CMD_DO_SET_ROI_LOCATION")  # noqa: E731
    rig, ap, items = _flying(takeoff, roi(A), wp(B), zero, wp(C))
    ap.current(3, len(items))
    assert rig.mgr.control.kind == "location"
    ap.current(5, len(items))
    assert rig.mgr.control.kind == "neutral"  # not the point 0 N 0 E


def test_mission_item_reached_applies_the_block_before_the_next_nav_item_once():
    rig, ap, items = _flying(takeoff, roi(A), wp(B))
    ap.send(M.MAVLink_mission_item_reached_message(1))  # the takeoff done: on to 3
    assert rig.mgr.control.kind == "location"
    ap.current(3, len(items))
    assert [a[0] for a in ap.f.applied] == [2]


def test_a_mission_roi_and_its_command_int_form_are_one_path():
    rig, ap, items = _flying(takeoff, roi(A), wp(B))
    ap.current(3, len(items))
    q_mission = rig.setpoint().q
    rig2 = Rig(control=False)
    rig2.cmd("MAV_CMD_DO_SET_ROI_LOCATION", sender=VEHICLE, frame=REL,
             Latitude=items[2][7], Longitude=items[2][8], Altitude=items[2][9])
    rig2.t = rig.t - 0.05
    assert np.allclose(q_mission, rig2.setpoint().q, atol=1e-9)


def test_not_applied_while_the_mission_is_not_running():
    rig, ap, items = _flying(takeoff, roi(A), wp(B))
    ap.current(3, len(items), state=S.enum("MISSION_STATE")["MISSION_STATE_PAUSED"])
    assert rig.mgr.control.kind == "neutral" and ap.f.applied == []


def test_applied_when_the_mission_starts_at_an_unchanged_item_and_again_on_a_rerun():
    rig, ap, items = _flying(takeoff, roi(A), wp(B), roi_none, wp(C))
    states = S.enum("MISSION_STATE")
    ap.current(3, len(items), state=states["MISSION_STATE_NOT_STARTED"])
    assert rig.mgr.control.kind == "neutral"
    ap.current(3, len(items))  # AUTO: the mission runs from item 3, as it was current
    assert rig.mgr.control.kind == "location"
    ap.current(5, len(items))
    assert rig.mgr.control.kind == "neutral"
    ap.current(3, len(items), state=states["MISSION_STATE_COMPLETE"])
    ap.current(3, len(items))  # flown again
    assert rig.mgr.control.kind == "location"
    assert [a[0] for a in ap.f.applied] == [2, 4, 2]


def test_mission_mount_control_points_at_its_angles_as_ardupilot_reads_it():
    # ArduPilot keeps pitch, roll, yaw of a mission DO_MOUNT_CONTROL, not its mode (param7
    # comes back 0, which as a command would be RETRACT)
    mc = lambda seq: _item(seq, "MAV_CMD_DO_MOUNT_CONTROL",  # noqa: E731
                           frame=M.MAV_FRAME_MISSION, pitch=-35.0, yaw=40.0)
    rig, ap, items = _flying(takeoff, mc, wp(B))
    assert items[2][9] == 0.0  # param7 (z)
    ap.current(3, len(items))
    el, az = elevation_azimuth_deg(rig.setpoint().q)
    assert abs(el + 35.0) < 0.05 and _angdiff(az, math.degrees(YAW) + 40.0) < 0.05


def test_do_set_roi_201_the_older_form_in_a_mission():
    loc = lambda seq: _item(seq, "MAV_CMD_DO_SET_ROI", loc=A,  # noqa: E731
                            ROI_mode=M.MAV_ROI_LOCATION)
    rig, ap, items = _flying(takeoff, loc, wp(B))
    ap.current(3, len(items))
    assert _los_error_deg(rig.setpoint().q, A) < 0.05


@pytest.mark.parametrize("pitch_off, yaw_off", [(0.0, 0.0), (-15.0, 20.0), (5.0, -30.0)])
def test_roi_wpnext_offset_points_at_the_waypoint_flown_to_plus_the_offsets(pitch_off, yaw_off):
    wpnext = lambda seq: _item(seq, "MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET",  # noqa: E731
                               frame=M.MAV_FRAME_MISSION, Pitch_Offset=pitch_off,
                               Roll_Offset=7.0, Yaw_Offset=yaw_off)
    rig, ap, items = _flying(takeoff, wpnext, wp(B), wp(C))
    ap.current(3, len(items))  # flying to B
    assert _los_error_deg(rig.setpoint().q, B, pitch_off, yaw_off) < 0.05
    ap.current(4, len(items))  # on to C: the ROI moves on with the same offsets
    assert _los_error_deg(rig.setpoint().q, C, pitch_off, yaw_off) < 0.05
    assert rig.mgr.control.source == VEHICLE


def test_roi_wpnext_offset_from_a_ground_station_uses_the_downloaded_mission():
    rig, ap, items = _flying(takeoff, wp(B), wp(C))
    ap.current(2, len(items))
    out = rig.cmd("MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET", Pitch_Offset=0.0, Yaw_Offset=0.0)
    assert Rig.result(out) == RES["MAV_RESULT_ACCEPTED"]
    assert _los_error_deg(rig.setpoint().q, B) < 0.05
    no_mission = Rig(control=False)
    assert Rig.result(no_mission.cmd("MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET")) == \
        RES["MAV_RESULT_FAILED"]


def test_roi_sysid_item_follows_that_system():
    sysid = lambda seq: _item(seq, "MAV_CMD_DO_SET_ROI_SYSID",  # noqa: E731
                              frame=M.MAV_FRAME_MISSION, System_ID=2)
    rig, ap, items = _flying(takeoff, sysid, wp(B))
    rig.send(M.MAVLink_global_position_int_message(0, int(A[0] * 1e7), int(A[1] * 1e7),
                                                   int(A[2] * 1e3), 0, 0, 0, 0, 0), (2, 1))
    ap.current(3, len(items))
    assert rig.mgr.control.kind == "sysid" and rig.mgr.control.sysid == 2
    assert _los_error_deg(rig.setpoint().q, A) < 0.05


@pytest.mark.parametrize("gcs_primary, result", [(False, "ACCEPTED"), (True, "DENIED")])
def test_mission_pitchyaw_takes_free_control_as_px4s_navigator_does(gcs_primary, result):
    py = lambda seq: _item(seq, "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW",  # noqa: E731
                           frame=M.MAV_FRAME_MISSION, Pitch_angle=-40.0, Yaw_angle=0.0,
                           Pitch_rate=math.nan, Yaw_rate=math.nan,
                           Gimbal_manager_flags=M.GIMBAL_MANAGER_FLAGS_YAW_LOCK)
    rig, ap, items = _flying(takeoff, py, wp(B), control=gcs_primary)
    ap.current(3, len(items))
    assert ap.f.applied[-1][2] == RES[f"MAV_RESULT_{result}"]
    if result == "ACCEPTED":
        assert rig.mgr.primary == VEHICLE
        el = math.degrees(math.asin(-boresight_ned(rig.setpoint().q)[2]))
        assert abs(el + 40.0) < 0.05
    else:
        assert rig.mgr.primary == GCS and any("not applied" in t
                                              for t in rig.mgr.statustexts)


def test_hostile_mission_fields_never_raise_and_set_points_stay_finite():
    # valid frames from the autopilot with NaN, inf and huge values in every field
    import random

    rng = random.Random(24)
    vals = [math.nan, math.inf, -math.inf, 0.0, 1e38, -1e38, -1.0, 3.0, 154.0]

    def f():
        return rng.choice(vals) if rng.random() < 0.6 else rng.uniform(-1e3, 1e3)

    cmds = sorted(S.command_id(n) for n in (
        "MAV_CMD_DO_SET_ROI_LOCATION", "MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET",
        "MAV_CMD_DO_SET_ROI_NONE", "MAV_CMD_DO_SET_ROI_SYSID", "MAV_CMD_DO_SET_ROI",
        "MAV_CMD_DO_MOUNT_CONTROL", "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW",
        "MAV_CMD_NAV_WAYPOINT", "MAV_CMD_NAV_TAKEOFF"))
    rig = Rig(control=False)
    ap = Autopilot(rig)
    n = 12
    for i in range(3000):
        k = i % 4
        if k == 0:
            m = M.MAVLink_mission_count_message(*MANAGER, n, MISSION)
        elif k == 1:
            seq = rng.randrange(n)
            if rng.random() < 0.5:
                m = M.MAVLink_mission_item_int_message(
                    *MANAGER, seq, rng.randrange(12), rng.choice(cmds), 0, 1, f(), f(), f(), f(),
                    rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31), f(), MISSION)
            else:
                m = M.MAVLink_mission_item_message(
                    *MANAGER, seq, rng.randrange(12), rng.choice(cmds), 0, 1, f(), f(), f(), f(),
                    f(), f(), f(), MISSION)
        elif k == 2:
            m = M.MAVLink_mission_current_message(rng.randrange(n + 2), rng.randrange(n + 2),
                                                  rng.randrange(6), 0)
        else:
            m = M.MAVLink_mission_item_reached_message(rng.randrange(n + 2))
        out = ap.send(m)
        out += ap.tick(0.01)
        if ap.f.state == "count":  # answer a download at once: items get applied
            out += ap.send(M.MAVLink_mission_count_message(*MANAGER, n, MISSION))
        for o in out + rig.mgr.update(rig.t):
            if o.get_type() == "GIMBAL_DEVICE_SET_ATTITUDE":
                assert all(math.isfinite(x) for x in o.q)
    assert ap.f.downloads > 0 and ap.f.applied  # the fuzz reached the items
