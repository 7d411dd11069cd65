r"""Per-sample pointing uncertainty on simulated flights, and what it is checked against.

:func:`error_terms` turns a scenario's sensor model and the attitude filter into the
inputs of :func:`steadyaim.geometry.uncertainty.pointing_covariance` (the filter's model
mismatch per channel, misalignment, mount and position σ, uncompensated latency: see
docs/simulation.md#pointing-uncertainty-steadyaimgeometryuncertainty-steadyaimanalysisuncertainty).
:func:`open_loop_uncertainty` and :func:`closed_loop_uncertainty` return the true 2-D pointing
error of a flight next to its predicted covariance, the pair the coverage tests compare.
"""

from __future__ import annotations

import math

import numpy as np

from steadyaim.analysis.closed_loop import (
    _aim_series,
    assumed_mount,
    compensated_attitude,
    default_kalman,
    known_target,
    simulate_closed_loop,
)
from steadyaim.analysis.reproduce import boresight_geo
from steadyaim.geometry.aiming import aim
from steadyaim.geometry.rotations import euler_from_matrix
from steadyaim.geometry.uncertainty import (
    PointingUncertainty,
    _summarise,
    body_rotation_jacobian,
    pointing_covariance,
    pointing_error_vector,
    sky_axes,
)

__all__ = ["error_terms", "open_loop_uncertainty", "filter_inputs", "replay_uncertainty",
           "process_calibration", "uncertainty_summary", "closed_loop_uncertainty",
           "uncertainty_mount"]


_TERMS_CACHE: dict = {}


def error_terms(scenario, params, dt: float, *, latency_compensation: bool = True,
                attitude=None) -> dict:
    """Inputs of :func:`pointing_covariance` besides the filter ``P`` (see module doc).

    Parameters
    ----------
    scenario : steadyaim.sim.Scenario
    params : KalmanParams
        The constant-velocity filter with gyro Euler rates (``k = 6``: angles then
        rates) or angles only (``k = 3``).
    dt : float
        Filter step, s.
    latency_compensation : bool
    attitude : array_like, shape (3,), optional
        Where to evaluate ``B`` (default the scenario's nominal attitude).
    """
    from steadyaim.estimation.coloured import excess_covariance

    m = scenario.error_model
    att = np.asarray(scenario.attitude if attitude is None else attitude, dtype=float)
    key = (m, tuple(att), float(dt), bool(latency_compensation), params.Phi.tobytes(),
           params.H.tobytes(), params.Q.tobytes(), params.R.tobytes())
    hit = _TERMS_CACHE.get(key)
    if hit is not None:
        return hit
    Binv = np.linalg.inv(body_rotation_jacobian(att))
    BB = Binv @ Binv.T  # isotropic body-rate noise -> Euler-rate covariance
    k = np.asarray(params.H).shape[0]
    ang, _ = _state_index(params)
    W = np.zeros((k, k))
    gm: list = []
    wa = np.asarray(m.attitude_white_std) ** 2
    ga = np.asarray(m.attitude_gm_std) ** 2
    taus = np.asarray(m.attitude_gm_tau, dtype=float)
    W[:3, :3] = np.diag(wa + np.where(taus == 0.0, ga, 0.0))
    for tau in sorted(set(taus[(taus > 0) & (ga > 0)].tolist())):
        G = np.zeros((k, k))
        sel = (taus == tau) & (ga > 0)
        G[:3, :3] = np.diag(np.where(sel, ga, 0.0))
        gm.append((G, tau, dt))
    if k == 6:
        wg = m.gyro_sample_std(1.0 / dt) ** 2
        gb = m.gyro_bias_std**2
        tb = float(m.gyro_bias_tau)
        W[3:, 3:] = (wg + (gb if tb == 0.0 else 0.0)) * BB
        if gb and tb > 0:
            G = np.zeros((k, k))
            G[3:, 3:] = gb * BB
            gm.append((G, tb, dt))
    X = excess_covariance(params, W, gm)
    lat = 0.0
    if not latency_compensation:
        mean = m.attitude_latency + m.attitude_latency_jitter / 2
        lat = math.sqrt(mean**2 + m.attitude_latency_jitter**2 / 12.0)
    out = {
        "attitude_excess_cov": X[np.ix_(ang, ang)],
        "body_cov": np.diag(np.asarray(m.attitude_misalignment_std) ** 2),
        "mount_cov": np.diag(np.asarray(m.mount_knowledge_std) ** 2),
        "position_cov": np.diag(np.asarray(m.position_std) ** 2),
        "target_range": float(m.target_range),
        "latency_std": lat,
    }
    if len(_TERMS_CACHE) > 64:
        _TERMS_CACHE.clear()
    _TERMS_CACHE[key] = out
    return out


def filter_inputs(flight, *, latency_compensation: bool = True, rate_attitude=None
                  ) -> np.ndarray:
    """(N, 6) measurements of the cv+gyro filter: INS angles and the gyro's Euler rates,
    the gyro taken at the attitude samples' validity time when compensating latency.

    ``rate_attitude`` (N, 3): the attitude the body rates are turned into Euler rates
    with (default the INS angles themselves; their 0.3° error then leaks into the rate
    channel, correlated with the angle channel, which no filter model here describes).
    """
    from steadyaim.control.stepper import euler_rates_zxy

    g = flight.gyro_body
    ta = getattr(flight, "attitude_time", None)
    tg = getattr(flight, "gyro_time", None)
    if latency_compensation and ta is not None and tg is not None and np.any(ta != tg):
        g = np.stack([np.interp(ta, tg, g[:, j]) for j in range(3)], axis=-1)
    ra = flight.attitude_ins if rate_attitude is None else rate_attitude
    return np.concatenate([flight.attitude_ins, euler_rates_zxy(ra, g)], axis=1)


def _state_index(params):
    """State indices of the three angles of ``params`` and, for a (angle, rate) state of 6,
    of their rates (else None)."""
    ang = [int(np.flatnonzero(np.asarray(params.H)[i])[0]) for i in range(3)]
    if params.n != 6:
        return ang, None
    return ang, [int([j for j in np.flatnonzero(np.asarray(params.Phi)[a]) if j != a][0])
                 for a in ang]


def _filter_run(flight, p, *, latency_compensation: bool, stop=None, prediction: bool = True):
    """The batch cv(+gyro) filter over ``flight``'s samples ``[:stop]``, from its first
    measurement. With gyro rates (k = 6) and ``prediction``, a causal second pass: the
    Euler rates from the filter's prediction for each sample (previous estimate advanced by
    its rates; known before the sample arrives), not from the noisy INS angles of it."""
    from steadyaim.estimation.kalman import KalmanFilter, KalmanState

    Hp = np.linalg.pinv(p.H)

    def run(Z):
        return KalmanFilter(p, KalmanState(Hp @ Z[0], Hp @ p.R @ Hp.T)).run(Z)

    res = run(filter_inputs(flight, latency_compensation=latency_compensation)[:stop])
    if p.k != 6 or not prediction:
        return res
    ang, rt = _state_index(p)
    xp = res.x[:, ang] + res.x[:, rt] * flight.dt
    prev = np.vstack([res.x[:1, ang], xp[:-1], np.zeros((len(flight) - xp.shape[0], 3))])
    return run(filter_inputs(flight, latency_compensation=latency_compensation,
                             rate_attitude=prev)[:stop])


def _motion_share(flight, p, ang, process: str) -> np.ndarray:
    """The angle block of :func:`process_calibration` (``process="calibrated"``) or zeros
    (``"model"``: the filter's ``Q`` kept)."""
    if process == "calibrated":
        return process_calibration(flight.scenario, p, flight.dt)[np.ix_(ang, ang)]
    if process != "model":
        raise ValueError(f"process must be 'calibrated' or 'model'; got {process!r}")
    return np.zeros((3, 3))


def _known_mount_angles(flight) -> np.ndarray:
    """The zxy angles (rad) of the mount the aiming assumes."""
    return np.array(euler_from_matrix(assumed_mount(flight), sequence="zxy"), dtype=float)


_PROCESS_CACHE: dict = {}

#: Seeds of the calibration flights of :func:`process_calibration` (disjoint from the
#: small seeds tests and CLI runs use).
CALIBRATION_SEEDS = tuple(range(10**6, 10**6 + 4))


def process_calibration(scenario, params, dt: float, *, seeds=CALIBRATION_SEEDS) -> np.ndarray:
    """(n, n) share of the filter error that the *motion* causes, for ``scenario``'s flights.

    The steady-state error obeys ``e_k = A e_{k−1} − (I − KH) w_k + K v_k``; driving the
    first part with the true unpredicted increments ``w`` (``x_k − Φ x_{k−1}`` of the
    true angles and Euler rates, time-correlated as the motion is) of calibration flights gives the
    covariance of the motion-driven error over their aiming windows. Returned as the
    excess over the filter's modelled share ``Lyap(A, (I−KH) ΓQΓᵀ (I−KH)ᵀ)``: this is the
    scenario's motion model, calibrated on flights other than the ones it is used on.
    """
    from scipy.linalg import solve_discrete_lyapunov

    from steadyaim.estimation.coloured import closed_loop_matrices
    from steadyaim.sim.flight import simulate_flight

    key = (repr(scenario), params.Phi.tobytes(), params.H.tobytes(), params.Q.tobytes(),
           params.R.tobytes(), float(dt), tuple(seeds))
    hit = _PROCESS_CACHE.get(key)
    if hit is not None:
        return hit
    A, K = closed_loop_matrices(params)
    IKH = np.eye(params.n) - K @ np.asarray(params.H)
    Es = []
    for sd in seeds:
        fl = simulate_flight(scenario, seed=int(sd))
        w = _true_increments(fl, params) @ IKH.T
        e = np.zeros(params.n)
        E = np.empty_like(w)
        for k in range(w.shape[0]):
            e = A @ e - w[k]
            E[k] = e
        Es.append(E[fl.window_start:])
    E = np.concatenate(Es)
    emp = E.T @ E / E.shape[0]
    model = solve_discrete_lyapunov(A, IKH @ np.asarray(params.Qd) @ IKH.T)
    out = 0.5 * (emp + emp.T) - 0.5 * (model + model.T)
    if len(_PROCESS_CACHE) > 32:
        _PROCESS_CACHE.clear()
    _PROCESS_CACHE[key] = out
    return out


def _true_increments(flight, params) -> np.ndarray:
    from steadyaim.control.stepper import euler_rates_zxy

    ang, rate_idx = _state_index(params)
    x = np.zeros((len(flight), params.n))
    x[:, ang] = flight.attitude_true
    if rate_idx is not None:
        x[:, rate_idx] = euler_rates_zxy(flight.attitude_true, flight.rates_body_true)
    return x[1:] - x[:-1] @ np.asarray(params.Phi).T


def open_loop_uncertainty(flight, *, latency_compensation: bool = True, kalman=None,
                          mount_std=None, process: str = "calibrated") -> dict:
    """cv+gyro filter → latency compensation → eqs. 14-19 → ideal servo on ``flight``.

    ``process``: ``"calibrated"`` replaces the filter's modelled process-noise share of
    ``P`` by the scenario's motion-driven share (:func:`process_calibration`, from four
    other flights of the scenario); ``"model"`` keeps the filter's ``Q`` (what a system
    without such a calibration has: conservative when ``Q`` over-models the motion, as
    the default ``accel_psd`` does for the shipped scenarios).

    Returns
    -------
    dict
        ``error`` (N, 2) true pointing error along (e_az, e_el), rad; ``uncertainty``
        (:class:`PointingUncertainty`); ``attitude`` (N, 3) the aimed attitude;
        ``terms`` (:func:`error_terms`); ``window`` slice.
    """
    p = default_kalman(flight) if kalman is None else kalman
    ang, _ = _state_index(p)
    res = _filter_run(flight, p, latency_compensation=latency_compensation)
    rate = [int(np.flatnonzero(p.H[3 + i])[0]) for i in range(3)] if p.k == 6 else None
    x = res.x[:, ang]
    x = compensated_attitude(flight, x, latency_compensation=latency_compensation)
    az, el = _aim_series(flight, x)
    e = pointing_error_vector(boresight_geo(flight, np.stack([az, el], -1)),
                              (flight.target_azimuth, flight.target_pitch))
    terms = error_terms(flight.scenario, p, flight.dt, latency_compensation=latency_compensation)
    P = res.P[:, ang][:, :, ang] + terms["attitude_excess_cov"]
    P = P + _motion_share(flight, p, ang, process)
    mcov = (terms["mount_cov"] if mount_std is None
            else np.diag(np.asarray(mount_std, dtype=float) ** 2))
    rates = res.x[:, rate] if rate is not None else None
    taz, tel = known_target(flight)
    u: PointingUncertainty = pointing_covariance(
        x, target=(taz, tel), mount=_known_mount_angles(flight), attitude_cov=P,
        body_cov=terms["body_cov"], mount_cov=mcov if np.any(mcov) else None,
        attitude_rates=rates, latency_std=terms["latency_std"],
        position_cov=terms["position_cov"], target_range=terms["target_range"])
    return {"error": e, "uncertainty": u, "attitude": x, "terms": terms,
            "window": flight.window}


def replay_uncertainty(result, *, attitude_std, mount=(0.0, 0.0, 0.0), mount_std=None,
                       position_std=None, latency_std: float = 0.0,
                       sequence: str = "zxy") -> PointingUncertainty:
    """Per-row 1σ pointing uncertainty of a replay (:func:`steadyaim.analysis.replay.replay`).

    A log carries no attitude covariance, so the INS's 1σ is given: ``attitude_std``
    ((3,) or (N, 3), rad, per Euler angle of ``sequence``, ``"zxy"`` or its identical
    ``"ned-zyx"``). ``mount`` / ``mount_std`` (rad, zxy; ``MOUNT.toml`` angles and std),
    ``position_std`` ((3,) m, ENU) at the replay's per-row ``range_m``, and
    ``latency_std`` (s, with the attitude rates by finite differences of the log's
    angles). Rows that are not ``valid`` are NaN.
    """
    if sequence not in ("zxy", "ned-zyx"):
        raise ValueError(f"sequence must be 'zxy' or 'ned-zyx' for the uncertainty; got "
                         f"{sequence!r}")
    v = np.asarray(result.valid, dtype=bool)
    n = v.shape[0]
    att = np.stack([result.body_yaw, result.body_pitch, result.body_roll], axis=-1)
    sd = np.broadcast_to(np.asarray(attitude_std, dtype=float), (n, 3))
    cov = np.full((n, 2, 2), np.nan)
    idx = np.flatnonzero(v & np.all(np.isfinite(att), axis=1))
    if idx.size:
        a = att[idx]
        P = np.zeros((idx.size, 3, 3))
        P[:, [0, 1, 2], [0, 1, 2]] = sd[idx] ** 2
        rates = None
        if latency_std:
            t = np.asarray(result.time, dtype=float)
            rates = np.gradient(np.unwrap(att, axis=0), t, axis=0)[idx]
        m = np.asarray(mount, dtype=float)
        mcov = None if mount_std is None else np.diag(np.asarray(mount_std, dtype=float) ** 2)
        rng = np.asarray(result.range_m, dtype=float)[idx]
        # position σ scales with 1/range: evaluate per row
        base = pointing_covariance(a, target=(result.target_azimuth[idx],
                                              result.target_pitch[idx]), mount=m,
                                   attitude_cov=P, mount_cov=mcov, attitude_rates=rates,
                                   latency_std=latency_std)
        out = base.cov.copy()
        if position_std is not None:
            E = sky_axes(result.target_azimuth[idx], result.target_pitch[idx])
            Pp = np.diag(np.asarray(position_std, dtype=float) ** 2)
            G = np.swapaxes(E, -1, -2) / rng[:, None, None]
            out = out + G @ Pp @ np.swapaxes(G, -1, -2)
        cov[idx] = out
    good = np.all(np.isfinite(cov.reshape(n, -1)), axis=1)
    safe = np.where(good[:, None, None], cov, 0.0)
    u = _summarise(safe)
    nanify = [np.where(good, x, np.nan) for x in u[1:]]
    return PointingUncertainty(cov, *nanify)


def uncertainty_summary(u: PointingUncertainty) -> dict:
    """Statistics over the finite rows of a per-row :class:`PointingUncertainty`, mrad.

    ``rows`` (with a finite 1σ), ``sigma_mrad`` as ``{rms, median, p95, max}`` and the RMS
    of ``sigma_az_mrad``, ``sigma_el_mrad``, ``major_mrad``, ``minor_mrad``; None values
    when no row is finite.
    """
    ok = np.isfinite(u.sigma)
    out: dict = {"rows": int(ok.sum())}
    if not ok.any():
        out.update(sigma_mrad=None, sigma_az_mrad=None, sigma_el_mrad=None, major_mrad=None,
                   minor_mrad=None)
        return out
    s = u.sigma[ok] * 1e3
    out["sigma_mrad"] = {"rms": float(np.sqrt(np.mean(s ** 2))), "median": float(np.median(s)),
                         "p95": float(np.percentile(s, 95)), "max": float(s.max())}
    for key, x in (("sigma_az_mrad", u.sigma_az), ("sigma_el_mrad", u.sigma_el),
                   ("major_mrad", u.major), ("minor_mrad", u.minor)):
        out[key] = float(np.sqrt(np.mean((x[ok] * 1e3) ** 2)))
    return out


def uncertainty_mount(spec):
    """``(mount, mount_std)`` of a MOUNT.toml record as :func:`replay_uncertainty` takes them.

    ``spec`` is a :class:`~steadyaim.geometry.mount_spec.MountSpec`. Its angles (rad) when
    its sequence is ``"zxy"`` or ``"ned-zyx"`` (the same numbers), else its
    ``C_turntable_from_body`` matrix; its 1σ (rad, or None), which
    :func:`replay_uncertainty` reads as zxy angles: a 1σ given in another sequence is a
    ``ValueError``.

    Examples
    --------
    >>> from steadyaim.geometry.mount_spec import MountSpec
    >>> m, sd = uncertainty_mount(MountSpec(0.01, -0.02, 0.0, sequence="ned-zyx", std=(1e-3,) * 3))
    >>> m.tolist(), sd
    ([0.01, -0.02, 0.0], (0.001, 0.001, 0.001))
    >>> uncertainty_mount(MountSpec(0.01, -0.02, 0.0, sequence="paper"))[0].shape
    (3, 3)
    """
    from steadyaim.conventions import sequence_code
    from steadyaim.geometry.rotations import mount_matrix

    zxy = sequence_code(spec.sequence) == sequence_code("zxy")
    if spec.std is not None and not zxy:
        raise ValueError(f"its std is in sequence {spec.sequence}; the uncertainty needs zxy")
    mount = (np.asarray(spec.angles, dtype=float) if zxy
             else mount_matrix(spec.angles, sequence=spec.sequence))
    return mount, None if spec.std is None else tuple(float(x) for x in spec.std)


def closed_loop_uncertainty(flight, samples, *, start: int = 0, process: str = "calibrated",
                            latency_compensation: bool = True, servo_std=0.0,
                            warm_start: bool = True, euler_rates_from: str = "prediction",
                            control_lag: bool = True, **closed_loop_kw) -> dict:
    """The closed loop (:func:`~steadyaim.analysis.closed_loop.simulate_closed_loop`) on
    ``flight`` from sample ``start`` on (the flight cut there), with the stepper's own
    :meth:`~steadyaim.control.stepper.StabilizationStepper.pointing_uncertainty` read at
    flight ``samples`` (indices > ``start``) next to the true 2-D pointing error there.

    The stepper gets :func:`error_terms` and, with ``process="calibrated"``, the motion
    share of :func:`process_calibration`, as :func:`open_loop_uncertainty` does.
    ``servo_std``: the servo's tracking 1σ (rad, scalar or per sky axis), or
    ``"measured"`` (the RMS of the stepper's reference against the encoders after a 0.2 s
    start-up). ``control_lag`` adds one control period to the latency term;
    ``euler_rates_from`` is the stepper's; ``warm_start`` continues the stepper's filter
    from the state the batch filter reaches over samples ``0..start``. See
    docs/simulation.md#in-the-closed-loop-the-steppers-own-estimate.

    Returns
    -------
    dict
        ``error`` (M, 2) rad along (e_az, e_el); ``uncertainty``
        (:class:`PointingUncertainty`, M rows); ``samples`` (M,) flight indices;
        ``attitude`` (M, 3) the stepper's estimate there; ``error_ideal_servo`` (M, 2) the
        error of that estimate through an ideal servo (so ``error − error_ideal_servo`` is
        the servo's tracking error).
    """
    import dataclasses

    samples = np.asarray(samples, dtype=int)
    if samples.ndim != 1 or samples.size == 0 or samples.min() <= start \
            or samples.max() >= len(flight):
        raise ValueError(f"samples must be flight indices in ({start}, {len(flight)}); got "
                         f"{samples.min()}..{samples.max()}")
    n = len(flight)
    cut = {}
    for f in dataclasses.fields(flight):
        v = getattr(flight, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            cut[f.name] = v[start:]
    sub = dataclasses.replace(flight, window_start=0, **cut)
    p = default_kalman(flight)
    ang, _ = _state_index(p)
    terms = error_terms(flight.scenario, p, flight.dt,
                        latency_compensation=latency_compensation)
    X = terms["attitude_excess_cov"] + _motion_share(flight, p, ang, process)
    m_angles = _known_mount_angles(flight)
    mcov = terms["mount_cov"]
    taz, tel = (np.broadcast_to(x, (len(sub),)) for x in known_target(sub))
    settle = int(round(0.2 / flight.dt))  # the servo's start-up transient is not tracking
    lat = terms["latency_std"]
    if control_lag:  # the joints at t_k follow the command of the step before (t_k − h)
        rate = closed_loop_kw.get("control_rate_hz", 1000.0)
        h = flight.dt / max(1, int(round(rate * flight.dt)))
        lat = math.sqrt(lat**2 + h**2)
    want = {int(k) - start for k in samples}
    got: dict = {}
    att_at: dict = {}
    warm = None
    if warm_start and start > 0:
        from steadyaim.estimation.kalman import KalmanState

        r0 = _filter_run(flight, p, latency_compensation=latency_compensation, stop=start + 1,
                         prediction=euler_rates_from == "prediction")  # as the stepper does
        warm = KalmanState(r0.x[-1].copy(), r0.P[-1].copy())

    track = [0.0, 0.0, 0]

    def hook(k, stepper, joints):
        if k == 1 and warm is not None:
            stepper.restore(dataclasses.replace(stepper.state, kalman=warm))
        if servo_std == "measured" and k > settle:
            # the servo's following error as the stepper sees it: its last reference
            # against the encoders, on the sky axes (azimuth × cos pitch, pitch)
            ref = stepper.command
            da = math.remainder(float(ref.azimuth_ref) - float(joints[0]), math.tau)
            track[0] += (da * math.cos(float(joints[1]))) ** 2
            track[1] += (float(ref.pitch_ref) - float(joints[1])) ** 2
            track[2] += 1
        if k in want:
            sstd = servo_std
            if servo_std == "measured":
                sstd = (np.sqrt(np.array(track[:2]) / track[2]) if track[2]
                        else np.zeros(2))
            got[k] = stepper.pointing_uncertainty(
                (float(taz[k]), float(tel[k])), attitude_excess_cov=X, body_cov=terms["body_cov"],
                mount_angles=m_angles, mount_cov=mcov if np.any(mcov) else None,
                position_cov=terms["position_cov"],
                target_range=terms["target_range"], latency_std=lat,
                servo_std=sstd).cov[0]
            att_at[k] = stepper.attitude

    res = simulate_closed_loop(sub, kalman=p, on_sample=hook,
                               latency_compensation=latency_compensation,
                               euler_rates_from=euler_rates_from, **closed_loop_kw)
    idx = samples - start
    q = np.stack([res.azimuth[idx], res.pitch[idx]], axis=-1)
    target = (flight.target_azimuth, flight.target_pitch)
    e = pointing_error_vector(boresight_geo(sub, q, rows=idx), target)
    u = _summarise(np.stack([got[int(k)] for k in idx]))
    att = np.stack([att_at[int(k)] for k in idx])
    # the same estimate through an ideal servo: what the servo's tracking adds is the rest
    a, b = aim(att[:, 0], att[:, 1], att[:, 2], taz[idx], tel[idx], mount=assumed_mount(flight),
               sequence="zxy")[:2]
    e_ideal = pointing_error_vector(
        boresight_geo(sub, np.stack([np.asarray(a), np.asarray(b)], -1), rows=idx), target)
    return {"error": e, "uncertainty": u, "samples": samples, "attitude": att,
            "error_ideal_servo": e_ideal}
