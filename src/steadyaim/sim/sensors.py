r"""Sensor error models: coloured attitude errors, gyro errors, position error and latency.

A :class:`SensorModel` describes what a real navigation system delivers to the gimbal
computer (SI units, radians): attitude white + Gauss–Markov error and a per-flight
misalignment, gyro noise, bias instability and scale factor, own-position error, mount
knowledge, latency per stream, and the presets (:data:`SENSOR_PRESETS`) — the model and
the presets' sources: docs/simulation.md#sensor-error-models-sensors-steadyaimsimsensors.
Every component draws from its own random stream (:func:`component_streams`), so
switching one off (σ = 0) leaves the draws of all others bit-identical — the error
budget (:mod:`steadyaim.analysis.budget`) relies on that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from steadyaim.geometry.rotations import euler_from_matrix, matrix_from_rotvec
from steadyaim.sim._iir import lfilter1

__all__ = ["SensorModel", "SENSOR_PRESETS", "sensor_preset", "component_streams",
           "SensorDraw", "draw_sensor_errors", "COMPONENTS", "legacy_sensor_model"]

_D = math.pi / 180.0
_DPH = _D / 3600.0  # deg/h in rad/s
#: the fields that may be infinite (a constant error, a target at infinity)
_INF_OK = ("attitude_gm_tau", "gyro_bias_tau", "position_tau", "target_range")


@dataclass(frozen=True)
class SensorModel:
    """Error model of the navigation sensors (SI units, radians; see the module docstring).

    Vectors are per axis: attitude (yaw, pitch, roll), misalignment and gyro (body x, y, z),
    position (east, north, up).
    """

    name: str = "custom"
    attitude_white_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_gm_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_gm_tau: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_misalignment_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_noise_density: float = 0.0
    gyro_bias_std: float = 0.0
    gyro_bias_tau: float = math.inf
    gyro_scale_factor_std: float = 0.0
    position_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_tau: float = 0.0
    target_range: float = math.inf
    mount_knowledge_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_latency: float = 0.0
    attitude_latency_jitter: float = 0.0
    gyro_latency: float = 0.0
    gyro_latency_jitter: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            if f.name == "name":
                continue
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if isinstance(v, tuple) and len(v) != 3:
                raise ValueError(f"{f.name} must have 3 entries; got {v!r}")
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or math.isnan(x):
                    raise ValueError(f"{f.name} must be numbers; got {v!r}")
                if x < 0:
                    raise ValueError(f"{f.name} must be >= 0; got {v!r}")
                if math.isinf(x) and f.name not in _INF_OK:
                    raise ValueError(f"{f.name} must be finite; got {v!r}")
        if not self.target_range > 0:
            raise ValueError(f"target_range must be > 0; got {self.target_range!r}")

    def replace(self, **changes) -> SensorModel:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def gyro_sample_std(self, rate_hz: float) -> float:
        """White gyro noise per sample at ``rate_hz``, rad/s (density · √rate)."""
        return self.gyro_noise_density * math.sqrt(rate_hz)

    def to_dict(self, *, degrees: bool = True) -> dict:
        """JSON-ready description (file units, keys as in a scenario file's ``[sensors]``
        table; an infinite τ or range is the string ``"inf"``)."""
        out: dict = {"name": self.name}

        def f(x, s):
            return "inf" if math.isinf(x) else x / s

        for key, (attr, unit) in _FILE_KEYS.items():
            v = getattr(self, attr)
            s = _FILE_SCALE[unit] if degrees else 1.0
            if isinstance(v, tuple):
                out[key] = [f(x, s) for x in v]
            else:
                out[key] = f(v, s)
        return out


#: file key -> (SensorModel attribute, unit tag); unit tags scale file values to SI.
_FILE_KEYS: dict[str, tuple[str, str]] = {
    "attitude_white_std_deg": ("attitude_white_std", "deg"),
    "attitude_gm_std_deg": ("attitude_gm_std", "deg"),
    "attitude_gm_tau_s": ("attitude_gm_tau", "s"),
    "attitude_misalignment_std_deg": ("attitude_misalignment_std", "deg"),
    "gyro_noise_density_dps_rthz": ("gyro_noise_density", "deg"),
    "gyro_bias_instability_dph": ("gyro_bias_std", "dph"),
    "gyro_bias_tau_s": ("gyro_bias_tau", "s"),
    "gyro_scale_factor_ppm": ("gyro_scale_factor_std", "ppm"),
    "position_std_m": ("position_std", "s"),
    "position_tau_s": ("position_tau", "s"),
    "target_range_m": ("target_range", "s"),
    "mount_knowledge_std_deg": ("mount_knowledge_std", "deg"),
    "attitude_latency_ms": ("attitude_latency", "ms"),
    "attitude_latency_jitter_ms": ("attitude_latency_jitter", "ms"),
    "gyro_latency_ms": ("gyro_latency", "ms"),
    "gyro_latency_jitter_ms": ("gyro_latency_jitter", "ms"),
}
_FILE_SCALE = {"deg": _D, "s": 1.0, "dph": _DPH, "ppm": 1e-6, "ms": 1e-3}
#: upper bounds in file units (None: only >= 0; s-tagged keys include m and may be inf)
_FILE_HI = {"deg": 10.0, "s": None, "dph": 3600.0, "ppm": 1e5, "ms": 1000.0}


def _v(x, y, z):
    return (float(x), float(y), float(z))


#: Named sensor classes (figures and their sources: docs/simulation.md, "Sensor error models").
SENSOR_PRESETS: dict[str, SensorModel] = {
    "table1_white": SensorModel(
        name="table1_white",
        attitude_white_std=_v(0.01 * _D, 0.01 * _D, 0.01 * _D),
        attitude_gm_std=_v(0.3 * _D, 0.3 * _D, 0.3 * _D),
        attitude_gm_tau=_v(0.0, 0.0, 0.0),
        gyro_noise_density=0.02 * _D / 10.0,
    ),
    "consumer_mems": SensorModel(
        name="consumer_mems",
        attitude_white_std=_v(0.02 * _D, 0.02 * _D, 0.02 * _D),
        attitude_gm_std=_v(1.0 * _D, 0.2 * _D, 0.2 * _D),
        attitude_gm_tau=_v(60.0, 10.0, 10.0),
        attitude_misalignment_std=_v(0.1 * _D, 0.1 * _D, 0.1 * _D),
        gyro_noise_density=0.0028 * _D,
        gyro_bias_std=5.0 * _DPH,
        gyro_bias_tau=100.0,
        gyro_scale_factor_std=5000e-6,
        position_std=_v(1.5, 1.5, 3.0),
        position_tau=60.0,
        target_range=1000.0,
        mount_knowledge_std=_v(0.05 * _D, 0.05 * _D, 0.05 * _D),
        attitude_latency=10e-3,
        attitude_latency_jitter=5e-3,
        gyro_latency=2e-3,
        gyro_latency_jitter=1e-3,
    ),
    "tactical_ins": SensorModel(
        name="tactical_ins",
        attitude_white_std=_v(0.002 * _D, 0.002 * _D, 0.002 * _D),
        attitude_gm_std=_v(0.04 * _D, 0.015 * _D, 0.015 * _D),
        attitude_gm_tau=_v(100.0, 30.0, 30.0),
        attitude_misalignment_std=_v(0.01 * _D, 0.01 * _D, 0.01 * _D),
        gyro_noise_density=0.012 * _D / 60.0,
        gyro_bias_std=0.1 * _DPH,
        gyro_bias_tau=300.0,
        gyro_scale_factor_std=50e-6,
        position_std=_v(0.02, 0.02, 0.03),
        position_tau=30.0,
        target_range=1000.0,
        mount_knowledge_std=_v(0.01 * _D, 0.01 * _D, 0.01 * _D),
        attitude_latency=2e-3,
        attitude_latency_jitter=0.5e-3,
        gyro_latency=1e-3,
        gyro_latency_jitter=0.2e-3,
    ),
}


def sensor_preset(name: str) -> SensorModel:
    """One of :data:`SENSOR_PRESETS`.

    Examples
    --------
    ``"table1_white"`` is Table 1 of the paper: 0.01° white attitude noise and a 0.3°
    attitude error, white (correlation time 0):

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> s = sa.sensor_preset("table1_white")
    >>> np.degrees(s.attitude_white_std).round(12).tolist(), np.degrees(
    ...     s.attitude_gm_std).round(12).tolist(), s.attitude_gm_tau
    ([0.01, 0.01, 0.01], [0.3, 0.3, 0.3], (0.0, 0.0, 0.0))

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, Table 1.
    """
    if name not in SENSOR_PRESETS:
        raise ValueError(
            f"sensor preset must be one of {', '.join(map(repr, SENSOR_PRESETS))}; got {name!r}")
    return SENSOR_PRESETS[name]


def legacy_sensor_model(scenario) -> SensorModel:
    """The :class:`SensorModel` equivalent of a scenario's ``[ins]`` table (Table 1 model).

    Same statistics, but a flight simulated with it draws from the component streams,
    so it is not bit-identical to the legacy flight.
    """
    tau = float(scenario.ins_error_tau)
    wx, wy, wz = (float(x) for x in scenario.ins_noise_std)
    return SensorModel(
        name="ins_table",
        attitude_white_std=(wx, wy, wz),
        attitude_gm_std=(scenario.ins_error_std,) * 3,
        attitude_gm_tau=(tau, tau, tau),
        gyro_noise_density=scenario.gyro_noise_std / math.sqrt(scenario.rate),
    )


#: Error components, each with its own random stream (switch-off-able in the budget).
COMPONENTS = ("attitude_white", "attitude_gm", "misalignment", "gyro_noise", "gyro_bias",
              "gyro_scale", "position", "mount_knowledge", "attitude_latency", "gyro_latency")


def component_streams(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per :data:`COMPONENTS` entry.

    Children of the fourth child of ``SeedSequence(seed)`` (the first three are the legacy
    wind / INS / gyro streams of :func:`steadyaim.sim.simulate_flight`), so the wind of a
    flight does not depend on the sensor model.
    """
    base = np.random.SeedSequence(int(seed)).spawn(4)[3]
    return {name: np.random.Generator(np.random.PCG64(s))
            for name, s in zip(COMPONENTS, base.spawn(len(COMPONENTS)))}


def gauss_markov_series(xi, dt: float, sigma, tau) -> np.ndarray:
    """Stationary first-order Gauss–Markov sequences (n, k) made of standard normals ``xi``
    (n, k), with per-column σ and τ (s): the exact discretisation ``e[0] = σ ξ[0]``,
    ``e[i] = φ e[i−1] + σ √(1 − φ²) ξ[i]``, ``φ = exp(−dt/τ)``; ``τ = 0`` white (``σ ξ``),
    ``τ = inf`` the constant ``σ ξ[0]``. The one home of the process in the simulation."""
    xi = np.asarray(xi, dtype=float)
    out = np.empty(xi.shape)
    for j, (s, t) in enumerate(zip(np.asarray(sigma, dtype=float).tolist(),
                                   np.asarray(tau, dtype=float).tolist())):
        if t == 0.0:
            out[:, j] = s * xi[:, j]
        elif math.isinf(t):
            out[:, j] = s * xi[0, j]
        else:
            phi = math.exp(-dt / t)
            x = xi[:, j] * s * math.sqrt(1.0 - phi * phi)
            x[0] = s * xi[0, j]
            out[:, j] = lfilter1([1.0], [1.0, -phi], x)
    return out


def gauss_markov_axes(n: int, dt: float, sigma, tau, rng: np.random.Generator) -> np.ndarray:
    """:func:`gauss_markov_series` (n, k) with per-axis σ and τ, always drawing ``n·k``
    normals from ``rng`` (whatever σ and τ), so other components' draws never shift."""
    return gauss_markov_series(rng.standard_normal((n, len(sigma))), dt, sigma, tau)


@dataclass(frozen=True, eq=False)
class SensorDraw:
    """The error realisation of one flight (truth, for diagnostics and the budget)."""

    attitude_white: np.ndarray      # (N, 3) rad
    attitude_gm: np.ndarray         # (N, 3) rad
    misalignment: np.ndarray        # (3,) rad, rotation vector, body axes
    gyro_noise: np.ndarray          # (N, 3) rad/s
    gyro_bias: np.ndarray           # (N, 3) rad/s
    gyro_scale: np.ndarray          # (3,) fraction
    position: np.ndarray            # (N, 3) m, ENU
    mount_knowledge: np.ndarray     # (3,) rad, added to the true mount angles
    attitude_delay: np.ndarray      # (N,) s
    gyro_delay: np.ndarray          # (N,) s


def draw_sensor_errors(model: SensorModel, n: int, dt: float, seed: int) -> SensorDraw:
    """Draw every error component of ``model`` for an ``n``-sample flight at ``dt``."""
    rs = component_streams(seed)
    rate = 1.0 / dt
    white = rs["attitude_white"].standard_normal((n, 3)) * np.asarray(model.attitude_white_std)
    gm = gauss_markov_axes(n, dt, model.attitude_gm_std, model.attitude_gm_tau, rs["attitude_gm"])
    mis = rs["misalignment"].standard_normal(3) * np.asarray(model.attitude_misalignment_std)
    gnoise = rs["gyro_noise"].standard_normal((n, 3)) * model.gyro_sample_std(rate)
    gbias = gauss_markov_axes(n, dt, (model.gyro_bias_std,) * 3, (model.gyro_bias_tau,) * 3,
                              rs["gyro_bias"])
    gscale = rs["gyro_scale"].standard_normal(3) * model.gyro_scale_factor_std
    pos = gauss_markov_axes(n, dt, model.position_std, (model.position_tau,) * 3, rs["position"])
    mk = rs["mount_knowledge"].standard_normal(3) * np.asarray(model.mount_knowledge_std)
    adel = model.attitude_latency + model.attitude_latency_jitter * rs["attitude_latency"].random(n)
    gdel = model.gyro_latency + model.gyro_latency_jitter * rs["gyro_latency"].random(n)
    return SensorDraw(white, gm, mis, gnoise, gbias, gscale, pos, mk, adel, gdel)


def euler_zxy_series(C: np.ndarray, yaw_ref: float) -> np.ndarray:
    """(N, 3) zxy Euler angles (yaw, pitch, roll), rad, of (N, 3, 3) rotation matrices
    ``C_body_from_geo``, yaw unwrapped and starting within π of ``yaw_ref``.

    :func:`steadyaim.geometry.rotations.euler_from_matrix` without its validation
    (``check=False``): the simulator's matrices are rotations by construction.
    """
    yaw, pitch, roll = euler_from_matrix(C, check=False)
    yaw = np.unwrap(yaw)
    yaw = yaw + 2 * np.pi * np.round((yaw_ref - yaw[0]) / (2 * np.pi))
    return np.stack([yaw, pitch, roll], axis=-1)


def _delayed(t: np.ndarray, x: np.ndarray, delay: np.ndarray) -> np.ndarray:
    """``x`` (N, 3) sampled at ``t - delay`` by linear interpolation (held before t[0])."""
    if not np.any(delay):
        return x.copy()
    tq = t - delay
    return np.stack([np.interp(tq, t, x[:, j]) for j in range(x.shape[1])], axis=-1)


def apply_sensor_model(model: SensorModel, t: np.ndarray, C_body_from_geo: np.ndarray,
                       attitude_true: np.ndarray, rates_body: np.ndarray, seed: int):
    """Measurements of one flight under ``model``.

    Returns
    -------
    dict
        ``attitude`` (N, 3) rad, ``attitude_time`` (N,) s (validity times),
        ``attitude_error`` (N, 3) rad (measured − true attitude at the validity time),
        ``gyro`` (N, 3) rad/s, ``gyro_time`` (N,), ``position_error`` (N, 3) m,
        ``draw`` (:class:`SensorDraw`).
    """
    n = t.shape[0]
    dt = float(t[1] - t[0]) if n > 1 else 1.0
    d = draw_sensor_errors(model, n, dt, seed)
    if np.any(d.misalignment):
        # the INS frame rotated by the misalignment: C_ins_from_body = exp(−[r×])
        C_ins = matrix_from_rotvec(d.misalignment).T @ C_body_from_geo
        att_mis = euler_zxy_series(C_ins, float(attitude_true[0, 0]))
    else:
        att_mis = attitude_true
    att_at = _delayed(t, att_mis, d.attitude_delay)
    true_at = _delayed(t, attitude_true, d.attitude_delay)
    att = att_at + d.attitude_gm + d.attitude_white
    rates_at = _delayed(t, rates_body, d.gyro_delay)
    gyro = rates_at * (1.0 + d.gyro_scale) + d.gyro_bias + d.gyro_noise
    return {
        "attitude": att,
        "attitude_time": t - d.attitude_delay,
        "attitude_error": att - true_at,
        "gyro": gyro,
        "gyro_time": t - d.gyro_delay,
        "position_error": d.position,
        "draw": d,
    }


def parse_sensors(r, *, where: str) -> SensorModel:
    """The ``[sensors]`` table of a scenario file (``r``: the scenario's key reader).

    ``sensors.preset`` names a :data:`SENSOR_PRESETS` entry and every other key is then
    optional (it overrides the preset); without a preset every key is required.
    """
    data = r.data.get("sensors")
    if not isinstance(data, dict):
        raise ValueError(f"{where}: sensors must be a table")
    base = None
    if "preset" in data:
        name = r.text("sensors.preset", tuple(SENSOR_PRESETS))
        base = SENSOR_PRESETS[name]
    changes: dict = {}
    for key, (attr, unit) in _FILE_KEYS.items():
        full = f"sensors.{key}"
        if base is not None and key not in data:
            continue
        scale = _FILE_SCALE[unit]
        hi = _FILE_HI[unit]
        inf_ok = attr in _INF_OK
        if isinstance(getattr(SensorModel, attr), tuple):
            v = r.vec(full, lo=0.0, hi=hi, allow_inf=inf_ok)
            changes[attr] = tuple(x * scale for x in v)
        else:
            v = r.num(full, lo=0.0, hi=hi, lo_open=attr == "target_range", allow_inf=inf_ok)
            changes[attr] = v * scale
    if base is None:
        return SensorModel(name="custom", **changes)
    return base.replace(name=base.name if not changes else f"{base.name}+custom", **changes)
