"""MAVProxy (a ground station nobody here wrote) drives ``steadyaim serve``, end to end.

MAVProxy runs as its own process on one ground-station link, addressed to the manager
(``--target-component 191``) and typing commands on its console (stdin): take control,
point by MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, point by the older MAV_CMD_DO_MOUNT_CONTROL
(what its ``gimbal`` module sends), then ``link``. A pymavlink observer on a second link
reads the simulated device's reported attitude (boresight by scipy); MAVProxy's own
``link`` report (loss from the MAVLink sequence numbers) must show no loss.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time

import pytest
from _live import FakeVehicle, Gcs, elevation_azimuth_deg, serve

pytest.importorskip("MAVProxy")

YAW = math.radians(-60.0)


def _angdiff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _aim_reaches(obs, el, az, timeout):
    """The device's boresight (el, az deg) comes within 0.1° of (el, az) within timeout."""
    end = time.monotonic() + timeout
    got = None
    while time.monotonic() < end:
        m = obs.wait(lambda m: m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS", 1.0)
        if m is not None:
            got = elevation_azimuth_deg(m.q)
            if abs(got[0] - el) < 0.1 and _angdiff(got[1], az) < 0.1:
                return got
    return got


def test_mavproxy_points_the_gimbal_and_sees_no_loss(tmp_path):
    with serve(duration=60.0, gcs=2) as (_proc, ap, (g1, g2)):
        with FakeVehicle(ap, lambda t: (YAW, 0.0, 0.0), rate=50.0):
            obs = Gcs(g2, 251, 190)
            mp = subprocess.Popen(
                [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{g1}",
                 "--source-system=250", "--target-system=1", "--target-component=191",
                 "--default-modules=link,cmdlong"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True, cwd=tmp_path, env={**os.environ, "MAVLINK20": "1"})

            def type_(line):
                mp.stdin.write(line + "\n")
                mp.stdin.flush()

            try:
                assert obs.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 10.0)
                type_("long DO_GIMBAL_MANAGER_CONFIGURE -2 -2 -1 -1 0 0 0")
                # flags 16 = YAW_LOCK: yaw 40° from North
                type_("long DO_GIMBAL_MANAGER_PITCHYAW -30 40 nan nan 16 0 0")
                got = _aim_reaches(obs, -30.0, 40.0, 15.0)
                assert got is not None and abs(got[0] + 30) < 0.1 and _angdiff(got[1], 40) < 0.1
                # the older mount command, mode 2 (MAVLink targeting): yaw relative to the
                # vehicle's heading of -60°
                type_("long DO_MOUNT_CONTROL -20 0 30 0 0 0 2")
                got = _aim_reaches(obs, -20.0, -30.0, 10.0)
                assert got is not None and abs(got[0] + 20) < 0.1 and _angdiff(got[1], -30) < 0.1
                type_("link")
                time.sleep(1.0)  # let MAVProxy print its report before it is ended
            finally:
                mp.terminate()
                try:
                    out = mp.communicate(timeout=10)[0]
                except subprocess.TimeoutExpired:
                    mp.kill()
                    out = mp.communicate()[0]
                obs.close()
    assert "DO_GIMBAL_MANAGER_CONFIGURE: ACCEPTED" in out
    assert "DO_GIMBAL_MANAGER_PITCHYAW: ACCEPTED" in out
    assert "DO_MOUNT_CONTROL: ACCEPTED" in out
    rep = re.search(r"link 1 OK \((\d+) packets.*?(\d+) lost, ([\d.]+)% loss", out)
    assert rep is not None, out[-2000:]
    assert int(rep.group(1)) > 100 and int(rep.group(2)) == 0 and float(rep.group(3)) == 0.0
