"""Kalman filter (eqs. 24-30): steadyaim against FilterPy's predict()+update() loop.

Same data, same model, same run: the paper preset (Table 1, 3 angle states,
Φ = H = I) over 10^5 steps of 3-axis data, the per-axis constant-velocity model
(6 states, 3 measurements) with and without gyro rates, the NIS gate, the
general kernel (the paper preset on its full 3x3 matrices, ``decompose=False``),
one ``step()`` at a time, and the RTS smoother against FilterPy's
``rts_smoother``. FilterPy runs its plain loop without storing histories (its
cheapest use), steadyaim's batch returns the full x and P histories. Results
are checked to agree to 1e-12 before timing.

Goals (issue 3): paper batch >= 500x FilterPy, single step() <= 5 µs, cv batch
>= 100x FilterPy on the same cv model. Issue 16.6: ``filter_angles(z,
model="paper", x0=x0, degrees=True)`` on 10^5 x 3 samples >= 500x FilterPy end to
end and <= 1.5x the bare kernel (the compiled batch called directly with
preallocated x and P histories; the two timed in interleaved rounds, the ratio
the median of the per-round ratios); the general (non-decomposed) kernel's
figure is reported next to the decomposed one. Time-stamped cv input (issue 16.3) is timed
against FilterPy with a per-step F(dt), Q(dt).
"""

from __future__ import annotations

import math
import time

import numpy as np
from _timing import median_time, row
from filterpy.kalman import KalmanFilter as FPKalmanFilter

from steadyaim.estimation.kalman import (
    KalmanFilter,
    KalmanState,
    cv_params,
    filter_angles,
    paper_params,
    paper_state,
    rts_smooth,
)

DT = 0.01


def _filterpy(params, state):
    f = FPKalmanFilter(dim_x=params.n, dim_z=params.k)
    f.x = state.x.copy().reshape(-1, 1)
    f.P = state.P.copy()
    f.F = params.Phi.copy()
    f.Q = params.Qd.copy()
    f.H = params.H.copy()
    f.R = params.R.copy()
    return f


def _fp_loop(params, state, Z, store=False):
    f = _filterpy(params, state)
    xs = []
    for z in Z:
        f.predict()
        f.update(z)
        if store:
            xs.append(f.x[:, 0].copy())
    return np.array(xs) if store else None


def _data(N, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    truth = np.radians(np.array([120.0, 60.0, 80.0])) + 0.02 * np.sin(2 * np.pi * 0.2 * t)[:, None]
    return truth + rng.normal(0, math.radians(0.3), (N, 3))


def _bare(params, state, Z, decompose=True):
    """The compiled batch of ``KalmanFilter.run`` called directly, outputs preallocated."""
    kf = KalmanFilter(params, state, decompose=decompose)
    lay = kf.layout
    N = Z.shape[0]
    X = np.empty((N, params.n))
    Pb = np.empty((N, lay.nb * lay.b * lay.b))
    nis = np.empty(N)
    e, r0 = np.zeros(0), np.zeros((0, params.k), dtype=bool)
    args = (lay.cf, lay.ci, kf._sf, kf._si, np.ascontiguousarray(Z), e, (X, Pb, nis, r0, e))
    return lambda: lay.run_kernel(*args)


def _rounds(fns: dict, repeat: int) -> dict:
    """Times of each function over ``repeat`` interleaved rounds (one call of each per
    round, after one warm-up call): a load that drifts during the run hits all alike."""
    for f in fns.values():
        f()
    out: dict = {k: [] for k in fns}
    for _ in range(repeat):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            out[k].append(time.perf_counter() - t0)
    return {k: np.array(v) for k, v in out.items()}


def _fp_timed(params, state, Z, dts):
    """FilterPy with F(dt), Q(dt) built per step (the cv model's closed form)."""
    f = _filterpy(params, state)
    F = np.eye(params.n)
    Q = np.zeros((params.n, params.n))
    q = params.accel_psd
    for z, dt in zip(Z, dts):
        for i in range(params.n // 2):
            a = 2 * i
            F[a, a + 1] = dt
            Q[a:a + 2, a:a + 2] = q[i] * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        f.predict(F=F, Q=Q)
        f.update(z)


def run(quick: bool) -> list[dict]:
    rows: list[dict] = []
    rep = 3 if quick else 11
    rep_fp = 1 if quick else 3
    N = 10**5
    Z = _data(N)
    paper = paper_params()
    s_paper = paper_state([120.2, 60.1, 80.0], degrees=True)
    cv = cv_params(DT, accel_psd=math.radians(1.0) ** 2 * 1e3, r=math.radians(0.3) ** 2)
    s_cv = KalmanState(np.concatenate([[a, 0.0] for a in Z[0]]),
                       np.diag([cv.R[0, 0], math.radians(30) ** 2] * 3))
    gated = paper_params(gate=1e6)

    # correctness first (1e-12), on the first 2000 rows
    for params, state in ((paper, s_paper), (cv, s_cv), (gated, s_paper)):
        a = KalmanFilter(params, state).run(Z[:2000]).x
        b = _fp_loop(params, state, Z[:2000], store=True)
        assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(b).max()), "disagrees with FilterPy"

    def batch(params, state, Zs, decompose=True):
        kf = KalmanFilter(params, state, decompose=decompose)
        return lambda: kf.run(Zs)  # the state advances; the work per call is the same

    # --- paper preset, 10^5 steps
    t_fp = median_time(lambda: _fp_loop(paper, s_paper, Z), repeat=rep_fp, warmup=0)
    t_sa = median_time(batch(paper, s_paper, Z), repeat=rep)
    rows.append(row(f"FilterPy predict()+update() loop, paper preset, N={N}", t_fp, n=N))
    rows.append(row(f"steadyaim KalmanFilter.run, paper preset, N={N}", t_sa, n=N,
                    x_filterpy=t_fp / t_sa))
    fp_step = t_fp / N
    # other sizes (per-call overhead and throughput)
    for n in (1000, 10**6):
        Zn = Z[:n] if n <= N else _data(n, seed=1)
        t = median_time(batch(paper, s_paper, Zn), repeat=rep, number=20 if n == 1000 else 1)
        rows.append(row(f"steadyaim KalmanFilter.run, paper preset, N={n}", t, n=n,
                        x_filterpy=fp_step * n / t))

    # --- filter_angles end to end (issue 16.6) against FilterPy and the bare kernel
    Zdeg = np.degrees(Z)
    x0 = [120.2, 60.1, 80.0]
    est = filter_angles(Zdeg, model="paper", x0=x0, degrees=True)
    ref = np.degrees(KalmanFilter(paper, s_paper).run(Z).x)
    assert np.abs(est - ref).max() < 1e-9, "filter_angles disagrees with KalmanFilter.run"
    # interleaved rounds (a load that drifts hits both); ratio: median of per-round ratios
    r = _rounds({"bare": _bare(paper, s_paper, Z),
                 "fa": lambda: filter_angles(Zdeg, model="paper", x0=x0, degrees=True)},
                max(rep, 21))
    t_bare, t_fa = float(np.median(r["bare"])), float(np.median(r["fa"]))
    rows.append(row(f"steadyaim bare kernel (decomposed, scalar), paper preset, N={N}", t_bare,
                    n=N, x_filterpy=t_fp / t_bare))
    q25, q50, q75 = (float(q) for q in np.percentile(r["fa"] / r["bare"], [25, 50, 75]))
    rows.append(row(f"steadyaim filter_angles(degrees=True), paper preset, N={N}", t_fa, n=N,
                    x_filterpy=t_fp / t_fa, x_bare_kernel=q50, x_bare_kernel_q25=q25,
                    x_bare_kernel_q75=q75))
    t_bare_g = median_time(_bare(paper, s_paper, Z, decompose=False), repeat=rep)
    rows.append(row(f"steadyaim bare kernel (general 3x3, not decomposed), paper, N={N}",
                    t_bare_g, n=N, x_filterpy=t_fp / t_bare_g))

    # --- with an NIS gate (scalar kernel), and the general kernel on the full 3x3 matrices
    t_g = median_time(batch(gated, s_paper, Z), repeat=rep)
    rows.append(row(f"steadyaim KalmanFilter.run, paper preset + NIS gate, N={N}", t_g, n=N,
                    x_filterpy=t_fp / t_g))
    t_gen = median_time(batch(paper, s_paper, Z, decompose=False), repeat=rep)
    rows.append(row(f"steadyaim run, paper preset, general 3x3 kernel, N={N}", t_gen, n=N,
                    x_filterpy=t_fp / t_gen))

    # --- constant-velocity model, 6 states, same data
    t_fpcv = median_time(lambda: _fp_loop(cv, s_cv, Z), repeat=rep_fp, warmup=0)
    t_cv = median_time(batch(cv, s_cv, Z), repeat=rep)
    rows.append(row(f"FilterPy predict()+update() loop, cv model, N={N}", t_fpcv, n=N))
    rows.append(row(f"steadyaim KalmanFilter.run, cv model, N={N}", t_cv, n=N,
                    x_filterpy=t_fpcv / t_cv))

    # --- cv model with time stamps (irregular sampling: Φ(dt), Q(dt) per step)
    dts = np.random.default_rng(4).uniform(0.5, 1.5, N) * DT
    a = KalmanFilter(cv, s_cv).run(Z[:2000], dt=dts[:2000]).x
    f = _filterpy(cv, s_cv)
    b = []
    for z, d in zip(Z[:2000], dts[:2000]):
        F = np.kron(np.eye(3), [[1.0, d], [0.0, 1.0]])
        f.predict(F=F, Q=np.kron(np.diag(cv.accel_psd),
                                 [[d**3 / 3, d**2 / 2], [d**2 / 2, d]]))
        f.update(z)
        b.append(f.x[:, 0].copy())
    assert np.abs(a - np.array(b)).max() <= 1e-12 * 10, "time-stamped cv disagrees with FilterPy"
    n_fp = N // 10
    t_fpt = median_time(lambda: _fp_timed(cv, s_cv, Z[:n_fp], dts[:n_fp]), repeat=rep_fp,
                        warmup=0) * 10
    t_cvt = median_time(lambda: KalmanFilter(cv, s_cv).run(Z, dt=dts), repeat=rep)
    rows.append(row(f"FilterPy per-step F(dt), Q(dt), cv model, N={n_fp} (x10)", t_fpt, n=N))
    rows.append(row(f"steadyaim KalmanFilter.run(Z, dt=dts), cv model, N={N}", t_cvt, n=N,
                    x_filterpy=t_fpt / t_cvt))

    # --- cv model with gyro rates (6 states, 6 measurements)
    cvg = cv_params(DT, accel_psd=math.radians(1.0) ** 2 * 1e3, r=math.radians(0.3) ** 2,
                    gyro_r=math.radians(0.5) ** 2)
    Zg = np.concatenate([Z, np.random.default_rng(3).normal(0, math.radians(0.5), Z.shape)],
                        axis=1)
    a = KalmanFilter(cvg, s_cv).run(Zg[:2000]).x
    assert np.abs(a - _fp_loop(cvg, s_cv, Zg[:2000], store=True)).max() <= 1e-12 * 10
    t_fpg = median_time(lambda: _fp_loop(cvg, s_cv, Zg), repeat=rep_fp, warmup=0)
    t_cvg = median_time(batch(cvg, s_cv, Zg), repeat=rep)
    rows.append(row(f"FilterPy predict()+update() loop, cv + gyro, N={N}", t_fpg, n=N))
    rows.append(row(f"steadyaim KalmanFilter.run, cv + gyro, N={N}", t_cvg, n=N,
                    x_filterpy=t_fpg / t_cvg))

    # --- one step at a time
    z0 = Z[100].copy()
    zg0 = Zg[100].copy()
    for name, params, state, fp_t, dec in (
        ("paper preset", paper, s_paper, fp_step, True),
        ("paper preset + NIS gate", gated, s_paper, fp_step, True),
        ("cv model", cv, s_cv, t_fpcv / N, True),
        ("cv + gyro", cvg, s_cv, t_fpg / N, True),
        ("paper preset, general 3x3 kernel", paper, s_paper, fp_step, False),
    ):
        kf = KalmanFilter(params, state, decompose=dec)
        zz = zg0 if params.k == 6 else z0
        kf.step(zz)
        t1 = median_time(lambda kf=kf, zz=zz: kf.step(zz), repeat=rep, number=20000)
        rows.append(row(f"steadyaim KalmanFilter.step, {name}", t1, per="step",
                        x_filterpy=fp_t / t1))

    # --- RTS smoother, cv model, 10^4 steps
    n_s = 10**4
    res = KalmanFilter(cv, s_cv).run(Z[:n_s])
    f = _filterpy(cv, s_cv)
    Xs3, Ps = res.x[:, :, None].copy(), res.P.copy()
    xr = f.rts_smoother(Xs3, Ps)[0][:, :, 0]
    assert np.abs(rts_smooth(cv, res)[0] - xr).max() < 1e-12
    t_fr = median_time(lambda: f.rts_smoother(Xs3, Ps), repeat=rep_fp)
    t_sr = median_time(lambda: rts_smooth(cv, res), repeat=rep)
    rows.append(row(f"FilterPy rts_smoother, cv model, N={n_s}", t_fr, n=n_s))
    rows.append(row(f"steadyaim rts_smooth, cv model, N={n_s}", t_sr, n=n_s,
                    x_filterpy=t_fr / t_sr))
    return rows
