"""Pointing uncertainty: the linearised covariance against a Monte-Carlo of the exact
aiming chain, and coverage of the per-sample 1σ over seeded Monte-Carlo flights.

Coverage statistic (docs/simulation.md, "Pointing uncertainty"): the 2-D error e (rad,
along the azimuth and pitch sky axes) is normal with the predicted covariance Σ, so
each axis e_i/σ_i ~ N(0, 1) (68.27 / 95.45 / 99.73 % within 1 / 2 / 3 σ), and the
Mahalanobis distance d = sqrt(eᵀ Σ⁻¹ e) has a chi distribution with 2 degrees of freedom:
the same probabilities fall within d = 1.515 / 2.486 / 3.439 (not 1 / 2 / 3). One sample per
flight (independent draws, also of the per-flight misalignment); the tolerance is three
binomial standard deviations, sqrt(p (1 - p) / n).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from steadyaim.analysis.uncertainty import open_loop_uncertainty
from steadyaim.geometry.aiming import aim
from steadyaim.geometry.rotations import attitude_matrix, mount_matrix
from steadyaim.geometry.uncertainty import (
    CHI2_2DOF_RADII,
    NORMAL_COVERAGE,
    pointing_covariance,
    pointing_error_vector,
)
from steadyaim.sim import preset_scenario, simulate_flight
from steadyaim.sim.sensors import sensor_preset

D = math.pi / 180


def test_chi2_radii_closed_form():
    from scipy.stats import chi2, norm

    for k, p, r in zip((1, 2, 3), NORMAL_COVERAGE, CHI2_2DOF_RADII):
        assert p == pytest.approx(norm.cdf(k) - norm.cdf(-k), abs=1e-12)
        assert chi2.cdf(r * r, 2) == pytest.approx(p, abs=1e-12)


def test_linear_covariance_matches_monte_carlo_of_the_exact_chain():
    rng = np.random.default_rng(0)
    att = np.array([120, 60, 80]) * D
    m = np.array([0.5, -0.3, 0.2]) * D
    tgt = (120 * D, 60 * D)
    n = 4000
    P = np.diag([0.3, 0.2, 0.4]) ** 2 * D * D
    Pm = np.diag([0.1, 0.05, 0.2]) ** 2 * D * D
    Pp = np.diag([3.0, 2.0, 5.0]) ** 2
    rng_ = 400.0
    de = rng.multivariate_normal(np.zeros(3), P, n)
    dm = rng.multivariate_normal(np.zeros(3), Pm, n)
    dp = rng.multivariate_normal(np.zeros(3), Pp, n)
    C = attitude_matrix(*att)
    L3 = mount_matrix(m)
    from steadyaim.geometry.aiming import los_vector

    d = rng_ * los_vector(*tgt) - dp  # the target as seen from the believed position
    taz = np.arctan2(d[:, 0], d[:, 1])
    tel = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    b = np.empty((n, 3))
    for i in range(n):
        a, e = aim(*(att + de[i]), taz[i], tel[i], mount=mount_matrix(m + dm[i]))[:2]
        b[i] = C.T @ (L3.T @ los_vector(float(a), float(e)))
    e = pointing_error_vector(b, tgt)
    u = pointing_covariance(att, target=tgt, mount=m, attitude_cov=P, mount_cov=Pm,
                            position_cov=Pp, target_range=rng_)
    emp = np.cov(e.T)
    # sampling error of a variance with n = 4000: ~2.2 % (1σ)
    assert np.allclose(np.diag(emp), np.diag(u.cov[0]), rtol=0.08)
    assert emp[0, 1] == pytest.approx(u.cov[0][0, 1], abs=0.08 * math.sqrt(emp[0, 0] * emp[1, 1]))
    assert u.sigma[0] ** 2 == pytest.approx(u.major[0] ** 2 + u.minor[0] ** 2, rel=1e-12)


def _scenarios():
    strong = preset_scenario("strong")
    return {
        "weak": preset_scenario("weak"),
        "strong": strong,
        # coloured attitude error, misalignment, gyro bias, position error, mount knowledge
        # error and 10 ms + 5 ms-jitter latency (compensated)
        "strong_consumer_mems": strong.with_sensors(sensor_preset("consumer_mems")),
    }


RUNS = 150


@pytest.mark.parametrize("name", ["weak", "strong", "strong_consumer_mems"])
def test_uncertainty_coverage_over_monte_carlo_flights(name):
    scn = _scenarios()[name].replace(lead_in=15.0)
    z, d = [], []
    for i in range(RUNS):
        fl = simulate_flight(scn, seed=50_000 + i, duration=5.0)
        r = open_loop_uncertainty(fl)
        e = r["error"][-1]
        u = r["uncertainty"]
        z.append((e[0] / u.sigma_az[-1], e[1] / u.sigma_el[-1]))
        d.append(math.sqrt(e @ np.linalg.solve(u.cov[-1], e)))
    z = np.abs(np.array(z))
    d = np.array(d)
    for k, p, r in zip((1, 2, 3), NORMAL_COVERAGE, CHI2_2DOF_RADII):
        tol = 3 * math.sqrt(p * (1 - p) / RUNS) + 0.5 / RUNS
        for axis in (0, 1):
            frac = float(np.mean(z[:, axis] <= k))
            assert abs(frac - p) <= tol, (name, axis, k, frac, p, tol)
        frac = float(np.mean(d <= r))
        assert abs(frac - p) <= tol, (name, "mahalanobis", k, frac, p, tol)


def test_stepper_uncertainty_equals_the_batch_one_on_the_same_filter_state():
    from steadyaim.analysis.closed_loop import default_kalman
    from steadyaim.control.stepper import StabilizationStepper

    fl = simulate_flight(preset_scenario("weak").replace(lead_in=2.0), seed=1, duration=1.0)
    kf = default_kalman(fl)
    st = StabilizationStepper(dt=1e-3, kalman=kf)
    tgt = (fl.target_azimuth, fl.target_pitch)
    for k in range(len(fl)):
        st.step(fl.t[k], *fl.attitude_ins[k], gyro=fl.gyro_body[k], target=tgt)
    u = st.pointing_uncertainty(tgt)
    P = np.asarray(st.state.kalman.P)[np.ix_([0, 2, 4], [0, 2, 4])]
    want = pointing_covariance(st.attitude, target=tgt, attitude_cov=P)
    assert np.allclose(u.cov, want.cov, rtol=1e-12, atol=0)
    assert 0 < u.sigma[0] < 1e-3  # a filtered 0.3 deg INS: well below 1 mrad


def test_replay_uncertainty_matches_monte_carlo_of_perturbed_attitudes():
    from pathlib import Path

    from steadyaim.analysis.replay import replay
    from steadyaim.analysis.uncertainty import replay_uncertainty
    from steadyaim.geometry.aiming import los_vector
    from steadyaim.io.logs import load_log

    log = load_log(Path(__file__).parent / "data" / "dji" / "phantom4pro_flight_part1.csv")
    res = replay(log, (55.5073, 10.7178, 21.17))
    sd = np.array([0.5, 0.3, 0.3]) * D
    u = replay_uncertainty(res, attitude_std=sd, position_std=(2.0, 2.0, 4.0),
                           sequence=log.euler_sequence)
    rows = np.flatnonzero(res.valid)[:: max(1, int(res.valid.sum()) // 5)][:5]
    assert rows.size >= 3
    rng = np.random.default_rng(7)
    m = 3000
    for k in rows:
        att = np.array([res.body_yaw[k], res.body_pitch[k], res.body_roll[k]])
        tgt = (res.target_azimuth[k], res.target_pitch[k])
        de = rng.standard_normal((m, 3)) * sd
        dp = rng.standard_normal((m, 3)) * (2.0, 2.0, 4.0)
        d = res.range_m[k] * los_vector(*tgt) - dp
        taz = np.arctan2(d[:, 0], d[:, 1])
        tel = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
        C = attitude_matrix(*att)
        b = np.empty((m, 3))
        for i in range(m):
            a, e = aim(*(att + de[i]), taz[i], tel[i])[:2]
            b[i] = C.T @ los_vector(float(a), float(e))
        emp = np.cov(pointing_error_vector(b, tgt).T)
        assert np.allclose(np.diag(emp), np.diag(u.cov[k]), rtol=0.12), (k, emp, u.cov[k])
    assert np.all(np.isnan(u.sigma[~res.valid]))
