"""Every compiled Kalman entry point against a plain-numpy Kalman filter.

The kernels of ``steadyaim.estimation.kalman._kernels`` are generated per block
structure (scalar, scalar gated, two-state, two-state with two components,
general) and per use (batch with histories, the ``filter_angles`` batch, one
step, predict / update). The oracle here is a textbook filter on the full
matrices, written from docs/kalman.md and sharing no code with the package:
eqs. 26-30 with the Joseph-form covariance, NaN components left out of H and R,
angle innovations wrapped into (-π, π], the NIS gate with the threshold at the
same chi-square probability for fewer components, the innovation-adaptive Q or
R (covariance matching over the window), Φ(dt), Q(dt) of the constant-velocity
model for time-stamped input, and the output branch of ``filter_angles``. The
models are built here from their definitions, not from the presets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from steadyaim.estimation.kalman import (
    KalmanFilter,
    KalmanState,
    Structure,
    adaptive_params,
    cv_params,
    filter_angles,
    paper_params,
)

N = 240
DT = 0.01
Q_PAPER, R_PAPER, P0_PAPER = 1e-4 * (math.pi / 180) ** 2, 0.09 * (math.pi / 180) ** 2, 3e-4


def wrap(d):
    """Into (-π, π]."""
    return d - 2 * np.pi * np.ceil((d - np.pi) / (2 * np.pi))


def cv_model(dt, q, k):
    """Per-axis white-noise-acceleration model, states [θ0, ω0, θ1, ω1, ...]."""
    Phi = np.kron(np.eye(k), [[1.0, dt], [0.0, 1.0]])
    Q = np.kron(np.diag(np.full(k, q)), [[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    return Phi, Q


def reference(m, x0, P0, Z, dts=None):
    """The oracle: ``m`` holds Phi, Q, H, R, wrap (k,) bool, gate, adapt, window, alpha,
    adapt_max, q (cv spectral density, for ``dts``). Returns x (N, n), P (N, n, n),
    nis (N,), rejected (N, k), scale (N,)."""
    Phi, H, R = m["Phi"], m["H"], m["R"]
    n, k = Phi.shape[0], H.shape[0]
    x, P = np.array(x0, float), np.array(P0, float)
    prob = None if m.get("gate") is None else chi2.cdf(m["gate"], k)
    window = []
    out = {key: [] for key in ("x", "P", "nis", "rej", "scale")}
    for t, z in enumerate(Z):
        F, Qd = (Phi, m["Q"]) if dts is None else cv_model(dts[t], m["q"], n // 2)
        x = F @ x
        P = F @ P @ F.T + Qd
        pres = np.isfinite(z)
        nis, scale, rej = math.nan, 1.0, np.zeros(k, bool)
        if pres.any():
            mk = int(pres.sum())
            Hm, Rm = H[pres], R[np.ix_(pres, pres)]
            y = z[pres] - Hm @ x
            y[m["wrap"][pres]] = wrap(y[m["wrap"][pres]])
            S = Hm @ P @ Hm.T + Rm
            if m.get("adapt"):
                window = (window + [(y @ np.linalg.solve(S, y), mk)])[-m["window"]:]
                D = sum(d for _, d in window)
                e = sum(v for v, _ in window) / D
                trX = np.trace(Hm @ Qd @ Hm.T) if m["adapt"] == "Q" else np.trace(Rm)
                if e > chi2.ppf(1 - m["alpha"], D) / D and trX > 0:
                    scale = min(1 + (e - 1) * np.trace(S) / trX, m["adapt_max"])
                    if m["adapt"] == "Q":
                        P = P + (scale - 1) * Qd
                    else:
                        Rm = scale * Rm
                    S = Hm @ P @ Hm.T + Rm
            nis = y @ np.linalg.solve(S, y)
            thr = math.inf if prob is None else (m["gate"] if mk == k else chi2.ppf(prob, mk))
            if nis > thr:
                rej[pres] = True
            else:
                K = np.linalg.solve(S, Hm @ P).T
                x = x + K @ y
                A = np.eye(n) - K @ Hm
                P = A @ P @ A.T + K @ Rm @ K.T
        for key, v in zip(out, (x, P, nis, rej, scale)):
            out[key].append(v)
    return {key: np.array(v) for key, v in out.items()}


def angles(rng, k=3):
    """(N, k) noisy angles, the first about ±π (wrapped into (-π, π]), with dropouts
    of single components and of whole rows, and a few outliers."""
    t = np.arange(N) * DT
    truth = np.array([math.pi - 0.004, 0.3, -1.2][:k]) + np.outer(t, [0.002, -0.001, 0.001][:k])
    Z = wrap(truth + rng.normal(0, math.sqrt(R_PAPER), truth.shape))
    Z[rng.random(Z.shape) < 0.08] = np.nan
    Z[rng.choice(N, 6, replace=False)] = np.nan
    Z[rng.choice(N, 5, replace=False), 0] += 0.05  # outliers for the gate
    return Z


def case(name, rng):
    """(params, decompose, structure, state, Z, dts, model for the oracle)."""
    k = 3
    Z = angles(rng, k)
    x0 = np.array([c[np.isfinite(c)][0] for c in Z.T]) + 0.002  # 0.4σ off the first sample
    paper = dict(Phi=np.eye(k), Q=Q_PAPER * np.eye(k), H=np.eye(k), R=R_PAPER * np.eye(k),
                 wrap=np.ones(k, bool))
    q, g = 2.0, 0.5**2
    Phi, Q = cv_model(DT, q, k)
    Hc = np.zeros((k, 2 * k))
    Hc[np.arange(k), 2 * np.arange(k)] = 1.0
    cv = dict(Phi=Phi, Q=Q, H=Hc, R=R_PAPER * np.eye(k), wrap=np.ones(k, bool), q=q)
    s_cv = KalmanState(np.ravel(np.column_stack([x0, np.zeros(k)])),
                       np.diag([R_PAPER, 0.3] * k))
    s_p = KalmanState(x0, P0_PAPER * np.eye(k))
    if name == "scalar":
        return paper_params(k), True, Structure.SCALAR, s_p, Z, None, paper
    if name == "scalar gated":
        return (paper_params(k, gate=6.0), True, Structure.SCALAR_GATED, s_p, Z, None,
                dict(paper, gate=6.0))
    if name == "general (paper, decompose=False)":
        return paper_params(k, gate=6.0), False, Structure.GENERAL, s_p, Z, None, \
            dict(paper, gate=6.0)
    if name in ("two", "two, time-stamped"):
        dts = None if name == "two" else rng.uniform(0.3, 2.5, N) * DT
        return cv_params(DT, accel_psd=q, r=R_PAPER, k=k), True, Structure.TWO, s_cv, Z, dts, cv
    if name == "general (cv + gate)":
        return (cv_params(DT, accel_psd=q, r=R_PAPER, k=k, gate=6.0), True, Structure.GENERAL,
                s_cv, Z, rng.uniform(0.3, 2.5, N) * DT, dict(cv, gate=6.0))
    if name == "two2 (cv + gyro)":
        W = np.full((N, k), 0.5) + rng.normal(0, 0.5, (N, k))
        W[rng.random(W.shape) < 0.1] = np.nan
        W[np.isnan(Z).all(axis=1)] = np.nan  # some rows without any measurement
        Hg = np.vstack([Hc, np.kron(np.eye(k), [0.0, 1.0])])
        m = dict(cv, H=Hg, R=np.diag([R_PAPER] * k + [g] * k),
                 wrap=np.r_[np.ones(k, bool), np.zeros(k, bool)])
        return (cv_params(DT, accel_psd=q, r=R_PAPER, k=k, gyro_r=g), True, Structure.TWO2, s_cv,
                np.hstack([Z, W]), rng.uniform(0.3, 2.5, N) * DT, m)
    adapt = name[-2]
    Zs = Z.copy()
    Zs[N // 2:] += 0.05  # a step: the adaptation triggers
    return (adaptive_params(k, adapt=adapt, window=8, alpha=1e-2), True, Structure.GENERAL, s_p,
            Zs, None, dict(paper, adapt=adapt, window=8, alpha=1e-2, adapt_max=1e6))


CASES = ["scalar", "scalar gated", "two", "two, time-stamped", "two2 (cv + gyro)",
         "general (paper, decompose=False)", "general (cv + gate)", "general (adaptive Q)",
         "general (adaptive R)"]


def close(a, b, what):
    scale = np.nanmax(np.abs(b)) if np.any(np.isfinite(b)) else 1.0
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11 * max(scale, 1e-30), err_msg=what)


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("entry", ["run", "step", "predict+update"])
def test_entry_point_equals_the_numpy_filter(name, entry):
    params, dec, structure, s0, Z, dts, m = case(name, np.random.default_rng(CASES.index(name)))
    ref = reference(m, s0.x, s0.P, Z, dts)
    kf = KalmanFilter(params, s0, decompose=dec)
    assert kf.structure is structure  # the generated entry point under test
    if entry == "run":
        res = kf.run(Z, dt=dts)
        got = dict(x=res.x, P=res.P, nis=res.nis, rej=res.rejected, scale=res.scale)
    else:
        got = {key: [] for key in ref}
        for t, z in enumerate(Z):
            dt = None if dts is None else dts[t]
            if entry == "step":
                kf.step(z, dt=dt)
            else:
                kf.predict(dt=dt)
                kf.update(z)
            st = kf.state
            for key, v in zip(got, (st.x, st.P, kf.last_nis, kf.last_rejected, kf.last_scale)):
                got[key].append(v)
        got = {key: np.array(v) for key, v in got.items()}
    close(got["x"], ref["x"], "x")
    close(got["P"], ref["P"], "P")
    np.testing.assert_array_equal(np.isnan(got["nis"]), np.isnan(ref["nis"]))
    close(np.nan_to_num(got["nis"]), np.nan_to_num(ref["nis"]), "nis")
    np.testing.assert_array_equal(got["rej"], ref["rej"])
    close(got["scale"], ref["scale"], "scale")
    # the oracle exercised what the case is for
    assert np.any(np.isnan(ref["nis"])) and np.any(np.isnan(Z))
    if m.get("gate") is not None:
        assert 0 < ref["rej"].any(axis=1).sum() < N // 4
    if m.get("adapt"):
        assert np.any(ref["scale"] > 1.0) and np.any(ref["scale"] == 1.0)


def emitted(xs, P, Z, cols, mode, u):
    """``filter_angles``' output from the oracle's states: each estimate on the 2π branch
    of the last finite measurement of its column (as is before the first), the
    continuous state (``unwrap``), or wrapped into (-π, π] (``wrap``); 1σ from P."""
    est = xs[:, cols].copy()
    if mode == "wrap":
        est = wrap(est)
    elif mode == "branch":
        for j in range(len(cols)):
            last = math.nan
            for t in range(len(est)):
                if np.isfinite(Z[t, j]):
                    last = Z[t, j]
                if np.isfinite(last):
                    est[t, j] = last + wrap(est[t, j] - last)
    std = np.sqrt(np.clip(P[:, cols, cols], 0, None))
    return est * u, std * u


@pytest.mark.parametrize("name", ["scalar", "scalar gated", "two", "two, time-stamped",
                                  "two2 (cv + gyro)", "general (adaptive Q)"])
@pytest.mark.parametrize("mode", ["branch", "unwrap", "wrap"])
@pytest.mark.parametrize("degrees", [False, True])
def test_filter_angles_equals_the_numpy_filter(name, mode, degrees):
    """The angle batch of every structure (its own compiled entry point)."""
    params, _, _, s0, Z, dts, m = case(name, np.random.default_rng(CASES.index(name)))
    u = 180 / math.pi if degrees else 1.0
    k = 3
    kw = dict(x0=s0.x[::2] * u if params.timed else s0.x * u, degrees=degrees,
              unwrap=mode == "unwrap", wrap=mode == "wrap", return_std=True)
    if params.timed:
        s0 = KalmanState(s0.x, np.diag([R_PAPER, 30**2 * (math.pi / 180) ** 2] * k))
        kw.update(accel_psd=m["q"] * u**2, r=R_PAPER * u**2, p0=R_PAPER * u**2)
        if dts is None:
            kw.update(dt=DT)
        else:  # time stamps; the first interval is the median of t's (the initial state
            # that long before t[0], as filter_angles documents)
            kw.update(t=np.cumsum(dts))
            dts = np.r_[np.median(np.diff(kw["t"])), np.diff(kw["t"])]
        if params.k == 2 * k:
            kw.update(rates=Z[:, k:] * u, gyro_r=m["R"][k, k] * u**2)
        model = "cv"
    elif params.adapt:
        kw.update(adapt=params.adapt, window=params.adapt_window, alpha=params.adapt_alpha,
                  p0=P0_PAPER * u**2)
        model = "adaptive"
    else:
        kw.update(p0=P0_PAPER * u**2, gate=params.gate)
        model = "paper"
    ref = reference(m, s0.x, s0.P, Z, dts)
    cols = 2 * np.arange(k) if params.timed else np.arange(k)
    want, want_std = emitted(ref["x"], ref["P"], Z, cols, mode, u)
    est, std = filter_angles(Z[:, :k] * u, model=model, **kw)
    close(est, want, "estimates")
    close(std, want_std, "1σ")
    assert np.all(np.isfinite(est))
