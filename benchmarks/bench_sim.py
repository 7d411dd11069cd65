"""Simulation (steadyaim.sim): the pieces a Monte-Carlo reproduction runs thousands of times.

Same run, same inputs, against what a user would write with scipy instead:

* Dryden turbulence, 3 axes: steadyaim's exact state-space recursion (compiled) vs
  ``scipy.signal.cont2discrete`` (zero-order hold) + ``scipy.signal.lfilter`` on white
  noise scaled by ``sqrt(π/dt)``; the std of each output is printed too (the ZOH
  discretisation of a white-noise input is not exact: its variance is off by
  O(dt·V/L)).
* UAV rotation under a gust, **at equal accuracy**: steadyaim's compiled RK4 (2
  substeps per 10 ms sample, the presets' setting) vs ``scipy.integrate.solve_ivp``
  (RK45) of the same equations written in numpy (the Python right-hand side a user
  would write), both with the gust held over each sample, solve_ivp called sample by
  sample (the gust jumps between samples, as in
  ``tests/test_sim.py::test_rk4_integrator_against_solve_ivp``). The error of each is
  the largest attitude difference over the 10 s from a reference (DOP853, rtol 1e-12,
  same sample-by-sample integration). RK45 is timed at the loosest rtol of 1e-1,
  1e-2 ... 1e-10 (atol = rtol / 100) whose error is at most RK4's; the row prints
  both errors and the rtol.
* A whole flight (``simulate_flight``: wind + rotation + INS) and one Monte-Carlo
  iteration of ``steadyaim reproduce`` (flight, Table 2 filters, pointing pipelines).
"""

from __future__ import annotations

import math

import numpy as np
from _timing import median_time, row
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete, lfilter

from steadyaim.analysis.reproduce import pointing_errors, table2_run
from steadyaim.geometry.rotations import attitude_matrix
from steadyaim.sim import preset_scenario, simulate_flight
from steadyaim.sim.uav import (
    attitude_error_body,
    damping_coefficients,
    gust_moment_matrix,
    simulate_attitude,
)
from steadyaim.sim.wind import dryden_low_altitude, dryden_transfer_functions, dryden_turbulence

DT = 0.01


def _scipy_dryden(params, n, dt, rng):
    out = np.empty((n, 3))
    for axis, (num, den) in enumerate(dryden_transfer_functions(params)):
        b, a, _ = cont2discrete((num, den), dt, method="zoh")
        out[:, axis] = lfilter(b.ravel(), a, rng.standard_normal(n) * math.sqrt(math.pi / dt))
    return out


def _ivp_attitudes(scn, gust, dt, *, method="RK45", rtol=1e-8, atol=1e-10):
    """C_body_from_geo (n, 3, 3) at each sample: the RK4 model's equations in numpy,
    gust held over each sample, integrated by solve_ivp one sample interval at a time."""
    from scipy.spatial.transform import Rotation

    af, ap = scn.airframe, scn.autopilot
    J = np.asarray(af.inertia)
    Kg, D = gust_moment_matrix(af), damping_coefficients(af)
    Csp = attitude_matrix(*scn.attitude)
    n = len(gust)

    def f(tt, y, g):
        a, b, c, d = y[:4] / np.linalg.norm(y[:4])
        R = np.array([
            [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
            [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
            [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
        ])
        w = y[4:]
        e = attitude_error_body(R.T, Csp)
        M = -J * (ap.kp * e + ap.kd * w) + Kg @ g - D * w - np.cross(w, J * w)
        q = y[:4]
        dq = 0.5 * np.array([-q[1:] @ w, *(q[0] * w + np.cross(q[1:], w))])
        return np.concatenate([dq, M / J])

    y = np.concatenate([Rotation.from_matrix(Csp.T).as_quat()[[3, 0, 1, 2]], np.zeros(3)])
    out = np.empty((n, 3, 3))
    out[0] = Csp
    for k in range(n - 1):
        sol = solve_ivp(f, (k * dt, (k + 1) * dt), y, method=method, rtol=rtol, atol=atol,
                        args=(gust[k],))
        y = sol.y[:, -1]
        y[:4] /= np.linalg.norm(y[:4])
        out[k + 1] = Rotation.from_quat(y[[1, 2, 3, 0]]).as_matrix().T
    return out


def _max_angle_deg(C_a, C_b) -> float:
    from scipy.spatial.transform import Rotation

    rel = np.einsum("nij,nkj->nik", C_a, C_b)  # C_a C_bᵀ per sample
    return float(np.degrees(Rotation.from_matrix(rel).magnitude()).max())


def run(quick: bool) -> list[dict]:
    rows = []
    rep = 3 if quick else 7
    scn = preset_scenario("strong")
    params = dryden_low_altitude(scn.altitude, scn.airframe.airspeed, scn.w20)
    for n in (1_000, 100_000) if quick else (1_000, 100_000, 1_000_000):
        t_sa = median_time(lambda n=n: dryden_turbulence(params, n, DT, np.random.default_rng(0)),
                           repeat=rep)
        t_sp = median_time(lambda n=n: _scipy_dryden(params, n, DT, np.random.default_rng(0)),
                           repeat=rep)
        rows.append(row(f"Dryden 3 axes, steadyaim exact SS, n={n}", t_sa, n=n))
        rows.append(row(f"Dryden 3 axes, scipy cont2discrete+lfilter, n={n}", t_sp, n=n,
                        ratio_vs=t_sp / t_sa))
    big = 1_000_000 if not quick else 100_000
    std_sa = dryden_turbulence(params, big, DT, np.random.default_rng(1)).std(axis=0)
    std_sp = _scipy_dryden(params, big, DT, np.random.default_rng(1)).std(axis=0)
    print(f"  std (m/s) model {np.round(params.sigma, 4)}, steadyaim {np.round(std_sa, 4)}, "
          f"scipy ZOH {np.round(std_sp, 4)} (n={big})")

    n = 1000  # 10 s at 100 Hz
    rng = np.random.default_rng(2)
    gust = dryden_turbulence(params, n, DT, rng) + np.asarray(scn.gust_amplitude)
    af, ap = scn.airframe, scn.autopilot
    t_rk4 = median_time(lambda: simulate_attitude(scn.attitude, gust, DT, airframe=af,
                                                  autopilot=ap, substeps=2), repeat=rep)
    C, _ = simulate_attitude(scn.attitude, gust, DT, airframe=af, autopilot=ap, substeps=2)
    ref = _ivp_attitudes(scn, gust, DT, method="DOP853", rtol=1e-12, atol=1e-14)
    err_rk4 = _max_angle_deg(C, ref)
    chosen = None
    for rtol in (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
        err = _max_angle_deg(_ivp_attitudes(scn, gust, DT, rtol=rtol, atol=rtol / 100), ref)
        print(f"  solve_ivp RK45 rtol {rtol:.0e}: max attitude error {err:.2e}° "
              f"(RK4, 2 substeps: {err_rk4:.2e}°)")
        if err <= err_rk4:
            chosen = (rtol, err)
            break
    rows.append(row("UAV rotation 10 s, steadyaim RK4 (numba), 2 substeps", t_rk4, n=n,
                    max_error_deg=err_rk4))
    if chosen is None:
        print("  solve_ivp RK45 does not reach RK4's accuracy at rtol >= 1e-10: no ratio")
    else:
        rtol, err = chosen
        t_ivp = median_time(
            lambda: _ivp_attitudes(scn, gust, DT, rtol=rtol, atol=rtol / 100),
            repeat=max(1, rep // 3), warmup=0)
        rows.append(row(f"UAV rotation 10 s, scipy solve_ivp RK45 rtol={rtol:.0e} (same accuracy)",
                        t_ivp, n=n, ratio_vs=t_ivp / t_rk4, max_error_deg=err, rtol=rtol))

    t_fl = median_time(lambda: simulate_flight(scn, seed=0), repeat=rep)
    nfl = len(simulate_flight(scn, seed=0))
    rows.append(row("simulate_flight (75 s, 100 Hz)", t_fl, n=nfl))

    def mc_iteration():
        fl = simulate_flight(scn, seed=1)
        table2_run(fl)
        pointing_errors(fl, static_flight=simulate_flight(
            scn.replace(turbulence=False, gust_amplitude=(0.0, 0.0, 0.0)), seed=1))

    rows.append(row("one reproduce Monte-Carlo iteration", median_time(mc_iteration, repeat=rep)))
    return rows
