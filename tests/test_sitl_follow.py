"""Following another aircraft: vehicle 1's gimbal tracks vehicle 2 by DO_SET_ROI_SYSID, two
ArduCopter 4.6.2 SITL instances (issue 24 (d)).

Vehicle 1 (system 1, on the ground) -> ``steadyaim serve --gimbal sim`` on its autopilot
link; vehicle 2 (``SYSID_THISMAV 2``, home 150 m east) on serve's second GCS link, so its
GLOBAL_POSITION_INT reaches the manager by routing; this test is the ground station on
serve's first GCS link and commands both through serve's router. Vehicle 2 takes off and
flies a 15 m circle (NAV_LOITER_TURNS in AUTO); the boresight the sim device reports is
compared with the line of sight between the two vehicles' true positions (SIMSTATE lat/lon,
GLOBAL_POSITION_INT altitude), with pymap3d. Loopback only, ``--wipe``, temporary work
directories, every process ended. Boot and takeoff at speed-up 3, the circle at 1.
"""

from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import pytest
from _live import M, bound_udp_socket, elevation_azimuth_deg, serve
from _sitl import SITL, SKIP_WITHOUT_SITL, Gcs, free_instance, los_angle, stop

pymap3d = pytest.importorskip("pymap3d")
pytestmark = SKIP_WITHOUT_SITL

HOME1 = (47.397742, 8.545594, 488.0)
HOME2 = (*pymap3d.enu2geodetic(150.0, 0.0, 0.0, *HOME1)[:2], HOME1[2])
V1, V2 = (1, 1), (2, 1)


def _sitl(tmp_path, name, instance, serial0, spare, params, home):
    return subprocess.Popen(
        [str(SITL / "run-copter.sh"), "--loopback-only", "--wipe", "-I", str(instance),
         "--workdir", str(tmp_path / name), "--speedup", "3",
         "--home", f"{home[0]:.7f},{home[1]:.7f},{home[2]:g},0",
         "--serial0", f"udpclient:127.0.0.1:{serial0}",
         "--serial1", f"udpclient:127.0.0.1:{spare[0].getsockname()[1]}",
         "--serial2", f"udpclient:127.0.0.1:{spare[1].getsockname()[1]}",
         "--params", str(params)],
        stdout=open(tmp_path / f"{name}.out", "w"), stderr=subprocess.STDOUT)


def test_gimbal_follows_a_second_sitl_vehicle(tmp_path):
    t_start = time.monotonic()
    spare = [bound_udp_socket() for _ in range(4)]
    p1, p2 = tmp_path / "v1.parm", tmp_path / "v2.parm"
    p1.write_text("SR0_EXTRA1 10\nSR0_POSITION 5\n")
    p2.write_text("SYSID_THISMAV 2\nSR0_EXTRA1 10\nSR0_POSITION 10\n")
    i1 = free_instance()
    i2 = next(i for i in (free_instance() for _ in range(50)) if i != i1)
    sitl1 = sitl2 = None
    with serve("--gimbal", "sim", gcs=2, duration=150) as (proc, ap_port, (g0, g1)):
        gcs = Gcs(peer=("127.0.0.1", g0))
        try:
            sitl1 = _sitl(tmp_path, "v1", i1, ap_port, spare[:2], p1, HOME1)
            sitl2 = _sitl(tmp_path, "v2", i2, g1, spare[2:], p2, HOME2)

            def located():
                return all((gcs.of.get(("GLOBAL_POSITION_INT", *v)) or
                            M.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0)
                            ).lat != 0 and ("SIMSTATE", *v) in gcs.of for v in (V1, V2))
            gcs.pump(45, located, "both vehicles' positions, through serve")
            # vehicle 1's gimbal follows system 2 (the manager is 1/191: ArduPilot would
            # act on an ROI sent to 1/1 itself and never forward it, README B.3)
            assert gcs.command(M.MAV_CMD_DO_SET_ROI_SYSID, 2, 0,
                               target=(1, 191)) == M.MAV_RESULT_ACCEPTED
            # vehicle 2: a circle of 15 m around a point 150 m east of vehicle 1
            rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            items = [M.MAVLink_mission_item_int_message(
                2, 1, seq, frame, cmd, 0, 1, *p, int(round(la * 1e7)), int(round(lo * 1e7)),
                alt, M.MAV_MISSION_TYPE_MISSION) for seq, frame, cmd, p, la, lo, alt in [
                (0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), *HOME2[:2], 0),
                (1, rel, M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0), 0, 0, 20.0),
                (2, rel, M.MAV_CMD_NAV_LOITER_TURNS, (10, 0, 15.0, 0), *HOME2[:2], 20.0)]]
            assert gcs.upload_mission(items, target=V2) == M.MAV_MISSION_ACCEPTED
            gcs.arm(target=V2)
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0,
                               target=V2) == M.MAV_RESULT_ACCEPTED
            gcs.pump(30, lambda: gcs.of[("GLOBAL_POSITION_INT", *V2)].relative_alt > 18500,
                     "vehicle 2 at 20 m")
            for v in (V1, V2):
                gcs.param("SIM_SPEEDUP", 1, target=v)  # the tracking at real time
            assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3,
                               target=V2) == M.MAV_RESULT_ACCEPTED  # AUTO: the circle
            gcs.pump(15, lambda: math.hypot(*_enu(gcs, V2, HOME2)[:2]) > 13.0,
                     "vehicle 2 on its circle")
            errs, speeds = [], []
            end = time.monotonic() + 15.0
            while time.monotonic() < end:
                gcs.pump(0.1)
                s = gcs.of[("GIMBAL_DEVICE_ATTITUDE_STATUS", 1, 154)]
                assert s.flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
                p, y = elevation_azimuth_deg(s.q)
                errs.append(los_angle(p, y, *_true_los(gcs)))
                g = gcs.of[("GLOBAL_POSITION_INT", *V2)]
                speeds.append(math.hypot(g.vx, g.vy) * 0.01)
        finally:
            stop(sitl2)
            stop(sitl1)
            gcs.close()
            for s in spare:
                s.close()
    errs = np.array(errs)
    med, p95 = float(np.median(errs)), float(np.percentile(errs, 95))
    print(f"\nSITL follow: gimbal of vehicle 1 on vehicle 2 (circle r 15 m at "
          f"{np.median(speeds):.1f} m/s, ~150 m away): error vs SIMSTATE median {med:.3f} "
          f"deg, p95 {p95:.3f}, max {errs.max():.3f} over {errs.size} samples; whole test "
          f"{time.monotonic() - t_start:.1f} s")
    assert np.median(speeds) > 2.0  # it moved
    assert errs.size >= 50 and med < 0.3 and p95 < 1.0, errs


def _enu(gcs, v, origin):
    ss = gcs.of[("SIMSTATE", *v)]
    g = gcs.of[("GLOBAL_POSITION_INT", *v)]
    return pymap3d.geodetic2enu(ss.lat * 1e-7, ss.lng * 1e-7, g.alt * 1e-3, *origin)


def _true_los(gcs):
    """(elevation, azimuth) deg from vehicle 1's true position to vehicle 2's."""
    ss = gcs.of[("SIMSTATE", *V1)]
    g = gcs.of[("GLOBAL_POSITION_INT", *V1)]
    e, n, u = _enu(gcs, V2, (ss.lat * 1e-7, ss.lng * 1e-7, g.alt * 1e-3))
    return math.degrees(math.atan2(u, math.hypot(e, n))), math.degrees(math.atan2(e, n))
