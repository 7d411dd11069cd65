"""The one attitude filter (steadyaim.estimation.attitude): its two doors agree, FilterPy
agrees with them, dropouts are predictions, latency prediction and gyro propagation
follow the closed form of a level turn, and a snapshot resumes exactly."""

from __future__ import annotations

import numpy as np
import pytest
from _filterpy_attitude import D2, filterpy_attitude

from steadyaim.estimation.attitude import (
    AttitudeFilter,
    AttitudeFilterParams,
    filter_attitude,
)
from steadyaim.estimation.kalman import KalmanState, cv_params, paper_params


def _flight(n=300, seed=3):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.05, 0.15, n))  # irregular sampling
    att = np.c_[np.angle(np.exp(1j * (2.8 + 0.6 * t))), 0.2 * np.sin(0.9 * t),
                0.1 * np.cos(1.7 * t)] + np.deg2rad(0.3) * rng.standard_normal((n, 3))
    att[:, 0] = np.angle(np.exp(1j * att[:, 0]))
    return t, att


def test_batch_is_filterpy_on_the_attitude_through_yaw_wraps():
    t, att = _flight()
    assert np.abs(np.diff(att[:, 0])).max() > np.pi  # the yaw crosses ±180°
    for model in ("paper", "cv"):
        got = filter_attitude(att, model=model, t=t)
        ref = filterpy_attitude(att, model, t=t)
        np.testing.assert_allclose(np.angle(np.exp(1j * (got - ref))), 0, atol=1e-9)
        assert np.all(got > -np.pi) and np.all(got <= np.pi)


def test_one_sample_door_equals_the_batch_door_with_dropouts():
    t, att = _flight()
    yaw_u = np.unwrap(att[:, 0])  # FilterPy's branch (no wrapped innovations)
    att[40:47] = np.nan  # a dropout: predicted only
    att[90, 1] = np.nan  # one component missing
    dt = np.diff(t, prepend=t[0] - np.median(np.diff(t)))
    cases = [("paper", paper_params(3), KalmanState(att[0], 1.0 * D2 * np.eye(3)), None),
             ("cv", cv_params(0.1, accel_psd=1e3 * D2, r=0.09 * D2),
              KalmanState(np.ravel(np.c_[att[0], np.zeros(3)]),
                          np.diag(np.tile([0.09 * D2, 900 * D2], 3))), dt)]
    for model, kp, st, steps in cases:
        batch = filter_attitude(att, model=model, t=t)
        f = AttitudeFilter(AttitudeFilterParams(kp), st)
        for i in range(len(t)):
            est = f.update(att[i], dt=None if steps is None else steps[i])
            np.testing.assert_allclose(np.angle(np.exp(1j * (est - batch[i]))), 0,
                                       atol=1e-12, err_msg=f"{model} row {i}")
    # and a dropout row is FilterPy's predict without update
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=3, dim_z=3)
    kf.F = kf.H = np.eye(3)
    kf.Q, kf.R, kf.P, kf.x = 1e-4 * D2 * np.eye(3), 0.09 * D2 * np.eye(3), D2 * np.eye(3), att[0]
    z = att.copy()
    z[:, 0] = np.where(np.isnan(att[:, 0]), np.nan, yaw_u)
    batch = filter_attitude(att, model="paper", t=t)
    for i in range(len(t)):
        kf.predict()
        if not np.isnan(att[i]).any():
            kf.update(z[i])
        elif not np.isnan(att[i]).all():  # one component: update the present ones only
            ok = ~np.isnan(att[i])
            kf.update(z[i, ok], H=np.eye(3)[ok], R=0.09 * D2 * np.eye(int(ok.sum())))
        np.testing.assert_allclose(np.angle(np.exp(1j * (batch[i] - kf.x))), 0, atol=1e-9)


def test_late_sample_is_predicted_with_the_remembered_gyro_closed_form():
    # level, turning right at w rad/s about body z (up): the heading falls by w per second
    # (azimuth clockwise from North, body z up); a sample `lat` s old is predicted to t
    w = 0.3
    f = AttitudeFilter(AttitudeFilterParams())
    gyro = np.array([0.0, 0.0, w])
    for k in range(11):
        f.remember_gyro(1.0 + 0.01 * k, gyro)
    est = f.update(np.array([0.5, 0.0, 0.0]), gyro, latency=0.08, t=1.1)
    np.testing.assert_allclose(est, [0.5 - w * 0.08, 0.0, 0.0], atol=1e-12)
    assert f.last_latency == 0.08
    # without compensation the sample is taken as valid at t
    g = AttitudeFilter(AttitudeFilterParams(latency_compensation=False))
    g.remember_gyro(1.0, gyro)
    np.testing.assert_array_equal(g.update(np.array([0.5, 0.0, 0.0]), gyro, latency=0.08,
                                           t=1.1), [0.5, 0.0, 0.0])
    # between samples the estimate is propagated with the gyro, the same closed form
    np.testing.assert_allclose(f.propagate(gyro, 0.02), [0.5 - w * 0.1, 0.0, 0.0], atol=1e-12)
    # the paper's sequence holds the estimate (no kinematics for it here)
    h = AttitudeFilter(AttitudeFilterParams(sequence="paper"))
    h.update(np.array([0.5, 0.0, 0.0]))
    np.testing.assert_array_equal(h.propagate(gyro, 0.02), [0.5, 0.0, 0.0])


def test_snapshot_resumes_bit_for_bit():
    t, att = _flight(120)
    kp = cv_params(0.1, accel_psd=1e3 * D2, r=0.09 * D2, gyro_r=np.deg2rad(0.05) ** 2)
    gyro = np.c_[0.01 * np.sin(t), 0.02 * np.cos(t), 0.6 * np.ones_like(t)]
    p = AttitudeFilterParams(kp, euler_rates_from="prediction")
    a, b = AttitudeFilter(p), AttitudeFilter(p)
    out_a = []
    for i in range(len(t)):
        a.remember_gyro(t[i], gyro[i])
        out_a.append(a.update(att[i], gyro[i], latency=0.02, t=t[i] + 0.02).copy())
        if i == 59:
            snap = a.state
    b.restore(snap)
    for i in range(60, len(t)):
        b.remember_gyro(t[i], gyro[i])
        np.testing.assert_array_equal(b.update(att[i], gyro[i], latency=0.02, t=t[i] + 0.02),
                                      out_a[i])
    assert np.all(np.diag(b.angle_covariance()) > 0) and b.angle_rates().shape == (3,)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="kalman must measure 3 angles"):
        AttitudeFilterParams(paper_params(2))
    with pytest.raises(ValueError, match="euler_rates_from"):
        AttitudeFilterParams(euler_rates_from="guess")
    with pytest.raises(ValueError, match="sequence"):
        AttitudeFilterParams(sequence="xyz")
    with pytest.raises(ValueError, match="shape"):
        filter_attitude(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="model='cv'"):
        filter_attitude(np.zeros((4, 3)), gyro=np.zeros((4, 3)), gyro_r=1e-6)
    with pytest.raises(ValueError, match="set by filter_attitude"):
        filter_attitude(np.zeros((4, 3)), unwrap=True)
    np.testing.assert_array_equal(filter_attitude(np.zeros((4, 3)), model="cv", dt=0.1), 0.0)
