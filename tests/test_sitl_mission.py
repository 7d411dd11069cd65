"""A mission with an ROI item flown in AUTO by ArduCopter 4.6.2 SITL, the ROI pointed by
``steadyaim serve`` as the external gimbal manager (issue 24 (c)).

ArduCopter (``MNT1_TYPE 0``: no mount of its own) -> ``steadyaim serve --gimbal sim`` ->
this test as the ground station on serve's GCS link. The ground station uploads the
mission through serve's router (serve sees the upload and downloads the mission itself),
flies it in AUTO, and compares the boresight the sim device reports with the line of sight
from SITL's own true position (SIMSTATE; altitude from GLOBAL_POSITION_INT) to the ROI,
computed with pymap3d. Loopback only, ``--wipe``, a temporary work directory, every
process ended. The boot and takeoff run at speed-up 3, the measured legs at 1.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from _live import M, bound_udp_socket, serve
from _sitl import SKIP_WITHOUT_SITL, Gcs, roi_error, start_sitl, stop, true_los

pymap3d = pytest.importorskip("pymap3d")
pytestmark = SKIP_WITHOUT_SITL

REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _item(seq, command, frame=REL, p=(0, 0, 0, 0), lat=0.0, lon=0.0, alt=0.0):
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, *p,
                                              int(round(lat * 1e7)), int(round(lon * 1e7)),
                                              alt, M.MAV_MISSION_TYPE_MISSION)


def test_mission_roi_flown_in_auto(tmp_path):
    t_start = time.monotonic()
    spare = [bound_udp_socket(), bound_udp_socket()]  # SERIAL1, SERIAL2 (nothing on TCP)
    parm = tmp_path / "extra.parm"
    # serve's link (SERIAL0): ATTITUDE + SIMSTATE, positions, MISSION_CURRENT from boot
    parm.write_text("SR0_EXTRA1 10\nSR0_POSITION 5\nSR0_EXT_STAT 2\n")
    status = tmp_path / "status.json"
    sitl = None
    with serve("--gimbal", "sim", "--status-json", str(status), duration=150) as (
            proc, ap_port, (gcs_port,)):
        gcs = Gcs(peer=("127.0.0.1", gcs_port))
        try:
            sitl = start_sitl(tmp_path / "sitl", ap_port, spare, parm)

            def located():
                g = gcs.last.get(("GLOBAL_POSITION_INT", 1))
                return g is not None and g.lat != 0 and ("SIMSTATE", 1) in gcs.last
            gcs.pump(40, located, "the vehicle's position, through serve")
            g = gcs.last[("GLOBAL_POSITION_INT", 1)]
            lat0, lon0, h0 = g.lat * 1e-7, g.lon * 1e-7, (g.alt - g.relative_alt) * 1e-3
            # the ROI: 120 m east of home on the ground; two waypoints close together
            roi = pymap3d.enu2geodetic(120.0, 0.0, 0.0, lat0, lon0, h0)
            wp1 = pymap3d.enu2geodetic(0.0, 25.0, 0.0, lat0, lon0, h0)
            wp2 = pymap3d.enu2geodetic(15.0, 30.0, 0.0, lat0, lon0, h0)
            items = [
                _item(0, M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, lat=lat0, lon=lon0),
                _item(1, M.MAV_CMD_NAV_TAKEOFF, alt=20.0),
                _item(2, M.MAV_CMD_DO_SET_ROI_LOCATION, lat=roi[0], lon=roi[1], alt=0.0),
                _item(3, M.MAV_CMD_NAV_WAYPOINT, lat=wp1[0], lon=wp1[1], alt=20.0),
                _item(4, M.MAV_CMD_NAV_WAYPOINT, lat=wp2[0], lon=wp2[1], alt=20.0),
            ]
            assert gcs.upload_mission(items) == M.MAV_MISSION_ACCEPTED

            def served():
                try:
                    return json.loads(status.read_text())
                except (OSError, ValueError):
                    return {}

            def downloaded():
                return (served().get("mission") or {}).get("items") == len(items)
            gcs.pump(15, downloaded, "serve's download of the uploaded mission")
            gcs.arm()  # GUIDED, then take off to 20 m
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0) == 0
            gcs.pump(30, lambda: gcs.last[("GLOBAL_POSITION_INT", 1)].relative_alt > 18500,
                     "20 m")
            assert served().get("mode") == "neutral"  # no ROI before the mission runs it
            gcs.param("SIM_SPEEDUP", 1)  # the pointing is measured at real time
            assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                               3) == 0  # AUTO
            gcs.pump(15, lambda: ("MISSION_CURRENT", 1) in gcs.last and
                     gcs.last[("MISSION_CURRENT", 1)].seq >= 3, "the mission past item 2")
            t_roi = time.monotonic()

            def tracking():
                s = gcs.last.get(("GIMBAL_DEVICE_ATTITUDE_STATUS", 154))
                return s is not None and roi_error(gcs, s, roi) < 0.5
            gcs.pump(5, tracking, "serve pointing at the mission's ROI")
            t_track = time.monotonic() - t_roi
            errs, bearing_off = [], []
            end = time.monotonic() + 20
            while time.monotonic() < end:
                gcs.pump(0.1)
                s = gcs.last[("GIMBAL_DEVICE_ATTITUDE_STATUS", 154)]
                assert s.flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
                errs.append(roi_error(gcs, s, roi))
                bearing_off.append(_heading_off(gcs, roi))
                if gcs.last[("MISSION_CURRENT", 1)].seq >= 4 and \
                        gcs.last.get(("MISSION_ITEM_REACHED", 1)) is not None and \
                        gcs.last[("MISSION_ITEM_REACHED", 1)].seq == 4:
                    break
            st = served()
        finally:
            stop(sitl)
            gcs.close()
            for s in spare:
                s.close()
    errs = np.array(errs)
    med, p95 = float(np.median(errs)), float(np.percentile(errs, 95))
    mission = st.get("mission") or {}
    applied = mission.get("applied")
    print(f"\nSITL mission ROI: ROI tracked {t_track:.2f} s after MISSION_CURRENT passed it; "
          f"error vs SIMSTATE median {med:.3f} deg, p95 {p95:.3f}, max {errs.max():.3f} "
          f"over {errs.size} samples; vehicle heading minus bearing to the ROI: median "
          f"{np.median(np.abs(bearing_off)):.1f} deg; serve's mission: {mission}; "
          f"whole test {time.monotonic() - t_start:.1f} s")
    assert st.get("mode") == "location" and st.get("errors") == 0
    # item 2 applied, once, by the handler of its COMMAND_INT form
    assert [a[0] for a in applied] == [2] and applied[0][2] == M.MAV_RESULT_ACCEPTED
    assert mission.get("failures") == 0
    assert errs.size >= 20 and med < 0.3 and p95 < 1.0, errs


def _heading_off(gcs, target):
    """The vehicle's heading minus the bearing to ``target`` (deg, -180..180)."""
    h = math.degrees(gcs.last[("ATTITUDE", 1)].yaw)
    return (h - true_los(gcs, target)[1] + 180.0) % 360.0 - 180.0
