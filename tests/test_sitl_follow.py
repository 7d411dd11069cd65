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
import time

import numpy as np
import pytest
from _live import M, bound_udp_socket, serve
from _sitl import (
    SKIP_WITHOUT_SITL,
    Gcs,
    circle_mission,
    roi_error,
    start_sitl,
    stop,
    true_position,
)

pymap3d = pytest.importorskip("pymap3d")
pytestmark = SKIP_WITHOUT_SITL

HOME1 = (47.397742, 8.545594, 488.0)
HOME2 = (*pymap3d.enu2geodetic(150.0, 0.0, 0.0, *HOME1)[:2], HOME1[2])
V1, V2 = (1, 1), (2, 1)


def test_gimbal_follows_a_second_sitl_vehicle(tmp_path):
    t_start = time.monotonic()
    spare = [bound_udp_socket() for _ in range(4)]
    p1, p2 = tmp_path / "v1.parm", tmp_path / "v2.parm"
    p1.write_text("SR0_EXTRA1 10\nSR0_POSITION 5\n")
    p2.write_text("SYSID_THISMAV 2\nSR0_EXTRA1 10\nSR0_POSITION 10\n")
    sitl1 = sitl2 = None
    with serve("--gimbal", "sim", gcs=2, duration=150) as (proc, ap_port, (g0, g1)):
        gcs = Gcs(peer=("127.0.0.1", g0))
        try:
            sitl1 = start_sitl(tmp_path / "v1", ap_port, spare[:2], p1, home=HOME1)
            sitl2 = start_sitl(tmp_path / "v2", g1, spare[2:], p2, home=HOME2)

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
            items = circle_mission(2, HOME2, HOME2, 15.0)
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
                errs.append(roi_error(gcs, s, true_position(gcs, 2)))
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
    return pymap3d.geodetic2enu(*true_position(gcs, v[0]), *origin)
