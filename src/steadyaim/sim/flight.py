"""One simulated flight: wind -> UAV rotation -> INS measurements (:func:`simulate_flight`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steadyaim.geometry.rotations import attitude_matrix, mount_matrix
from steadyaim.sim.ins import gyro_rates, ins_attitude
from steadyaim.sim.scenario import MAX_DURATION_S, Scenario, check_integration_step
from steadyaim.sim.sensors import apply_sensor_model, euler_zxy_series
from steadyaim.sim.uav import simulate_attitude
from steadyaim.sim.wind import dryden_low_altitude, dryden_turbulence, one_minus_cosine_gust

__all__ = ["Flight", "simulate_flight", "flight_wind"]


@dataclass(frozen=True, eq=False)
class Flight:
    """Time series of one simulated flight (SI units, radians; N samples at ``dt``): every
    field with its shape, unit and meaning is in docs/simulation.md#the-flight-record.
    Attitudes are (yaw, pitch, roll) in the ``"zxy"`` sequence, rates in body axes (x right,
    y forward, z up), positions ENU; :attr:`window` is the aiming window."""

    t: np.ndarray
    attitude_true: np.ndarray
    rates_body_true: np.ndarray
    attitude_ins: np.ndarray
    ins_error: np.ndarray
    C_body_from_geo_true: np.ndarray
    C_turntable_from_body: np.ndarray
    target_azimuth: float
    target_pitch: float
    gyro_body: np.ndarray
    wind: np.ndarray
    dt: float
    window_start: int
    seed: int
    scenario: Scenario
    attitude_time: np.ndarray | None = None
    gyro_time: np.ndarray | None = None
    position_error: np.ndarray | None = None
    target_range: float = float("inf")
    C_turntable_from_body_known: np.ndarray | None = None
    error_model: str = ""

    def target_known(self) -> tuple[np.ndarray, np.ndarray]:
        """Target (azimuth, pitch), rad, (N,) each, as the aiming computes it from its
        own (erroneous) position: the direction of ``range·los − position_error``."""
        from steadyaim.geometry.aiming import los_vector

        n = len(self)
        los = los_vector(self.target_azimuth, self.target_pitch)
        if self.position_error is None or not np.isfinite(self.target_range) or not np.any(
                self.position_error):
            return np.full(n, self.target_azimuth), np.full(n, self.target_pitch)
        d = self.target_range * los - self.position_error
        az = np.arctan2(d[:, 0], d[:, 1])
        az = self.target_azimuth + np.angle(np.exp(1j * (az - self.target_azimuth)))
        el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
        return az, el

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def window(self) -> slice:
        """Slice of the aiming window (Table 1's 60 s)."""
        return slice(self.window_start, None)


def flight_wind(scenario: Scenario, n: int, rng: np.random.Generator) -> np.ndarray:
    """Gust velocity (N, 3) in body axes, m/s: Dryden turbulence + the discrete gust."""
    return flight_wind_and_rates(scenario, n, rng)[0]


def flight_wind_and_rates(scenario: Scenario, n: int, rng: np.random.Generator):
    """``(gust velocity (N, 3) m/s, rotational gust (N, 3) rad/s or None)``, body axes.

    The rotational gusts (``scenario.rotational_turbulence``) are drawn after the linear
    turbulence from the same stream, so switching them on leaves the linear gusts as
    they were.
    """
    dt = scenario.dt
    t = np.arange(n) * dt
    V = scenario.airframe.airspeed
    w = one_minus_cosine_gust(
        t,
        onset=scenario.gust_onset,
        length=scenario.gust_length,
        airspeed=V,
        amplitude=scenario.gust_amplitude,
    )
    params = dryden_low_altitude(scenario.altitude, V, scenario.w20)
    turb_own = dryden_turbulence(params, n, dt, rng)  # (v, u, w) in the turbulence axes
    turb = turb_own
    if getattr(scenario, "turbulence_axes", "body") == "wind":
        turb = wind_axes_to_body(turb_own, scenario.attitude, scenario.mean_wind_from)
    rates = None
    if scenario.turbulence:
        w = w + turb
        if getattr(scenario, "rotational_turbulence", False):
            from steadyaim.sim.wind import dryden_rotational

            pqr = dryden_rotational(params, scenario.airframe.span, turb_own[:, 0],
                                    turb_own[:, 2], dt, rng)
            # standard axes (x forward, y right, z down) -> body x right, y forward, z up
            rates = np.stack([pqr[:, 1], pqr[:, 0], -pqr[:, 2]], axis=-1)
    return w, rates


def wind_axes_to_body(turb, attitude, mean_wind_from: float) -> np.ndarray:
    """Dryden components given as (v_g, u_g, w_g) in the low-altitude wind axes (u_g along
    the horizontal mean wind, v_g horizontal to its right, w_g up) -> body x, y, z with the
    attitude (yaw, pitch, roll, rad, zxy) the UAV holds. ``mean_wind_from``: azimuth, rad."""
    a = mean_wind_from + np.pi  # the direction the wind blows towards
    d_u = np.array([np.sin(a), np.cos(a), 0.0])
    d_v = np.array([np.cos(a), -np.sin(a), 0.0])
    d_w = np.array([0.0, 0.0, 1.0])
    M_geo = np.stack([d_v, d_u, d_w], axis=-1)  # columns: where v_g, u_g, w_g point (ENU)
    C = attitude_matrix(*attitude)
    return turb @ (C @ M_geo).T


def simulate_flight(scenario: Scenario, *, seed: int, duration: float | None = None) -> Flight:
    """Simulate one flight of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    seed : int
        Seeds independent streams for the turbulence, the INS and the gyros
        (``numpy.random.SeedSequence(seed).spawn``): same seed, identical output.
    duration : float, optional
        Length of the aiming window in seconds, replacing ``scenario.duration``;
        the flight is ``scenario.lead_in + duration`` long.

    Returns
    -------
    Flight

    Examples
    --------
    Without turbulence and gust the UAV holds its set point (Table 1's 120°, 60°,
    80°) and the samples run at the scenario's rate over lead-in + duration:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> calm = sa.preset_scenario("weak").replace(turbulence=False,
    ...                                            gust_amplitude=(0.0, 0.0, 0.0))
    >>> f = sa.simulate_flight(calm, seed=0, duration=1.0)
    >>> len(f) == round((calm.lead_in + 1.0) * calm.rate)
    True
    >>> np.degrees(f.attitude_true[-1]).round(6) + 0.0
    array([120.,  60.,  80.])

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, Sec. IV.A.
    .. [2] MIL-F-8785C, "Flying Qualities of Piloted Airplanes", 1980 (Dryden
       turbulence, discrete "1 - cosine" gust).
    .. [3] MIL-HDBK-1797, "Flying Qualities of Piloted Aircraft", 1997 (low-altitude
       turbulence intensities).
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario; got {type(scenario).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer; got {seed!r}")
    win = scenario.duration if duration is None else float(duration)
    if not win > 0 or not np.isfinite(win):
        raise ValueError(f"duration must be a positive number of seconds; got {duration!r}")
    if win > MAX_DURATION_S:
        raise ValueError(
            f"duration must be <= {MAX_DURATION_S:g} s (as simulation.duration_s); got {win:g}")
    check_integration_step(scenario.rate, scenario.substeps, scenario.airframe,
                           scenario.autopilot, where=scenario.source or scenario.name)
    dt = scenario.dt
    n = int(round((scenario.lead_in + win) / dt))
    window_start = int(round(scenario.lead_in / dt))
    if n - window_start < 2:  # statistics over the window need at least two samples
        raise ValueError(
            f"duration {win:g} s is shorter than two samples at {scenario.rate:g} Hz; the "
            f"aiming window needs duration >= {2 * dt:g} s")
    rng_wind, rng_ins, rng_gyro = (np.random.Generator(np.random.PCG64(s))
                                   for s in np.random.SeedSequence(int(seed)).spawn(3))
    wind, gust_rates = flight_wind_and_rates(scenario, n, rng_wind)
    if np.any(wind) or gust_rates is not None:
        C, rates = simulate_attitude(
            scenario.attitude,
            wind,
            dt,
            airframe=scenario.airframe,
            autopilot=scenario.autopilot,
            substeps=scenario.substeps,
            gust_rates_body=gust_rates,
        )
    else:  # no wind: the UAV stays at its set point (exactly what the integrator gives)
        C = np.broadcast_to(attitude_matrix(*scenario.attitude), (n, 3, 3)).copy()
        rates = np.zeros((n, 3))
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(rates))):  # never silently NaN
        raise ValueError(
            f"{scenario.source or scenario.name}: the attitude integration diverged; raise "
            "simulation.substeps or lower the autopilot gains / the wind")
    att = euler_zxy_series(C, scenario.attitude[0])
    L3 = mount_matrix(np.asarray(scenario.mount), sequence=scenario.mount_sequence)
    t = np.arange(n) * dt
    extra: dict = {}
    if scenario.sensors is None:  # the [ins] table: exactly the legacy draws
        att_ins, err = ins_attitude(
            att,
            dt,
            noise_std=scenario.ins_noise_std,
            error_std=scenario.ins_error_std,
            error_tau=scenario.ins_error_tau,
            rng=rng_ins,
        )
        gyro = gyro_rates(rates, noise_std=scenario.gyro_noise_std, rng=rng_gyro)
        extra = dict(attitude_time=t, gyro_time=t, position_error=np.zeros((n, 3)),
                     C_turntable_from_body_known=L3)
    else:
        meas = apply_sensor_model(scenario.sensors, t, C, att, rates, seed)
        att_ins, err, gyro = meas["attitude"], meas["attitude_error"], meas["gyro"]
        mk = meas["draw"].mount_knowledge
        known = L3 if not np.any(mk) else mount_matrix(
            np.asarray(scenario.mount) + mk, sequence=scenario.mount_sequence)
        extra = dict(attitude_time=meas["attitude_time"], gyro_time=meas["gyro_time"],
                     position_error=meas["position_error"],
                     target_range=float(scenario.sensors.target_range),
                     C_turntable_from_body_known=known)
    return Flight(
        t=t,
        attitude_true=att,
        rates_body_true=rates,
        attitude_ins=att_ins,
        ins_error=err,
        C_body_from_geo_true=C,
        C_turntable_from_body=L3,
        target_azimuth=scenario.target_azimuth,
        target_pitch=scenario.target_pitch,
        gyro_body=gyro,
        wind=wind,
        dt=dt,
        window_start=window_start,
        seed=int(seed),
        scenario=scenario,
        error_model=scenario.error_model_name,
        **extra,
    )
