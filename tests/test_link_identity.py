"""Vehicle state has one source (issue 23 findings 1-3): a ground-station link that claims
the autopilot's or the gimbal device's identity is dropped, counted and reported once; it is
never believed as vehicle state, device information, nor routed to.

In process: the messages are handed to :meth:`Service.dispatch` as they would come off each
link (no sockets are read). The oracle is a twin service that never heard the spoof: the
spoofed one must be in the same state.
"""

from __future__ import annotations

import math

import pytest
from _live import M, q_ned_from_frd

from steadyaim.io.mavlink import Router
from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live import Service, ServiceConfig
from steadyaim.live.outputs import pack_next

_ENC: dict = {}


def _as(msg, sysid, compid):
    """``msg`` packed as ``(sysid, compid)`` (its header set, as a parsed message's is)."""
    enc = _ENC.setdefault((sysid, compid), new_encoder(sysid, compid))
    pack_next(msg, enc)
    return msg


def _hb(autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA, mav_type=M.MAV_TYPE_QUADROTOR):
    return M.MAVLink_heartbeat_message(mav_type, autopilot, 0, 0, 4, 3)


def _att(yaw_deg, t_ms=0):
    q = q_ned_from_frd(math.radians(yaw_deg), 0.0, 0.0)
    return M.MAVLink_attitude_quaternion_message(t_ms, *q, 0.0, 0.0, 0.0, [0.0] * 4)


def _pos(lat, lon, alt):
    return M.MAVLink_global_position_int_message(0, int(lat * 1e7), int(lon * 1e7),
                                                 int(alt * 1e3), 20000, 0, 0, 0, 0)


def _home(lat, lon, alt):
    return M.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1e3),
                                           0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0)


def _device_info(pitch_min, pitch_max):
    return M.MAVLink_gimbal_device_information_message(
        0, b"x", b"y", b"", 0, 0, 0, 0xFFFF, 0, 0.0, 0.0, pitch_min, pitch_max, -3.0, 3.0, 0)


@pytest.fixture
def services():
    """Two identical services (the spoofed one and its twin) with two ground-station links
    and a gimbal device on its own link."""
    made = []

    def make(gimbal="udpin:127.0.0.1:0"):
        s = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0",
                                  gcs=["udpin:127.0.0.1:0", "udpin:127.0.0.1:0"],
                                  gimbal=gimbal))
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def _gcs(svc, i=0):
    return next(ln for ln in svc.links if ln.name == f"gcs{i}")


def _start(svc, gimbal_link=True):
    """The autopilot's heartbeat, attitude, position and home; a ground station points the
    gimbal at a location (so the set-point depends on attitude, position and home)."""
    ap = svc.autopilot
    svc.dispatch(_as(_hb(), 1, 1), ap, 0.0)
    svc.dispatch(_as(_att(30.0), 1, 1), ap, 0.0)
    svc.dispatch(_as(_pos(47.0, 8.0, 520.0), 1, 1), ap, 0.0)
    svc.dispatch(_as(_home(47.0, 8.0, 500.0), 1, 1), ap, 0.0)
    gcs = _gcs(svc)
    svc.dispatch(_as(_hb(M.MAV_AUTOPILOT_INVALID, M.MAV_TYPE_GCS), 245, 190), gcs, 0.0)
    # a target 20 m above home (relative altitude: the home matters), north-east
    cmd = M.MAVLink_command_int_message(1, 191, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        M.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, 0,
                                        int(47.001 * 1e7), int(8.001 * 1e7), 20.0)
    svc.dispatch(_as(cmd, 245, 190), gcs, 0.0)
    svc.manager.update(0.01)


def _state(svc, now=0.02):
    m = svc.manager
    m.streams.next["setpoint"] = 0.0
    m.update(now)
    return (m.last_joint, m.position.lat, m.position.lon, m.position.alt, m.home,
            m.pitch_limits, m.vehicle.matrix_at(now).round(12).tolist())


def test_spoofed_vehicle_state_from_a_gcs_link_changes_nothing(services):
    svc, twin = services(), services()
    _start(svc)
    _start(twin)
    attacker = _gcs(svc, 1)
    for _ in range(3):  # finding 1: attitude, position, home claiming 1/1
        svc.dispatch(_as(_att(-120.0), 1, 1), attacker, 0.01)
        svc.dispatch(_as(_pos(47.01, 8.02, 900.0), 1, 1), attacker, 0.01)
        svc.dispatch(_as(_home(46.0, 7.0, 100.0), 1, 1), attacker, 0.01)
    assert svc.manager.vehicle.known and twin.manager.vehicle.known
    assert _state(svc) == _state(twin)
    assert attacker.stats.identity_dropped == 9
    # reported once (STATUSTEXT + status), counted every time
    said = [t for t in svc.manager.statustexts if "1/1 on gcs1 dropped" in t]
    assert said == ["1/1 on gcs1 dropped: on autopilot"]
    conf = svc.status()["identity_conflicts"]
    assert conf == [{"sysid": 1, "compid": 1, "link": "gcs1", "owner": "autopilot",
                     "dropped": 9}]


@pytest.mark.parametrize("gimbal", ["udpin:127.0.0.1:0", "sim", None])
def test_spoofed_device_information_does_not_clamp_the_gimbal(services, gimbal):
    """Finding 2: GIMBAL_DEVICE_INFORMATION from the device's identity on a ground-station
    link (pitch 0..5 deg) is dropped; from the device's own link it is taken."""
    svc, twin = services(gimbal), services(gimbal)
    _start(svc)
    _start(twin)
    info = _device_info(0.0, math.radians(5.0))
    svc.dispatch(_as(info, 1, 154), _gcs(svc, 1), 0.01)
    assert _state(svc) == _state(twin)
    assert svc.manager.pitch_limits == (-math.pi / 2, math.pi / 2)
    if gimbal not in ("sim", None):
        dev = next(ln for ln in svc.links if ln.name == "gimbal")
        svc.dispatch(_as(_device_info(-1.0, 0.5), 1, 154), dev, 0.02)
        assert svc.manager.pitch_limits == (-1.0, 0.5)


@pytest.mark.parametrize("attacker_first", [False, True])
def test_a_gcs_command_to_the_autopilot_is_never_routed_to_an_impostor(services,
                                                                       attacker_first):
    """Finding 3: after an attacker sent as 1/1 on a ground-station link (before or after
    the autopilot's first heartbeat), a ground station's COMMAND_LONG to 1/1 goes to the
    autopilot link only."""
    svc = services()
    attacker = _gcs(svc, 1)
    if attacker_first:
        svc.dispatch(_as(_hb(), 1, 1), attacker, 0.0)
    _start(svc)
    svc.dispatch(_as(_hb(), 1, 1), attacker, 0.01)
    cmd = _as(M.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0), 245, 190)
    assert svc.router.destinations(cmd, _gcs(svc)) == [svc.autopilot]
    assert svc.manager.autopilot == (1, 1) and svc.vehicle_id == (1, 1)


def test_no_vehicle_state_before_the_autopilot_heartbeat_and_only_from_its_identity(services):
    svc = services()
    ap = svc.autopilot
    svc.dispatch(_as(_att(10.0), 1, 1), ap, 0.0)
    assert not svc.manager.vehicle.known  # no heartbeat yet: nobody is the vehicle
    svc.dispatch(_as(_hb(), 1, 1), ap, 0.0)
    svc.dispatch(_as(_att(10.0), 1, 2), ap, 0.0)  # another component of the vehicle
    assert not svc.manager.vehicle.known
    svc.dispatch(_as(_att(10.0), 1, 1), ap, 0.0)
    assert svc.manager.vehicle.known and svc.status()["autopilot_id"] == [1, 1]


def test_a_route_moves_only_after_its_component_was_silent_for_the_timeout():
    r = Router(timeout=10.0)
    a, b = "gcs0", "gcs1"
    assert r.admit(245, 190, a, 0.0)
    assert not r.admit(245, 190, b, 5.0)  # heard on a 5 s ago
    assert r.admit(245, 190, a, 8.0)
    assert not r.admit(245, 190, b, 17.9)
    assert r.admit(245, 190, b, 18.1)  # silent on a for more than 10 s: moves
    assert r.owner(245, 190) == b and not r.admit(245, 190, a, 18.2)
    r.pin(1, 1, "autopilot", 0.0)
    assert not r.admit(1, 1, a, 1e6)  # a pinned identity never moves
