"""Time-stamped Kalman input (issue 16.3): Φ(dt), Q(dt) of the cv model per step.

Oracles: FilterPy with per-step F, Q from the *continuous-time* model
discretised independently by Van Loan's method (scipy.linalg.expm), and the
same data on a uniform grid with the missing samples as dropouts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter as FPKalmanFilter
from scipy.linalg import expm

from steadyaim.estimation.kalman import (
    KalmanFilter,
    KalmanState,
    cv_params,
    filter_angles,
    paper_params,
    paper_state,
    rts_smooth,
)

R_ANG = math.radians(0.3) ** 2


def van_loan(dt: float, q: np.ndarray, n_axes: int) -> tuple[np.ndarray, np.ndarray]:
    """Φ, Q of per-axis [θ, ω] with white angular acceleration (density q), by Van Loan."""
    A = np.zeros((2 * n_axes, 2 * n_axes))
    G = np.zeros((2 * n_axes, n_axes))
    for i in range(n_axes):
        A[2 * i, 2 * i + 1] = 1.0
        G[2 * i + 1, i] = 1.0
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = G @ np.diag(q) @ G.T
    M[n:, n:] = A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    return Phi, 0.5 * (Q + Q.T)


def filterpy_timed(params, state, Z, dts, q):
    """FilterPy predict(F(dt), Q(dt)) + update (NaN components: the present rows)."""
    k_axes = params.n // 2
    f = FPKalmanFilter(dim_x=params.n, dim_z=params.k)
    f.x = state.x.copy().reshape(-1, 1)
    f.P = state.P.copy()
    f.H = params.H.copy()
    f.R = params.R.copy()
    xs, Ps, Fs, Qs = [], [], [], []
    for z, dt in zip(Z, dts):
        F, Q = van_loan(dt, q, k_axes)
        f.predict(F=F, Q=Q)
        ok = np.isfinite(z)
        if ok.all():
            f.update(z.reshape(-1, 1))
        elif ok.any():
            f.dim_z = int(ok.sum())
            f.update(z[ok].reshape(-1, 1), R=params.R[np.ix_(ok, ok)], H=params.H[ok])
            f.dim_z = params.k
        xs.append(f.x[:, 0].copy())
        Ps.append(f.P.copy())
        Fs.append(F)
        Qs.append(Q)
    return np.array(xs), np.array(Ps), np.array(Fs), np.array(Qs)


def truth_and_data(t, seed=0, k=3):
    rng = np.random.default_rng(seed)
    truth = np.stack([0.3 * np.sin(2 * np.pi * 0.4 * t + i) for i in range(k)], axis=1)
    return truth, truth + rng.normal(0, math.sqrt(R_ANG), truth.shape)


def irregular_times(N, seed=1):
    rng = np.random.default_rng(seed)
    dts = rng.exponential(0.02, N) + 0.002
    dts[N // 2] = 0.7  # one long gap
    return np.cumsum(dts), dts


@pytest.mark.parametrize("gyro", [False, True])
def test_timed_run_matches_filterpy_with_van_loan_discretisation(gyro):
    N = 400
    t, dts = irregular_times(N)
    _, Z = truth_and_data(t)
    q = np.array([0.5, 2.0, 0.1])
    if gyro:
        params = cv_params(0.02, accel_psd=q, r=R_ANG, gyro_r=1e-4)
        Z = np.concatenate([Z, np.random.default_rng(4).normal(0, 0.01, Z.shape)], axis=1)
    else:
        params = cv_params(0.02, accel_psd=q, r=R_ANG)
    Z[np.random.default_rng(2).random(Z.shape) < 0.15] = np.nan
    state = KalmanState(np.zeros(params.n), np.eye(params.n) * 0.01)
    res = KalmanFilter(params, state).run(Z, dt=dts)
    xs, Ps, _, _ = filterpy_timed(params, state, Z, dts, q)
    np.testing.assert_allclose(res.x, xs, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.P, Ps, rtol=0, atol=1e-10 * np.abs(Ps).max())
    # the general kernel on the full matrices (one block) discretises the same pairs
    full = KalmanFilter(params, state, decompose=False).run(Z, dt=dts)
    np.testing.assert_allclose(full.x, xs, rtol=0, atol=1e-10)


def test_timestamps_equal_the_uniform_grid_with_the_missing_samples_as_dropouts():
    """Irregular samples taken from a 100 Hz grid: the time-stamped filter on the kept
    samples equals FilterPy on the full grid predicting through the missing rows."""
    dt, N = 0.01, 800
    t_grid = np.arange(N) * dt
    truth, z_grid = truth_and_data(t_grid, seed=5)
    keep = np.random.default_rng(6).random(N) < 0.6
    keep[0] = True
    keep[300:420] = False  # a 1.2 s hole
    q = np.full(3, 1.0)
    params = cv_params(dt, accel_psd=q, r=R_ANG)
    x0 = np.zeros(6)
    x0[0::2] = z_grid[0]
    P0 = np.diag([R_ANG, math.radians(30) ** 2] * 3)
    # oracle: the uniform grid, missing samples are dropouts, F and Q by Van Loan at dt
    Zn = np.where(keep[:, None], z_grid, np.nan)
    xs, Ps, _, _ = filterpy_timed(params, KalmanState(x0, P0), Zn, np.full(N, dt), q)
    est, std = filter_angles(z_grid[keep], model="cv", t=t_grid[keep], unwrap=True,
                             return_std=True, accel_psd=1.0, p0=R_ANG,
                             p0_rate=math.radians(30) ** 2)
    np.testing.assert_allclose(est, xs[keep][:, 0::2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(std, np.sqrt(np.diagonal(Ps[keep], axis1=1, axis2=2)[:, 0::2]),
                               rtol=1e-7)
    # and the time stamps matter: one fixed step per kept sample is much worse after the hole
    fixed = filter_angles(z_grid[keep], model="cv", dt=dt, unwrap=True, accel_psd=1.0)
    after = t_grid[keep] > 4.2
    err_t = np.abs(est - truth[keep])[after][:5].max()
    err_f = np.abs(fixed - truth[keep])[after][:5].max()
    assert err_t < 0.5 * err_f


def test_timed_batch_equals_stepwise_and_restore_bit_for_bit():
    N = 300
    t, dts = irregular_times(N, seed=3)
    _, Z = truth_and_data(t, seed=3)
    Z[10, 1] = np.nan
    Z[40] = np.nan
    for params in (cv_params(0.02, accel_psd=1.0, r=R_ANG),
                   cv_params(0.02, accel_psd=1.0, r=R_ANG, gate=30.0)):  # general kernel
        state = KalmanState(np.zeros(6), np.eye(6) * 0.01)
        full = KalmanFilter(params, state).run(Z, dt=dts)
        kf = KalmanFilter(params, state)
        xs = np.array([kf.step(z, dt=d) for z, d in zip(Z, dts)])
        np.testing.assert_array_equal(full.x, xs)
        np.testing.assert_array_equal(full.P[-1], kf.state.P)
        a = KalmanFilter(params, state)
        r1 = a.run(Z[:120], dt=dts[:120])
        b = KalmanFilter(params, KalmanState(np.ones(6), np.eye(6)))
        b.restore(a.state)
        r2 = b.run(Z[120:], dt=dts[120:])
        np.testing.assert_array_equal(np.concatenate([r1.x, r2.x]), full.x)
        # predict(dt) + update == step(dt)
        c = KalmanFilter(params, state)
        for z, d in zip(Z[:30], dts[:30]):
            c.predict(dt=d)
            c.update(z)
        np.testing.assert_allclose(c.state.x, full.x[29], rtol=0, atol=1e-13)


def test_uniform_time_stamps_equal_the_fixed_sample_time():
    dt = 0.01
    t = np.arange(500) * dt
    _, Z = truth_and_data(t, seed=8)
    a = filter_angles(Z, model="cv", dt=dt, accel_psd=3.0)
    b = filter_angles(Z, model="cv", t=t, accel_psd=3.0)  # dt: the median interval
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_timed_rts_matches_filterpy_with_per_step_models():
    N = 250
    t, dts = irregular_times(N, seed=9)
    _, Z = truth_and_data(t, seed=9)
    q = np.full(3, 0.5)
    params = cv_params(0.02, accel_psd=q, r=R_ANG)
    state = KalmanState(np.zeros(6), np.eye(6) * 0.01)
    res = KalmanFilter(params, state).run(Z, dt=dts)
    xs, Ps = rts_smooth(params, res)
    _, _, Fs, Qs = filterpy_timed(params, state, Z, dts, q)
    f = FPKalmanFilter(dim_x=6, dim_z=3)
    # FilterPy's Fs[k+1] is the transition from row k to k+1, as ours
    xr, Pr, _, _ = f.rts_smoother(res.x[:, :, None].copy(), res.P.copy(), Fs=Fs, Qs=Qs)
    np.testing.assert_allclose(xs, xr[:, :, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(Ps, Pr, rtol=0, atol=1e-10 * np.abs(Pr).max())


def test_the_paper_preset_stays_per_step():
    rng = np.random.default_rng(1)
    z = np.radians([120.0, 60.0, 80.0]) + rng.normal(0, 0.005, (200, 3))
    t = np.cumsum(rng.exponential(0.05, 200))
    np.testing.assert_array_equal(filter_angles(z, t=t), filter_angles(z))
    kf = KalmanFilter(paper_params(), paper_state([120, 60, 80], degrees=True))
    with pytest.raises(ValueError, match="^dt: this model is per step"):
        kf.run(z, dt=np.full(200, 0.01))
    with pytest.raises(ValueError, match="^dt: this model is per step"):
        kf.step(z[0], dt=0.01)


@pytest.mark.parametrize(
    "kw,msg",
    [
        (dict(t=[0.0, 0.2, 0.1, 0.3]), "^t must not decrease"),
        (dict(t=[0.0, 0.1]), r"^t must have shape \(4,\)"),
        (dict(t=[0.0, 0.1, np.nan, 0.3]), "^t must be finite"),
        (dict(t=[1.0, 1.0, 1.0, 1.0]), "^t: need at least two distinct"),
        (dict(), "^dt .* or t .* is required"),
    ],
)
def test_bad_time_stamps_raise_naming_t(kw, msg):
    with pytest.raises(ValueError, match=msg):
        filter_angles(np.zeros((4, 2)), model="cv", **kw)


def test_negative_dt_raises_naming_dt():
    kf = KalmanFilter(cv_params(0.1, accel_psd=1.0, r=1.0, k=1),
                      KalmanState([0.0, 0.0], np.eye(2)))
    with pytest.raises(ValueError, match="^dt must be >= 0"):
        kf.run(np.zeros((3, 1)), dt=[0.1, -0.1, 0.1])
