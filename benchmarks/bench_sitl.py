"""ArduCopter 4.6.2 SITL in wind: the ROI error of the issue-24 topologies, against SITL's
own true position (SIMSTATE), with the vehicle moving.

``python benchmarks/run.py sitl --tag wind`` (or ``python benchmarks/bench_sitl.py``, the
same) writes ``benchmarks/results/<date>-sitl-wind.json`` and one figure per scenario,
``docs/figures/sitl_wind_<scenario>.png`` (error against time with the goal lines).

Every scenario flies the real firmware from ``../shared/sitl/arducopter-4.6.2`` in
``SIM_WIND_SPD 6`` m/s from ``SIM_WIND_DIR 180`` with ``SIM_WIND_TURB 2`` m/s of turbulence
(the README's tested 5 m/s recipe used turbulence 2), set from boot:

* ``companion``: ArduCopter (``MNT1_TYPE 0``) -> ``steadyaim serve --gimbal sim`` -> this
  script as the ground station on serve's GCS link; the vehicle flies a 30 m circle in AUTO
  (NAV_LOITER_TURNS, DO_CHANGE_SPEED 3 m/s) while a DO_SET_ROI_LOCATION sent to the manager
  (1/191) points at a spot on the ground 120 m east of the circle's centre.
  Goal: median <= 0.05 deg, p95 <= 0.3.
* ``ardupilot_manager``: the same flight with ArduPilot's own manager (``MNT1_TYPE 6``)
  driving ``steadyaim gimbal`` on SERIAL2, the DO_SET_ROI_LOCATION sent to the autopilot;
  the device's reported boresight (its status as ArduPilot forwards it, the vehicle-frame
  yaw turned with the ``delta_yaw`` it reports). Goal: median <= 0.2.
* ``follow``: vehicle 1 hovering at 20 m in the wind, its gimbal (serve, ROI_SYSID = 2)
  on vehicle 2 flying a 15 m circle 150 m east at ArduCopter's own speed. Goal: median
  <= 0.3.
* ``companion_fast``: ``companion`` at ArduCopter's own circle speed (about 5.8 m/s), to
  show how the error grows with the line of sight's rate (the same goals).

The error is :func:`_sitl.roi_error` (the one the SITL tests use), computed at every
SIMSTATE of the moving vehicle (20 Hz, ``SR0_EXTRA1 20``) with the device status (50 Hz)
that arrived nearest in time to it (see :func:`_measure`). Boot and takeoff at speed-up 3,
the measurement at 1 (real time); whether the SITL kept real time (its ATTITUDE
``time_boot_ms`` against the wall clock) is stored with each row, as are the SIMSTATE
rate, the speed, the line of sight's rate, the autopilot's own heading error and the load
average. Loopback only, ``--wipe``, temporary work directories, every process ended,
every wait bounded.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))  # the SITL tests' helpers: one home for each

import numpy as np  # noqa: E402
import pymap3d  # noqa: E402
from _live import M, bound_udp_socket, listening_ports, serve  # noqa: E402
from _sitl import (  # noqa: E402
    SITL,
    Gcs,
    angdiff,
    circle_mission,
    roi_error,
    start_sitl,
    stop,
    true_los,
    true_position,
)
from run import _loadavg  # noqa: E402 - the one load-average reading of the benchmarks

WIND = {"SIM_WIND_SPD": 6.0, "SIM_WIND_DIR": 180.0, "SIM_WIND_TURB": 2.0}
#: scenario -> (goal on the median, goal on p95 or None), deg (issue 24)
GOALS = {"companion": (0.05, 0.3), "ardupilot_manager": (0.2, None), "follow": (0.3, None),
         "companion_fast": (0.05, 0.3)}
HOME1 = (47.397742, 8.545594, 488.0)
HOME2 = (*pymap3d.enu2geodetic(150.0, 0.0, 0.0, *HOME1)[:2], HOME1[2])
ROI = (*pymap3d.enu2geodetic(120.0, 0.0, 0.0, *HOME1)[:2], HOME1[2])  # on the ground
STREAMS = "SR0_EXTRA1 20\nSR0_POSITION 10\nSR0_EXT_STAT 2\n"
#: the circling vehicle's speed (m/s; MAV_CMD_DO_CHANGE_SPEED in AUTO): "a few m/s". Without
#: it ArduCopter flies a 30 m circle at about 5.8 m/s (AC_Circle's sqrt(a r / 2) limit).
SPEED = 3.0
FIGURES = ROOT / "docs" / "figures"


def run(quick: bool) -> list[dict]:
    if not (SITL / "run-copter.sh").exists():
        print(f"  skipped: ArduCopter SITL not found at {SITL}")
        return [{"name": "skipped", "reason": f"no SITL at {SITL}"}]
    seconds = 15.0 if quick else 60.0
    print(f"  wind {WIND}; {seconds:g} s of real time measured per scenario")
    rows = []
    for name, fly in (("companion", _companion), ("ardupilot_manager", _ardupilot_manager),
                      ("follow", _follow), ("companion_fast", _companion)):
        load0 = _loadavg()
        with tempfile.TemporaryDirectory(prefix=f"sitl-{name}-") as tmp:
            t0 = time.monotonic()
            m = fly(Path(tmp), seconds, **({"speed": None} if name.endswith("_fast") else {}))
            wall = time.monotonic() - t0
        rows.append(_row(name, m, wall, load0))
    return rows


def _row(name, m, wall, load0):
    errs = np.array([e for _, e in m["samples"]])
    goal_med, goal_p95 = GOALS[name]
    r = {"name": name, "n": int(errs.size), "median_deg": float(np.median(errs)),
         "p95_deg": float(np.percentile(errs, 95)), "p99_deg": float(np.percentile(errs, 99)),
         "max_deg": float(errs.max()), "goal_median_deg": goal_med, "goal_p95_deg": goal_p95,
         "wind": WIND, "seconds_measured": m["seconds"], "scenario_wall_s": round(wall, 1),
         "load_average_before": load0, "load_average_after": _loadavg(),
         **{k: v for k, v in m.items() if k not in ("samples", "seconds")}}
    r["median_met"] = r["median_deg"] <= goal_med
    if goal_p95 is not None:
        r["p95_met"] = r["p95_deg"] <= goal_p95
    print(f"  {name:<18s} median {r['median_deg']:.3f} deg  p95 {r['p95_deg']:.3f}  p99 "
          f"{r['p99_deg']:.3f}  max {r['max_deg']:.3f}  n {r['n']}   (goal median "
          f"{goal_med}{'' if goal_p95 is None else f', p95 {goal_p95}'})  speed "
          f"{m['speed_median_m_s']:.1f} m/s  LOS {m['los_rate_median_deg_s']:.1f} deg/s  "
          f"autopilot heading error {m['autopilot_heading_error_median_deg']:.2f} deg  "
          f"SITL real-time "
          f"{', '.join(f'{x:.3f}' for x in m['sitl_realtime'])}  SIMSTATE "
          f"{m['simstate_hz']:.1f} Hz  load {load0} -> {r['load_average_after']}")
    r["figure"] = str(_figure(name, m["samples"], r).relative_to(ROOT))
    return r


def _figure(name, samples, r):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([s[0] for s in samples])
    e = np.array([s[1] for s in samples])
    fig, ax = plt.subplots(figsize=(8, 3.4), dpi=110)
    ax.plot(t, e, lw=0.8, color="tab:blue", label="ROI error vs SIMSTATE")
    ax.axhline(r["goal_median_deg"], color="tab:green", ls="--",
               label=f"goal: median {r['goal_median_deg']} deg")
    if r["goal_p95_deg"] is not None:
        ax.axhline(r["goal_p95_deg"], color="tab:orange", ls="--",
                   label=f"goal: p95 {r['goal_p95_deg']} deg")
    ax.axhline(r["median_deg"], color="tab:blue", ls=":", label=f"median {r['median_deg']:.3f}")
    ax.set_xlabel("time, s (real time)")
    ax.set_ylabel("error, deg")
    top = max(r["goal_p95_deg"] or r["goal_median_deg"], r["p99_deg"]) * 1.3
    ax.set_ylim(0, top)
    ax.set_title(f"{name}: wind {WIND['SIM_WIND_SPD']:g} m/s, turbulence "
                 f"{WIND['SIM_WIND_TURB']:g} m/s, moving {r['speed_median_m_s']:.1f} m/s\n"
                 f"median {r['median_deg']:.3f}, p95 {r['p95_deg']:.3f}, p99 "
                 f"{r['p99_deg']:.3f} deg, n {r['n']}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    FIGURES.mkdir(parents=True, exist_ok=True)
    out = FIGURES / f"sitl_wind_{name}.png"
    fig.savefig(out)
    plt.close(fig)
    return out


# ------------------------------------------------------------------ the scenarios
def _parm(tmp, name, extra=""):
    p = tmp / f"{name}.parm"
    p.write_text(STREAMS + "".join(f"{k} {v:g}\n" for k, v in WIND.items()) + extra)
    return p


def _fly_circle(gcs, system, home, centre, radius, speed=None):
    """Arm in GUIDED, take off to 20 m, then the circle in AUTO at real time (at ``speed``
    m/s, or ArduCopter's own)."""
    v = (system, 1)
    assert gcs.upload_mission(circle_mission(system, home, centre, radius, turns=20),
                              target=v) == M.MAV_MISSION_ACCEPTED
    gcs.arm(target=v)
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0,
                       target=v) == M.MAV_RESULT_ACCEPTED
    gcs.pump(40, lambda: gcs.of[("GLOBAL_POSITION_INT", *v)].relative_alt > 18500,
             f"vehicle {system} at 20 m")
    gcs.param("SIM_SPEEDUP", 1, target=v)
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3,
                       target=v) == M.MAV_RESULT_ACCEPTED  # AUTO: the circle
    if speed is not None:
        assert gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, speed, -1,
                           target=v) == M.MAV_RESULT_ACCEPTED

    def on_circle():
        e, n, _ = pymap3d.geodetic2enu(*true_position(gcs, system), *centre)
        return math.hypot(e, n) > radius - 2.0
    gcs.pump(30, on_circle, f"vehicle {system} on its circle")


def _located(gcs, systems):
    def ok():
        return all((g := gcs.of.get(("GLOBAL_POSITION_INT", s, 1))) is not None and g.lat != 0
                   and ("SIMSTATE", s, 1) in gcs.of for s in systems)
    gcs.pump(60, ok, "the vehicles' positions")


def _roi_location(gcs, target):
    """DO_SET_ROI_LOCATION at ROI (MSL altitude) sent to ``target``; its ACK."""
    return gcs.command_int(M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_FRAME_GLOBAL, 0, 0, 0, 0,
                           int(round(ROI[0] * 1e7)), int(round(ROI[1] * 1e7)), ROI[2],
                           target=target)


def _measure(gcs, seconds, status_key, target, mover, systems):
    """ROI error samples (t, deg) for ``seconds``: at every new SIMSTATE of ``mover``, with
    what the ground station knew then (a snapshot of ``gcs.of``), paired with the device
    status that arrived nearest in time to it, before or after (statuses come at 50 Hz,
    SIMSTATE at 20: the newest status alone would be 10 ms older on average, a lag that
    is the measurement's). ``target(view)``: (lat, lon, h MSL) in that view. Also the
    SITLs' real-time ratios, the SIMSTATE rate, the mover's speed, the line of sight's
    rate, and the autopilot's own heading error (ATTITUDE minus SIMSTATE yaw)."""
    obs = systems[0]

    def tracking():
        s = gcs.of.get(status_key)
        return s is not None and roi_error(gcs, s, target(gcs), obs) < 0.5
    gcs.pump(15, tracking, "the gimbal on the target")
    gcs.pump(3.0)  # settled: the slew to the target is not what is measured
    samples, speeds, los, heading_err = [], [], [], []
    boot0 = {s: (time.monotonic(), gcs.of[("ATTITUDE", s, 1)].time_boot_ms) for s in systems}
    last_ss, last_st, t_st = gcs.of.get(("SIMSTATE", mover, 1)), gcs.of[status_key], 0.0
    pending = None  # (t, view, status before, its arrival) of a SIMSTATE not yet paired

    def sample(t, view, status):
        samples.append((t, roi_error(view, status, target(view), obs)))
        g = view.of[("GLOBAL_POSITION_INT", mover, 1)]
        speeds.append(math.hypot(g.vx, g.vy) * 0.01)
        los.append((t, *true_los(view, target(view), obs)))
        heading_err.append(abs(angdiff(math.degrees(view.of[("ATTITUDE", obs, 1)].yaw),
                                       math.degrees(view.of[("SIMSTATE", obs, 1)].yaw))))
    t0 = time.monotonic()
    end = t0 + seconds
    while time.monotonic() < end:
        gcs.pump(0.001)  # about one datagram
        now = time.monotonic() - t0
        st = gcs.of[status_key]
        if st is not last_st:
            last_st, t_st = st, now
            if pending is not None:
                t, view, before, t_before = pending
                sample(t, view, before if t - t_before <= now - t else st)
                pending = None
        elif pending is not None and now - pending[0] > 0.1:  # no status after it
            sample(*pending[:3])
            pending = None
        ss = gcs.of.get(("SIMSTATE", mover, 1))
        if ss is not last_ss:
            last_ss = ss
            if pending is not None:
                sample(*pending[:3])
            view = SimpleNamespace(of=dict(gcs.of))  # what was known at this SIMSTATE
            pending = (now, view, st, t_st)
    realtime = []
    for s in systems:
        w0, b0 = boot0[s]
        realtime.append(round((gcs.of[("ATTITUDE", s, 1)].time_boot_ms - b0) * 1e-3
                              / (time.monotonic() - w0), 4))
    t, el, az = np.array(los).T
    rate = np.hypot(np.gradient(el, t), np.gradient(np.degrees(np.unwrap(np.radians(az))), t)
                    * np.cos(np.radians(el)))
    return {"samples": samples, "seconds": seconds, "sitl_realtime": realtime,
            "simstate_hz": len(samples) / seconds,
            "speed_median_m_s": float(np.median(speeds)),
            "los_rate_median_deg_s": float(np.median(rate)),
            "autopilot_heading_error_median_deg": float(np.median(heading_err))}


def _companion(tmp, seconds, speed=SPEED):
    spare = [bound_udp_socket(), bound_udp_socket()]
    sitl = None
    with serve("--gimbal", "sim", duration=600) as (proc, ap_port, (gcs_port,)):
        gcs = Gcs(peer=("127.0.0.1", gcs_port))
        try:
            sitl = start_sitl(tmp / "sitl", ap_port, spare, _parm(tmp, "v1"), home=HOME1)
            _located(gcs, [1])
            _fly_circle(gcs, 1, HOME1, HOME1, 30.0, speed)
            assert _roi_location(gcs, (1, 191)) == M.MAV_RESULT_ACCEPTED
            m = _measure(gcs, seconds, ("GIMBAL_DEVICE_ATTITUDE_STATUS", 1, 154), lambda view: ROI,
                         1, [1])
        finally:
            stop(sitl)
            gcs.close()
            for s in spare:
                s.close()
    return m


def _ardupilot_manager(tmp, seconds):
    gcs = Gcs()
    spare = bound_udp_socket()
    gimbal = sitl = None
    try:
        gimbal = subprocess.Popen(
            [sys.executable, "-m", "steadyaim", "gimbal", "--link", "udpin:127.0.0.1:0",
             "--duration", "600"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            env={**os.environ, "PYTHONPATH": str(ROOT / "src") + os.pathsep
                 + os.environ.get("PYTHONPATH", "")})
        gport = listening_ports(gimbal.stderr.fileno(), 1)["link"]
        sitl = start_sitl(tmp / "sitl", gcs.port, [spare], _parm(tmp, "v1"), home=HOME1,
                          gimbal_udp=gport)
        _located(gcs, [1])
        gcs.pump(40, lambda: any(t.startswith("Mount: steadyaim") for t in gcs.texts),
                 "Mount: steadyaim ... (the device information)")
        _fly_circle(gcs, 1, HOME1, HOME1, 30.0, SPEED)
        assert _roi_location(gcs, (1, 1)) == M.MAV_RESULT_ACCEPTED
        m = _measure(gcs, seconds, ("GIMBAL_DEVICE_ATTITUDE_STATUS", 1, 154), lambda view: ROI, 1,
                     [1])
    finally:
        stop(sitl)
        stop(gimbal)
        gcs.close()
        spare.close()
    return m


def _follow(tmp, seconds):
    spare = [bound_udp_socket() for _ in range(4)]
    sitl1 = sitl2 = None
    with serve("--gimbal", "sim", gcs=2, duration=600) as (proc, ap_port, (g0, g1)):
        gcs = Gcs(peer=("127.0.0.1", g0))
        try:
            sitl1 = start_sitl(tmp / "v1", ap_port, spare[:2], _parm(tmp, "v1"), home=HOME1)
            sitl2 = start_sitl(tmp / "v2", g1, spare[2:], _parm(tmp, "v2", "SYSID_THISMAV 2\n"),
                               home=HOME2)
            _located(gcs, [1, 2])
            assert gcs.command(M.MAV_CMD_DO_SET_ROI_SYSID, 2, 0,
                               target=(1, 191)) == M.MAV_RESULT_ACCEPTED
            # vehicle 1 hovers at 20 m in the wind (GUIDED), vehicle 2 flies its circle
            gcs.arm(target=(1, 1))
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0,
                               target=(1, 1)) == M.MAV_RESULT_ACCEPTED
            _fly_circle(gcs, 2, HOME2, HOME2, 15.0)
            gcs.param("SIM_SPEEDUP", 1, target=(1, 1))
            gcs.pump(30, lambda: gcs.of[("GLOBAL_POSITION_INT", 1, 1)].relative_alt > 18500,
                     "vehicle 1 at 20 m")
            m = _measure(gcs, seconds, ("GIMBAL_DEVICE_ATTITUDE_STATUS", 1, 154),
                         lambda view: true_position(view, 2), 2, [1, 2])
        finally:
            stop(sitl2)
            stop(sitl1)
            gcs.close()
            for s in spare:
                s.close()
    return m


if __name__ == "__main__":
    import run as _run

    sys.exit(_run.main(["sitl", "--tag", "wind", *sys.argv[1:]]))
