r"""Closed-loop stabilisation on a simulated flight, and the pipelines it is compared with.

:data:`PIPELINES`: ``no_stabilization`` (joints held at the undisturbed command),
``paper_open_loop`` (the paper's filter on the INS angles, eqs. 14-19, an ideal servo) and
``closed_loop`` (:class:`~steadyaim.control.stepper.StabilizationStepper` driving
:class:`~steadyaim.control.plant.GimbalPlant`); :func:`sensor_floor` is the reference of the
raw INS angles through an ideal servo. Each aims with the mount it *assumes* (``mount=``,
default the true one); the line-of-sight error, the angle between the boresight
``C_body_from_geo_trueᵀ L3ᵀ b_T(q)`` and the target line of sight over the aiming window,
is always measured on the true attitude and mount. See
docs/stabilization.md#pipelines-compared-by-steadyaim-stabilize.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from steadyaim.analysis._progress import Progress, check_progress
from steadyaim.analysis.reproduce import _stats, assumed_mount
from steadyaim.control.controller import ControllerParams
from steadyaim.control.plant import GimbalParams, GimbalPlant
from steadyaim.control.stepper import StabilizationStepper
from steadyaim.geometry.aiming import aim, los_vector
from steadyaim.geometry.aiming import los_error as _los_error

__all__ = [
    "PipelineResult",
    "los_error",
    "assumed_mount",
    "no_stabilization",
    "paper_open_loop",
    "ideal_servo_pipeline",
    "sensor_floor",
    "default_kalman",
    "simulate_closed_loop",
    "compare_pipelines",
    "BaseMotion",
    "base_motion",
    "body_rates_zxy",
    "PIPELINES",
]

PIPELINES = ("no_stabilization", "paper_open_loop", "closed_loop")


@dataclass
class PipelineResult:
    """Joint angles and line-of-sight error of one pipeline over a flight.

    Attributes
    ----------
    name : str
    t : ndarray, shape (N,)
        Flight sample times, s.
    azimuth, pitch : ndarray, shape (N,)
        Joint angles at the sample times, rad.
    los_error : ndarray, shape (N,)
        Angle between boresight and target line of sight, rad.
    window : slice
        Samples the metrics are computed over.
    torque : ndarray, shape (M, 2), optional
        Applied joint torques at every control period (closed loop), N m.
    torque_saturated : ndarray, shape (M,), optional
        Torque saturation flag per control period: the controller clipped its torque
        at ``±torque_max``, or the motor applied less than commanded (its torque-speed
        line, or a true plant weaker than the nominal one).
    control_window : slice, optional
        Control periods inside the metric window.
    """

    name: str
    t: np.ndarray
    azimuth: np.ndarray
    pitch: np.ndarray
    los_error: np.ndarray
    window: slice
    torque: np.ndarray | None = None
    torque_saturated: np.ndarray | None = None
    control_window: slice | None = None
    extra: dict = field(default_factory=dict)

    def metrics(self) -> dict:
        """``los_error_rms_mrad``, ``_p95_mrad``, ``_max_mrad`` (+ saturation for closed loop)."""
        stats = _stats(self.los_error[self.window] * 1e3)
        out = {f"los_error_{k}_mrad": v for k, v in stats.items()}
        if self.torque_saturated is not None:
            out["torque_saturation_fraction"] = float(
                np.mean(self.torque_saturated[self.control_window]))
        out.update(self.extra)
        return out


def body_rates_zxy(attitude, attitude_rates) -> np.ndarray:
    r"""Body rates (rad/s, x right, y forward, z up) from ``"zxy"`` Euler angles and their rates.

    The inverse of :func:`steadyaim.control.stepper.euler_rates_zxy`:
    ``ω_x = sin γ cos β α̇ + cos γ β̇``, ``ω_y = −sin β α̇ + γ̇``,
    ``ω_z = −cos γ cos β α̇ + sin γ β̇``.

    Parameters
    ----------
    attitude, attitude_rates : array_like, shape (..., 3)
        (yaw, pitch, roll) in rad and their time derivatives in rad/s.
    """
    a = np.asarray(attitude, dtype=float)
    d = np.asarray(attitude_rates, dtype=float)
    sg, cg = np.sin(a[..., 2]), np.cos(a[..., 2])
    sb, cb = np.sin(a[..., 1]), np.cos(a[..., 1])
    ad, bd, gd = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([sg * cb * ad + cg * bd, -sb * ad + gd, -cg * cb * ad + sg * bd], axis=-1)


@dataclass(frozen=True, eq=False)
class BaseMotion:
    """A base-motion history with the attributes of :class:`steadyaim.sim.Flight` that the
    closed loop needs (build it with :func:`base_motion`; for synthetic tests and replays)."""

    t: np.ndarray
    dt: float
    attitude_true: np.ndarray
    rates_body_true: np.ndarray
    attitude_ins: np.ndarray
    gyro_body: np.ndarray
    C_body_from_geo_true: np.ndarray
    C_turntable_from_body: np.ndarray
    target_azimuth: float
    target_pitch: float
    window_start: int = 0

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def window(self) -> slice:
        return slice(self.window_start, None)


def base_motion(t, attitude, *, target, mount=(0.0, 0.0, 0.0), attitude_rates=None,
                ins_noise_std: float = 0.0, gyro_noise_std: float = 0.0, seed: int = 0,
                window_start: int = 0) -> BaseMotion:
    """A :class:`BaseMotion` from a true attitude history (``"zxy"``, rad) on a uniform grid.

    Parameters
    ----------
    t : array_like, shape (N,)
        Uniform times, s.
    attitude : array_like, shape (N, 3)
        True (yaw, pitch, roll), rad.
    target : (float, float)
        Geographic target azimuth and pitch, rad.
    mount : array_like
        ``C_turntable_from_body`` as angles (rad) or a matrix.
    attitude_rates : array_like, shape (N, 3), optional
        Exact Euler-angle rates; default ``numpy.gradient`` of ``attitude``.
    ins_noise_std, gyro_noise_std : float
        White noise added to the INS angles (rad) and the gyro (rad/s).
    seed : int
    window_start : int
        First sample of the metric window.
    """
    from steadyaim.geometry.rotations import attitude_matrix, mount_matrix

    t = np.asarray(t, dtype=float)
    att = np.asarray(attitude, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError("t must be a 1-D array of at least 2 times")
    if att.shape != (t.shape[0], 3):
        raise ValueError(f"attitude must have shape ({t.shape[0]}, 3); got {att.shape}")
    dt = float(t[1] - t[0])
    if not dt > 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-9 * max(1.0, abs(t[-1])):
        raise ValueError("t must be uniformly spaced and increasing")
    rates = np.gradient(att, dt, axis=0) if attitude_rates is None else np.asarray(
        attitude_rates, dtype=float)
    w = body_rates_zxy(att, rates)
    m = np.asarray(mount, dtype=float)
    L3 = m if m.shape == (3, 3) else mount_matrix(m)
    rng = np.random.default_rng(seed)
    return BaseMotion(
        t=t, dt=dt, attitude_true=att, rates_body_true=w,
        attitude_ins=att + ins_noise_std * rng.standard_normal(att.shape),
        gyro_body=w + gyro_noise_std * rng.standard_normal(w.shape),
        C_body_from_geo_true=attitude_matrix(att[:, 0], att[:, 1], att[:, 2]),
        C_turntable_from_body=np.asarray(L3, dtype=float),
        target_azimuth=float(target[0]), target_pitch=float(target[1]),
        window_start=int(window_start))


def los_error(flight, azimuth, pitch, *, follow: bool = False) -> np.ndarray:
    """Line-of-sight error (rad, (N,)) of joint angles (N,) over ``flight``'s true attitude.

    With ``follow`` the target azimuth is relative to the true heading.
    """
    # follow: the target azimuth is relative to the true heading
    los = los_vector(flight.target_azimuth + (flight.attitude_true[:, 0] if follow else 0.0),
                     flight.target_pitch)
    return _los_error(azimuth, pitch, flight.C_turntable_from_body, flight.C_body_from_geo_true,
                      los)


def known_target(flight) -> tuple[np.ndarray, np.ndarray] | tuple[float, float]:
    """Target (azimuth, pitch) as the aiming computes it: per sample from the flight's
    own-position error (``Flight.target_known``), or the flight's fixed target."""
    tk = getattr(flight, "target_known", None)
    pe = getattr(flight, "position_error", None)
    if tk is None or pe is None or not np.any(pe):
        return flight.target_azimuth, flight.target_pitch
    return tk()


def compensated_attitude(flight, attitude, *, latency_compensation: bool = True):
    """``attitude`` (N, 3), valid at ``flight.attitude_time``, predicted to the sample times
    with the gyro (:func:`steadyaim.geometry.latency.predict_attitude`); unchanged without
    latency or with ``latency_compensation=False``."""
    ta = getattr(flight, "attitude_time", None)
    if not latency_compensation or ta is None:
        return attitude
    h = flight.t - ta
    if not np.any(h):
        return attitude
    from steadyaim.geometry.latency import predict_attitude

    return predict_attitude(attitude, flight.gyro_body, h)


def _aim_series(flight, attitude, mount=None) -> tuple[np.ndarray, np.ndarray]:
    n = attitude.shape[0]
    taz, tel = known_target(flight)
    if np.ndim(taz):
        taz, tel = np.asarray(taz)[:n], np.asarray(tel)[:n]
    res = aim(attitude[:, 0], attitude[:, 1], attitude[:, 2], taz, tel,
              mount=assumed_mount(flight, mount), sequence="zxy")
    return np.asarray(res[0]), np.asarray(res[1])


def ideal_servo_pipeline(name, flight, attitude, mount=None) -> PipelineResult:
    """The pipeline ``name`` that aims from ``attitude`` ((N, 3) zxy angles, rad) with an
    ideal servo: the turntable is at eqs. 14-19's angles at every sample.

    ``mount``: the L3 the aiming assumes (:func:`assumed_mount`); default the true one.
    """
    az, el = _aim_series(flight, attitude, mount)
    return PipelineResult(name, flight.t, az, el, los_error(flight, az, el), flight.window)


def no_stabilization(flight, *, mount=None) -> PipelineResult:
    """Joints set for the undisturbed attitude and held (turntable fixed to the body).

    ``mount``: the L3 the aiming assumes (:func:`assumed_mount`); default the true one.
    """
    nominal = np.asarray(flight.scenario.attitude, dtype=float)[None]  # (1, 3)
    az, el = (np.full(len(flight), a[0]) for a in _aim_series(flight, nominal, mount))
    return PipelineResult("no_stabilization", flight.t, az, el, los_error(flight, az, el),
                          flight.window)


def paper_open_loop(flight, *, mount=None, latency_compensation: bool = True) -> PipelineResult:
    """The paper's filter on the INS angles, eqs. 14-19, an ideal servo.

    ``mount``: the L3 the aiming assumes (:func:`assumed_mount`); default the true one.
    ``latency_compensation``: predict the filtered attitude from the samples' validity
    times to the command times with the gyro (:func:`compensated_attitude`; no effect
    without latency).
    """
    from steadyaim.estimation.kalman import KalmanFilter, paper_state

    sc = flight.scenario
    st = paper_state(np.asarray(sc.initial_estimate))
    st = type(st)(st.x, sc.kalman_P0 * (math.pi / 180.0) ** 2 * np.eye(3))
    x = KalmanFilter(paper_kalman(sc), st).run(flight.attitude_ins).x
    x = compensated_attitude(flight, x, latency_compensation=latency_compensation)
    return ideal_servo_pipeline("paper_open_loop", flight, x, mount)


def paper_kalman(scenario):
    """The paper's filter (eqs. 24-30) on (yaw, pitch, roll) with the scenario's Table 1
    ``Q`` and ``R`` (deg², as the scenario files give them)."""
    from steadyaim.estimation.kalman import paper_params

    deg2 = (math.pi / 180.0) ** 2
    return paper_params(3).replace(Q=scenario.kalman_Q * deg2 * np.eye(3),
                                   R=scenario.kalman_R * deg2 * np.eye(3))


def sensor_floor(flight) -> dict:
    """LOS error of an ideal servo on the raw INS angles, and on truth + white INS noise only."""
    raw = ideal_servo_pipeline("sensor_floor", flight, flight.attitude_ins).metrics()
    white = flight.attitude_ins - flight.ins_error
    wn = ideal_servo_pipeline("white_noise_floor", flight, white).metrics()
    return {"sensor_floor": raw, "white_noise_floor": wn}


def default_kalman(flight, *, accel_psd: float = 1e-3):
    """Constant-velocity filter on (yaw, pitch, roll) fusing the gyro's Euler rates.

    ``r`` is the scenario's INS angle variance (white noise plus attitude-angle
    error: a slow error is not white, but counting it makes the filter lean on
    the gyro, which is what a slow error calls for), ``gyro_r`` the gyro-noise
    variance; ``accel_psd`` (rad²/s³) sets how fast it follows attitude changes.
    """
    from steadyaim.estimation.kalman import cv_params

    sc = getattr(flight, "scenario", None)
    if sc is None:
        raise ValueError("flight has no scenario to take the noise levels from; pass kalman=")
    m = getattr(sc, "sensors", None)
    if m is None:
        r = np.asarray(sc.ins_noise_std, dtype=float) ** 2 + sc.ins_error_std**2
        gr = max(sc.gyro_noise_std**2, 1e-12)
    else:  # a [sensors] model: its per-axis white + Gauss-Markov variances, gyro noise + bias
        r = np.asarray(m.attitude_white_std) ** 2 + np.asarray(m.attitude_gm_std) ** 2
        gr = max(m.gyro_sample_std(1.0 / flight.dt) ** 2 + m.gyro_bias_std**2, 1e-12)
    r = np.maximum(r, 1e-12)
    return cv_params(flight.dt, accel_psd=accel_psd, r=r, gyro_r=gr, k=3)


def simulate_closed_loop(flight, *, gimbal: GimbalParams | None = None,
                         plant: GimbalParams | None = None,
                         controller: ControllerParams | None = None, kalman="default",
                         control_rate_hz: float = 1000.0, use_gyro: bool = True,
                         progress: Progress | None = None, mount=None,
                         latency_compensation: bool = True, on_sample=None,
                         euler_rates_from: str = "measurement") -> PipelineResult:
    """Run the stepper and the plant in closed loop over ``flight``.

    Parameters
    ----------
    flight : steadyaim.sim.Flight
    gimbal : GimbalParams, optional
        Nominal plant the controller is tuned on (default :class:`GimbalParams`).
    plant : GimbalParams, optional
        True plant (default: the nominal one) — pass another to test robustness.
    controller : ControllerParams, optional
    kalman : "default", None or KalmanParams
        Attitude filter: "default" is :func:`default_kalman`; None uses raw INS.
    control_rate_hz : float
        Control (and plant output) rate; rounded to a whole multiple of the
        flight's rate.
    use_gyro : bool
        Give the gyro to the stepper (feed-forward and propagation).
    progress : callable(done, total), optional
        Called after each flight sample (:data:`steadyaim.analysis.Progress`).
    mount : array_like, shape (3,) or (3, 3), optional
        The L3 the stepper (its aim and gyro feed-forward) and the start joint angles
        assume (:func:`assumed_mount`); default the true one, which the plant moves on.
    latency_compensation : bool
        The stepper predicts each INS sample from its validity time
        (``flight.attitude_time``) to the command time (:class:`StabilizationStepper`).
    on_sample : callable, optional
        ``on_sample(k, stepper, joints)`` at the start of flight sample ``k >= 1``, before
        its INS sample, when the stepper's state matches the joint angles ``joints``
        (azimuth, pitch, rad) recorded for it.
    euler_rates_from : "measurement" or "prediction"
        Passed to the :class:`StabilizationStepper`.

    Returns
    -------
    PipelineResult
        named ``closed_loop``, with the applied torques and the saturation flags.

    Examples
    --------
    In calm air the loop holds the line of sight to better than the INS's own
    0.01° white noise (0.1745 mrad):

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> calm = sa.preset_scenario("weak").replace(turbulence=False,
    ...                                            gust_amplitude=(0.0, 0.0, 0.0))
    >>> r = sa.simulate_closed_loop(sa.simulate_flight(calm, seed=0, duration=1.0))
    >>> bool(r.metrics()["los_error_rms_mrad"] < np.radians(0.01) * 1e3)
    True

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access (the aiming, eqs. 14-19, and the filter, eqs. 24-30).
    .. [2] J. M. Hilkert, "Inertially stabilized platform technology: concepts and
       principles", IEEE Control Systems Magazine 28(1), 26-46, 2008.
    """
    gimbal = gimbal or GimbalParams()
    plant_params = plant or gimbal
    controller = controller or ControllerParams()
    if not (math.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise ValueError(f"control_rate_hz must be positive; got {control_rate_hz}")
    m = max(1, int(round(control_rate_hz * flight.dt)))
    h = flight.dt / m
    if isinstance(kalman, str):
        if kalman != "default":
            raise ValueError(f"kalman must be 'default', None or a KalmanParams; got {kalman!r}")
        kalman = default_kalman(flight)
    L3 = flight.C_turntable_from_body  # true mount: the plant
    L3_cmd = assumed_mount(flight, mount)  # assumed mount: the stepper's commands
    stepper = StabilizationStepper(L3_cmd, controller=controller, gimbal=gimbal, dt=h,
                                   kalman=kalman, latency_compensation=latency_compensation,
                                   euler_rates_from=euler_rates_from)
    wT = flight.rates_body_true @ L3.T  # (N, 3) true base rate, turntable axes
    follow = controller.mode == "follow"
    az0, el0 = aim(*flight.attitude_true[0], flight.target_azimuth
                   + (flight.attitude_true[0, 0] if follow else 0.0), flight.target_pitch,
                   mount=L3_cmd, sequence="zxy")
    pl = GimbalPlant(plant_params, q0=(float(az0), float(el0)))
    pl.set_base_rate(wT[0])
    n = len(flight)
    q_log = np.empty((n, 2))
    tau_log = np.empty((n * m, 2))
    sat_log = np.empty(n * m, dtype=bool)
    taz_k, tel_k = (np.asarray(v) for v in known_target(flight))
    per_sample_target = bool(np.ndim(taz_k))
    target = (flight.target_azimuth, flight.target_pitch)
    att = flight.attitude_ins
    t_att = getattr(flight, "attitude_time", None)
    t_gyro = getattr(flight, "gyro_time", None)
    gyro = flight.gyro_body
    w_end = np.empty(3)
    progress = check_progress(progress)
    j = 0
    for k in range(n):
        q_log[k] = pl.q
        if on_sample is not None and k:
            on_sample(k, stepper, q_log[k])
        g = gyro[k] if use_gyro else None
        if per_sample_target:
            target = (float(taz_k[k]), float(tel_k[k]))
        ta = None if t_att is None else float(t_att[k])
        tg = None if t_gyro is None else float(t_gyro[k])
        w0 = wT[k]
        w1 = wT[k + 1] if k + 1 < n else wT[k]
        for i in range(m):
            t = flight.t[k] + i * h
            enc = pl.encoders()
            if i == 0:
                out = stepper.step(t, att[k, 0], att[k, 1], att[k, 2], gyro=g, target=target,
                                   encoders=enc, attitude_time=ta, gyro_time=tg)
            else:
                out = stepper.step(t, gyro=g, target=target, encoders=enc, gyro_time=tg)
            s = (i + 1.0) / m
            w_end[:] = w0 + s * (w1 - w0)
            applied = pl.advance(out[4:6], w_end, h)
            tau_log[j] = applied
            # saturated: clipped by the controller's ±torque_max, or the motor (torque-speed
            # line, or a true plant weaker than the nominal one) applied less than commanded
            sat_log[j] = (out[8] != 0.0 or abs(applied[0]) < abs(out[4]) - 1e-12
                          or abs(applied[1]) < abs(out[5]) - 1e-12)
            j += 1
        if progress is not None:
            progress(k + 1, n)
    az, el = q_log[:, 0], q_log[:, 1]
    res = PipelineResult("closed_loop", flight.t, az, el, los_error(flight, az, el, follow=follow),
                         flight.window, torque=tau_log, torque_saturated=sat_log,
                         control_window=slice(flight.window_start * m, None))
    res.extra["control_rate_hz"] = 1.0 / h
    return res


def compare_pipelines(flight, *, progress: Progress | None = None, mount=None,
                      latency_compensation: bool = True, **closed_loop_kw) -> dict:
    """Every pipeline of :data:`PIPELINES` on ``flight`` plus the sensor floors.

    Parameters
    ----------
    flight : steadyaim.sim.Flight
    progress : callable(done, total), optional
        The closed loop's (:func:`simulate_closed_loop`).
    mount : array_like, shape (3,) or (3, 3), optional
        The L3 every pipeline's command assumes (:func:`assumed_mount`); default
        the flight's true mount. The floors use the true mount.
    **closed_loop_kw
        Passed to :func:`simulate_closed_loop`.

    Returns
    -------
    dict
        ``{"results": {name: PipelineResult}, "metrics": {name: dict}, "floors": dict}``.

    Examples
    --------
    In calm air a turntable fixed at the undisturbed command is exactly on target,
    so the unstabilised pipeline's error is zero:

    >>> import steadyaim as sa
    >>> calm = sa.preset_scenario("weak").replace(turbulence=False,
    ...                                            gust_amplitude=(0.0, 0.0, 0.0))
    >>> m = sa.compare_pipelines(sa.simulate_flight(calm, seed=0, duration=1.0))["metrics"]
    >>> m["no_stabilization"]["los_error_rms_mrad"]
    0.0

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access
    .. [2] J. M. Hilkert, "Inertially stabilized platform technology: concepts and
       principles", IEEE Control Systems Magazine 28(1), 26-46, 2008.
    """
    results = {n: _pipeline(n, flight, mount=mount, progress=progress,
                            latency_compensation=latency_compensation, **closed_loop_kw)
               for n in PIPELINES}
    return _comparison(results, sensor_floor(flight))


def _pipeline(name, flight, *, mount, latency_compensation: bool = True, **closed_loop_kw):
    """The pipeline ``name`` of :data:`PIPELINES` on ``flight``."""
    if name == "no_stabilization":
        return no_stabilization(flight, mount=mount)
    if name == "paper_open_loop":
        return paper_open_loop(flight, mount=mount, latency_compensation=latency_compensation)
    return simulate_closed_loop(flight, mount=mount, latency_compensation=latency_compensation,
                                **closed_loop_kw)


def _comparison(results: dict, floors: dict) -> dict:
    return {"results": results, "metrics": {k: v.metrics() for k, v in results.items()},
            "floors": floors}


def _pipeline_task(task):
    """One pipeline (or ``"floors"``) of :func:`compare_pipelines_on` on a re-simulated flight."""
    from steadyaim.sim.flight import simulate_flight

    scenario, seed, duration, name, mount, kw = task
    flight = simulate_flight(scenario, seed=seed, duration=duration)
    return sensor_floor(flight) if name == "floors" else _pipeline(name, flight, mount=mount, **kw)


def compare_pipelines_on(scenario, *, seed: int, duration: float | None = None, mount=None,
                         scheduler="none", workers: int | None = None,
                         **closed_loop_kw) -> dict:
    """:func:`compare_pipelines` on ``simulate_flight(scenario, seed=, duration=)``, each
    pipeline and the floors a task on ``scheduler`` (:mod:`steadyaim.analysis._dask`).

    Every task simulates the same seeded flight itself (a flight is a function of
    the scenario and the seed), so the results equal :func:`compare_pipelines`'s on
    any scheduler. The closed loop is most of the work, so the wall time falls by
    at most the share of the other pipelines.
    """
    from steadyaim.analysis._dask import TaskFailed, run_tasks

    names = (*PIPELINES, "floors")
    tasks = [(scenario, seed, duration, n, mount, closed_loop_kw) for n in names]
    out = run_tasks(_pipeline_task, tasks, scheduler=scheduler, workers=workers,
                    key_prefix="stabilize")
    for n, r in zip(names, out):
        if isinstance(r, TaskFailed):
            raise RuntimeError(f"pipeline {n} failed: {r.error}")
    return _comparison(dict(zip(PIPELINES, out[:-1])), out[-1])
