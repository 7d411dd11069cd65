"""What the live page shows a pilot comes from its status JSON (issue 24): the vehicle's
attitude, the autopilot's STATUSTEXTs (a bounded ring), the top view in ENU metres, the
error against the target, and the neutral/stop button's POST.

In process: a :class:`Service` with the simulated gimbal and the page on 127.0.0.1 port 0;
the autopilot's messages are handed to :meth:`Service.dispatch` as they would come off its
link, the JSON is read over HTTP. The oracles are the messages fed in (the ATTITUDE's
angles, a quaternion made by scipy from known angles, the STATUSTEXTs sent), positions
placed with pymap3d at known ENU offsets, and the geometry of the shown numbers.
"""

from __future__ import annotations

import json
import math
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pymap3d
import pytest
from _live import M, q_ned_from_frd

from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live import Service, ServiceConfig
from steadyaim.live.manager import AUTOPILOT_TEXTS
from steadyaim.live.outputs import pack_next

TOKEN = "page-data-token"
HOME = (47.397742, 8.545594, 488.0)
_ENC: dict = {}


def _as(msg, sysid=1, compid=1):
    enc = _ENC.setdefault((sysid, compid), new_encoder(sysid, compid))
    pack_next(msg, enc)
    return msg


class Rig:
    """The service and an autopilot (1/1) streaming ATTITUDE at 50 Hz while :meth:`run`s."""

    def __init__(self, svc):
        self.svc = svc
        self.att = (0.0, 0.0, 0.0)  # yaw, pitch, roll rad (MAVLink's ATTITUDE)
        self.quat = None  # or ATTITUDE_QUATERNION angles
        self.sent_ms: list = []  # the time stamps of the attitude samples sent
        self.t0 = time.monotonic()
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR,
                                              M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4, 3))

    def send(self, msg, sysid=1, compid=1):
        self.svc.dispatch(_as(msg, sysid, compid), self.svc.autopilot, time.monotonic())

    def place(self, enu, home=HOME):
        """The vehicle at ``enu`` m from ``home`` (and HOME_POSITION there)."""
        lat, lon, alt = pymap3d.enu2geodetic(*enu, *home)
        self.send(M.MAVLink_home_position_message(int(round(home[0] * 1e7)),
                                                  int(round(home[1] * 1e7)),
                                                  int(round(home[2] * 1e3)), 0, 0, 0,
                                                  [1, 0, 0, 0], 0, 0, 0, 0))
        self.send(M.MAVLink_global_position_int_message(
            0, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)), 0,
            0, 0, 0, 0))

    def run(self, seconds):
        end = time.monotonic() + seconds
        nxt = 0.0
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= nxt:
                nxt = now + 0.02
                ms = int((now - self.t0) * 1000)
                self.sent_ms.append(ms)
                if self.quat is not None:
                    q = q_ned_from_frd(*self.quat)
                    self.send(M.MAVLink_attitude_quaternion_message(ms, *q, 0.0, 0.0, 0.0,
                                                                    [0.0] * 4))
                else:
                    self.send(M.MAVLink_attitude_message(ms, self.att[2], self.att[1],
                                                         self.att[0], 0.0, 0.0, 0.0))
            self.svc.step(0.001)

    def status(self):
        req = urllib.request.Request(f"http://127.0.0.1:{self.svc.http.port}/status.json",
                                     headers={"Authorization": f"Bearer {TOKEN}"})
        self.run(0.15)  # a publication (10 Hz) after what was sent
        with urllib.request.urlopen(req, timeout=5.0) as r:
            return json.loads(r.read())

    def post(self, body):
        """POST ``body`` to /target while the loop runs (it answers the page's commands)."""
        out = {}

        def go():
            req = urllib.request.Request(f"http://127.0.0.1:{self.svc.http.port}/target",
                                         data=json.dumps(body).encode(), method="POST",
                                         headers={"Content-Type": "application/json"})
            try:
                with urllib.request.urlopen(req, timeout=5.0) as r:
                    out["code"], out["body"] = r.status, json.loads(r.read())
            except urllib.error.HTTPError as e:
                out["code"], out["body"] = e.code, json.loads(e.read())
        th = threading.Thread(target=go)
        th.start()
        end = time.monotonic() + 5.0
        while th.is_alive() and time.monotonic() < end:
            self.run(0.02)
        th.join(1.0)
        return out["code"], out["body"]


@pytest.fixture
def rig():
    svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gimbal="sim",
                                http=("127.0.0.1", 0), http_token=TOKEN))
    try:
        yield Rig(svc)
    finally:
        svc.close()


def test_the_vehicle_attitude_is_the_one_the_autopilot_sent(rig):
    rig.att = (math.radians(-160.0), math.radians(5.0), math.radians(-12.0))
    rig.run(0.1)
    a = rig.status()["vehicle_attitude_deg"]
    assert a["heading"] == pytest.approx(200.0, abs=1e-6)  # azimuth 0..360, clockwise
    assert a["pitch"] == pytest.approx(5.0, abs=1e-6)
    assert a["roll"] == pytest.approx(-12.0, abs=1e-6)
    assert a["time_boot_ms"] in rig.sent_ms[-15:]  # a recent sample's own stamp (50 Hz)
    # an ATTITUDE_QUATERNION made by scipy from aerospace yaw, pitch, roll reads back as them
    rig.quat = (math.radians(33.0), math.radians(-8.0), math.radians(21.0))
    rig.run(0.1)
    a = rig.status()["vehicle_attitude_deg"]
    assert (a["heading"], a["pitch"], a["roll"]) == pytest.approx((33.0, -8.0, 21.0), abs=1e-4)


def test_the_autopilots_statustexts_are_a_bounded_ring_with_their_severity(rig):
    sent = []
    for k in range(AUTOPILOT_TEXTS + 7):
        sev = k % 8
        sent.append((sev, f"text {k}"))
        rig.send(M.MAVLink_statustext_message(sev, f"text {k}".encode(), 0, 0))
    # not the autopilot's: a ground station's and another system's are not listed
    rig.send(M.MAVLink_statustext_message(2, b"from a gcs", 0, 0), sysid=255, compid=190)
    rig.send(M.MAVLink_statustext_message(2, b"from system 2", 0, 0), sysid=2)
    st = rig.status()["autopilot_statustext"]
    assert [(m["severity"], m["text"]) for m in st] == sent[-AUTOPILOT_TEXTS:]
    assert all(m["level"] == M.enums["MAV_SEVERITY"][m["severity"]].name[13:] for m in st)
    assert st[-1]["age_s"] >= 0.0 and all(a["age_s"] >= b["age_s"] for a, b in zip(st, st[1:]))
    # a long text in two chunks (MAVLink 2's id, chunk_seq) is one entry
    long = "PreArm: " + "x" * 60
    rig.send(M.MAVLink_statustext_message(3, long[:50].encode(), 7, 0))
    rig.send(M.MAVLink_statustext_message(3, long[50:].encode(), 7, 1))
    st = rig.status()["autopilot_statustext"]
    assert st[-1]["text"] == long and st[-1]["level"] == "ERROR" and len(st) == AUTOPILOT_TEXTS


def test_the_top_view_and_the_error_against_the_target(rig):
    veh = (30.0, -40.0, 25.0)
    tgt = (150.0, 80.0, -2.0)
    rig.att = (math.radians(70.0), 0.0, 0.0)
    rig.place(veh)
    rig.run(0.2)
    lat, lon, alt = pymap3d.enu2geodetic(*tgt, *HOME)
    code, body = rig.post({"token": TOKEN, "kind": "location", "lat": float(lat),
                           "lon": float(lon), "alt_msl": float(alt)})
    assert code == 200, body
    rig.run(2.0)  # the sim device slews there
    st = rig.status()
    tv = st["top_view"]
    assert tv["origin"] == "home"
    assert tv["vehicle_enu_m"] == pytest.approx(veh, abs=0.02)  # 1e-7 deg is ~1 cm
    assert tv["target_enu_m"] == pytest.approx(tgt, abs=0.02)
    # the error against the target is the angle between the shown boresight and the line
    # from the shown vehicle to the shown target
    b = tv["boresight_deg"]
    az, el = math.radians(b["azimuth"]), math.radians(b["elevation"])
    bore = np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])
    d = np.subtract(tgt, veh)
    want = math.degrees(math.acos(np.dot(bore, d) / np.linalg.norm(d)))
    assert st["target_error_deg"] == pytest.approx(want, abs=2e-3)
    assert st["target_error_deg"] < 0.5  # and it is on the target
    assert st["error_history"][-1][1] == pytest.approx(st["target_error_deg"], abs=0.05)
    # without a home the origin is the vehicle
    svc2 = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gimbal="sim"))
    try:
        r2 = Rig(svc2)
        lat, lon, alt = pymap3d.enu2geodetic(*veh, *HOME)
        r2.send(M.MAVLink_global_position_int_message(0, int(round(lat * 1e7)),
                                                      int(round(lon * 1e7)),
                                                      int(round(alt * 1e3)), 0, 0, 0, 0, 0))
        r2.run(0.05)
        tv = svc2.manager.pilot_view(time.monotonic())["top_view"]
        assert tv["origin"] == "vehicle" and tv["vehicle_enu_m"] == pytest.approx((0, 0, 0))
        assert tv["target_enu_m"] is None  # neutral: no target
    finally:
        svc2.close()


def test_the_stop_button_needs_the_token_and_puts_the_gimbal_to_neutral(rig):
    rig.place((0.0, 0.0, 20.0))
    rig.run(0.2)
    assert rig.post({"token": TOKEN, "kind": "angles", "pitch_deg": -30.0,
                     "yaw_deg": 45.0})[0] == 200
    rig.run(0.2)
    assert rig.status()["mode"].startswith("angles")
    # the page's button posts {"kind": "neutral"} (http.PAGE), with the token or its cookie
    assert rig.post({"kind": "neutral"})[0] == 403
    assert rig.post({"token": "wrong", "kind": "neutral"})[0] == 403
    rig.run(0.2)
    assert rig.status()["mode"].startswith("angles")
    assert not rig.svc.device.flags_target & M.GIMBAL_DEVICE_FLAGS_NEUTRAL
    code, body = rig.post({"token": TOKEN, "kind": "neutral"})
    assert code == 200 and body["result"] == "accepted"
    rig.run(0.2)
    st = rig.status()
    assert st["mode"] == "neutral" and st["target_error_deg"] is None
    # the manager's own path: GIMBAL_MANAGER_STATUS' flags, and the device was told NEUTRAL
    assert rig.svc.manager.flags & M.GIMBAL_MANAGER_FLAGS_NEUTRAL
    assert rig.svc.device.flags_target & M.GIMBAL_DEVICE_FLAGS_NEUTRAL


def test_the_page_references_nothing_outside_itself():
    """Works offline: no script, style, image, font or map tile is fetched from anywhere;
    every reference is the page's own (a fragment, a data: URI or its own endpoints)."""
    import re

    from steadyaim.live.http import PAGE

    assert not re.search(r"(?i)https?:|//[a-z0-9]|@import|<script[^>]+src|<img|<iframe", PAGE)
    refs = re.findall(r'(?:href|src)\s*=\s*"([^"]*)"', PAGE)
    refs += re.findall(r"url\(([^)]*)\)", PAGE)
    assert refs and all(r.startswith(("#", "data:")) for r in refs), refs
    fetched = re.findall(r"(?:fetch|EventSource)\('([^']*)'", PAGE)
    assert sorted(fetched) == ["/events", "/target"]
