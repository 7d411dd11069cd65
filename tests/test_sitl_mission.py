"""A mission with an ROI item flown in AUTO by ArduCopter 4.6.2 SITL, the ROI pointed by
``steadyaim serve`` as the external gimbal manager (issue 24 (c)).

ArduCopter (``MNT1_TYPE 0``: no mount of its own) -> ``steadyaim serve --gimbal sim`` ->
this test as the ground station on serve's GCS link. The ground station uploads the
mission through serve's router (serve sees the upload and downloads the mission itself),
flies it in AUTO, and compares the boresight the sim device reports with the line of sight
from SITL's own true position (SIMSTATE; altitude from GLOBAL_POSITION_INT) to the ROI,
computed with pymap3d. Loopback only, ``--wipe``, a temporary work directory, every
process ended. The boot and takeoff run at speed-up 3, the measured legs at 1.

In flight, serve's live page (``--http``) is read once in headless Chromium (started on a
thread during the climb), after the measured leg while the vehicle holds at the last
waypoint with the ROI (Chromium's drawing takes CPU from serve and SITL: not while the
pointing is measured): its heading, attitude, STATUSTEXTs and top view must show SITL's
data as the ground station received it; its screenshot is saved (``live_page_sitl.png``
in the tests' artifacts; docs/figures/live_page_sitl.png is one).
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time

import numpy as np
import pytest
from _browser import ARTIFACTS, headless_chromium
from _live import M, bound_udp_socket, serve
from _live_page import PILOT_SCRIPT, check_pilot_view, num, page_url, snapshot_pair
from _sitl import SKIP_WITHOUT_SITL, Gcs, angdiff, roi_error, start_sitl, stop, true_los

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
    with serve("--gimbal", "sim", "--status-json", str(status), "--http", "127.0.0.1:0",
               duration=150) as (proc, ap_port, (gcs_port,)), contextlib.ExitStack() as stack:
        base, token = page_url(proc)
        gcs = Gcs(peer=("127.0.0.1", gcs_port))
        gcs.keep("ATTITUDE", "GLOBAL_POSITION_INT")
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
            # Chromium starts during the climb (the test waits there anyway; at the boot
            # or the upload, its CPU made ArduPilot's upload time-outs fire), on a thread:
            # the ground station keeps reading its socket
            chromium: dict = {}
            starter = threading.Thread(target=_start_browser, args=(stack, chromium))
            starter.start()
            gcs.pump(30, lambda: gcs.last[("GLOBAL_POSITION_INT", 1)].relative_alt > 18500,
                     "20 m")
            while starter.is_alive():
                gcs.pump(0.1)
            if "error" in chromium:
                raise chromium["error"]
            browser = chromium.get("browser")  # None: no Chromium (the flight still measured)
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
            t_page_s = math.nan
            if browser is not None:  # the page while it flies on, ROI held (after the
                t0 = time.monotonic()  # measurement: Chromium's drawing takes CPU)
                page_out: dict = {}
                reader = threading.Thread(target=_read_page,
                                          args=(browser, base, token, page_out))
                reader.start()
                while reader.is_alive() and time.monotonic() - t0 < 30:
                    gcs.pump(0.1)
                assert not reader.is_alive(), "the page was not read in 30 s"
                _check_page(page_out, gcs, (lat0, lon0, h0))
                t_page_s = time.monotonic() - t0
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
          f"whole test {time.monotonic() - t_start:.1f} s (of which the page's check "
          f"{t_page_s:.1f} s)")
    assert st.get("mode") == "location" and st.get("errors") == 0
    # item 2 applied, once, by the handler of its COMMAND_INT form
    assert [a[0] for a in applied] == [2] and applied[0][2] == M.MAV_RESULT_ACCEPTED
    assert mission.get("failures") == 0
    assert errs.size >= 20 and med < 0.3 and p95 < 1.0, errs


def _start_browser(stack, out: dict) -> None:
    """``out["browser"]``: a headless Chromium quit by ``stack`` (None without one, the
    page then not checked); ``out["error"]`` where it must be there and is not."""
    try:
        out["browser"] = stack.enter_context(headless_chromium(30.0))
    except pytest.skip.Exception:
        out["browser"] = None
    except BaseException as e:  # noqa: BLE001 - pytest.fail's, raised again by the test
        out["error"] = e


def _read_page(browser, base, token, out: dict) -> None:
    """Open the live page (the printed URL: the cookie, then the page), read it with the
    /status.json snapshot it draws, save its screenshot: ``out["page"], out["st"]`` (or
    ``out["error"]``). Run on a thread: the ground station keeps reading its socket
    meanwhile (a pause of a second overflows its receive buffer and loses messages)."""
    try:
        browser.get(f"{base}/?token={token}")
        end = time.monotonic() + 5.0
        while time.monotonic() < end and int(browser.execute_script(
                "return document.body.getAttribute('data-updates')") or 0) < 3:
            time.sleep(0.05)
        out["page"], out["st"] = snapshot_pair(browser, base, token, PILOT_SCRIPT)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(ARTIFACTS / "live_page_sitl.png"))
        out["log"] = browser.get_log("browser")
    except Exception as e:  # noqa: BLE001 - raised again on the test's thread
        out["error"] = e


def _check_page(out: dict, gcs, home) -> None:
    """The page read mid-flight showed SITL's data: the attitude of its ATTITUDE and the
    vehicle of its GLOBAL_POSITION_INT at the time stamp of the attitude sample shown, its
    STATUSTEXTs, the ROI as uploaded, the boresight's bearing to it; and the page's own
    geometry the snapshot it drew (check_pilot_view)."""
    if "error" in out:
        raise out["error"]
    page, st = out["page"], out["st"]
    check_pilot_view(page, st)
    assert not [e for e in out["log"] if e["level"] == "SEVERE"], out["log"]
    t_ms = st["vehicle_attitude_deg"]["time_boot_ms"]
    gcs.pump(5.0, lambda: all(gcs.history[t][-1].time_boot_ms >= t_ms for t in
                              ("ATTITUDE", "GLOBAL_POSITION_INT")), "later samples")

    def around(kind):  # the two messages around t_ms and the weight of the second
        ms = [m for m in gcs.history[kind] if m.get_srcComponent() == 1]
        k = next(i for i, m in enumerate(ms) if m.time_boot_ms >= t_ms)
        assert k > 0, f"the page's sample is older than the ground station's {kind}s"
        m0, m1 = ms[k - 1], ms[k]
        return m0, m1, (t_ms - m0.time_boot_ms) / max(m1.time_boot_ms - m0.time_boot_ms, 1)
    a0, a1, w = around("ATTITUDE")  # 10 Hz here

    def at(name):
        x0, x1 = getattr(a0, name), getattr(a1, name)
        return math.degrees(x0 + w * math.remainder(x1 - x0, 2 * math.pi))
    assert angdiff(num(page["heading"]), at("yaw") % 360.0) < 1.0
    assert num(page["pitch"]) == pytest.approx(at("pitch"), abs=1.0)
    assert num(page["roll"]) == pytest.approx(at("roll"), abs=1.0)
    g0, g1, w = around("GLOBAL_POSITION_INT")  # 5 Hz here
    v = (1 - w) * np.array(pymap3d.geodetic2enu(g0.lat * 1e-7, g0.lon * 1e-7, g0.alt * 1e-3,
                                                *home)) + \
        w * np.array(pymap3d.geodetic2enu(g1.lat * 1e-7, g1.lon * 1e-7, g1.alt * 1e-3, *home))
    tv = st["top_view"]
    assert tv["origin"] == "home"
    # serve's is its last GLOBAL_POSITION_INT (<= 0.2 s before the sample), at <= 5 m/s
    assert tv["vehicle_enu_m"] == pytest.approx(v, abs=1.5)
    assert tv["target_enu_m"] == pytest.approx((120.0, 0.0, 0.0), abs=0.5)  # as uploaded
    bearing = math.degrees(math.atan2(120.0 - v[0], -v[1]))
    assert angdiff(tv["boresight_deg"]["azimuth"], bearing) < 1.0
    assert st["target_error_deg"] < 0.5
    shown = [c[1][2] for c in page["texts"]]
    # each one SITL sent: the ground station got it too (routed byte for byte)
    assert shown and all(t in gcs.texts for t in shown), (shown, gcs.texts[-10:])


def _heading_off(gcs, target):
    """The vehicle's heading minus the bearing to ``target`` (deg, -180..180)."""
    h = math.degrees(gcs.last[("ATTITUDE", 1)].yaw)
    return (h - true_los(gcs, target)[1] + 180.0) % 360.0 - 180.0
