"""Scenario files: every parameter of a simulated flight (and of Table 1) in one TOML file.

Angles are in **degrees in the file** and radians in :class:`Scenario`; all other
quantities are SI and carry their unit in the key name. Every key is required
(the shipped ``weak.toml`` and ``strong.toml`` in ``steadyaim/scenarios`` are the
templates) and unknown keys are rejected; :func:`load_scenario` raises ``ValueError``
naming the first missing, unknown, mistyped or out-of-range field, e.g.
``scenario file weak.toml: ins.noise_std_deg must be >= 0; got -1``.
See ``docs/simulation.md`` for the meaning of each key.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from steadyaim._validate import MAX_CONFIG_BYTES
from steadyaim.conventions import SEQUENCES
from steadyaim.io.files import read_toml
from steadyaim.sim.sensors import SensorModel, legacy_sensor_model, parse_sensors
from steadyaim.sim.uav import MAX_STEP_TIMES_RATE, Airframe, Autopilot, fastest_mode

__all__ = ["Scenario", "load_scenario", "preset_scenario", "parse_scenario", "PRESETS",
           "check_integration_step", "as_scenario"]

#: Longest aiming window, s (``simulation.duration_s`` and ``simulate_flight(duration=)``).
MAX_DURATION_S = 3600.0

#: Names of the scenarios shipped in ``steadyaim/scenarios``.
PRESETS: tuple[str, ...] = ("weak", "strong")

_D = math.radians


@dataclass(frozen=True)
class Scenario:
    """A simulated flight and the paper's Table 1 settings (SI units, radians).

    Attributes
    ----------
    name, description : str
    duration : float
        Length of the aiming window (Table 1: 60 s), s.
    lead_in : float
        Time simulated before the window, s; the flight is ``lead_in + duration``
        long and the window is ``t >= lead_in``.
    rate : float
        INS / simulation output rate, Hz.
    substeps : int
        RK4 steps per output sample.
    attitude : tuple of 3 float
        Undisturbed UAV attitude (yaw, pitch, roll), rad, sequence ``"zxy"``; also
        the autopilot's set point (Table 1 "true value of the turntable coordinates").
    airframe : Airframe
    autopilot : Autopilot
    altitude : float
        Height above ground, m (sets the Dryden intensities and scale lengths).
    w20 : float
        Wind speed at 20 ft, m/s (Dryden intensity).
    turbulence : bool
        Dryden turbulence on.
    gust_onset, gust_length : float
        Discrete-gust onset time (s, from the flight start) and length ``d_m`` (m).
    gust_amplitude : tuple of 3 float
        Discrete-gust amplitude ``V_m`` along body x, y, z, m/s.
    ins_noise_std : tuple of 3 float
        White attitude noise (Table 1 "standard deviation of attitude angle"), rad.
    ins_error_std : float
        Attitude-angle error (Table 1: 0.3°), rad, a first-order Gauss-Markov
        process per axis with correlation time ``ins_error_tau`` (``0``: white,
        ``inf``: a constant per flight).
    ins_error_tau : float
        s, >= 0 or ``inf``.
    gyro_noise_std : float
        White gyro noise per sample, rad/s.
    mount : tuple of 3 float
        Installation error L3 = ``C_turntable_from_body`` as (yaw, pitch, roll), rad.
    mount_sequence : str
    target_azimuth, target_pitch : float
        The line of sight to hold, geographic frame (azimuth clockwise from North,
        pitch up), rad.
    initial_estimate : tuple of 3 float
        Table 1 initial estimate of the turntable coordinates, rad.
    kalman_P0, kalman_Q, kalman_R : float
        Table 1 filter settings, **deg²** as the paper gives them.
    turbulence_axes : {"body", "wind"}
        Axes of the Dryden components: ``"wind"`` (MIL-HDBK-1797 low altitude: u along
        the horizontal mean wind, v horizontal across it, w vertical; the shipped presets),
        rotated into body axes with the set-point attitude, or ``"body"`` (u along body y,
        v along x, w along z: the default when the optional key
        ``wind.turbulence_axes`` is absent).
    mean_wind_from : float
        Azimuth the mean wind blows *from*, rad (``wind.mean_wind_from_deg``; needed with
        ``turbulence_axes = "wind"``).
    rotational_turbulence : bool
        MIL-F-8785C rotational gusts p_g, q_g, r_g (optional key ``wind.rotational``,
        default false when absent; the shipped presets set it), acting through the
        aerodynamic damping.
    sensors : SensorModel or None
        The ``[sensors]`` table (:mod:`steadyaim.sim.sensors`): coloured attitude
        errors, gyro errors, position error, latency. None (the shipped presets): the
        ``[ins]`` table's Table 1 model, simulated exactly as before. With a sensor
        model the ``ins_*`` fields hold its nearest Table-1-style summary (white σ,
        mean Gauss-Markov σ and τ, gyro σ per sample) for code that reads them.
    """

    name: str
    description: str
    duration: float
    lead_in: float
    rate: float
    substeps: int
    attitude: tuple[float, float, float]
    airframe: Airframe
    autopilot: Autopilot
    altitude: float
    w20: float
    turbulence: bool
    gust_onset: float
    gust_length: float
    gust_amplitude: tuple[float, float, float]
    ins_noise_std: tuple[float, float, float]
    ins_error_std: float
    ins_error_tau: float
    gyro_noise_std: float
    mount: tuple[float, float, float]
    mount_sequence: str
    target_azimuth: float
    target_pitch: float
    initial_estimate: tuple[float, float, float]
    kalman_P0: float
    kalman_Q: float
    kalman_R: float
    source: str = field(default="", compare=False)
    sensors: SensorModel | None = None
    turbulence_axes: str = "body"
    mean_wind_from: float = 0.0
    rotational_turbulence: bool = False

    @property
    def dt(self) -> float:
        """Sample interval, s."""
        return 1.0 / self.rate

    @property
    def error_model(self) -> SensorModel:
        """The sensor model the flight is simulated with (``[sensors]``, or the
        :func:`~steadyaim.sim.sensors.legacy_sensor_model` of ``[ins]``)."""
        if self.sensors is not None:
            return self.sensors
        return legacy_sensor_model(self)

    @property
    def error_model_name(self) -> str:
        """``"ins_table1"`` for the ``[ins]`` table (white/GM Table 1 model), else the
        sensor model's name."""
        if self.sensors is None:
            tau = self.ins_error_tau
            kind = "white" if tau == 0 else ("constant" if math.isinf(tau) else f"gm{tau:g}s")
            return f"ins_table1_{kind}"
        return self.sensors.name

    def with_sensors(self, sensors: SensorModel | None) -> Scenario:
        """A copy simulated with ``sensors`` (None: back to the ``[ins]`` table)."""
        if sensors is None:
            return replace(self, sensors=None)
        return replace(self, sensors=sensors, **_ins_summary(sensors, self.rate))

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return replace(self, **changes)


def _ins_summary(m: SensorModel, rate: float) -> dict:
    """Table-1-style ``ins_*`` fields summarising a sensor model."""
    gm = [x for x in m.attitude_gm_std]
    taus = [t for t, s in zip(m.attitude_gm_tau, gm) if s > 0] or [0.0]
    return {
        "ins_noise_std": tuple(float(x) for x in m.attitude_white_std),
        "ins_error_std": float(math.sqrt(sum(x * x for x in gm) / 3.0)),
        "ins_error_tau": float(max(taus)),
        "gyro_noise_std": float(m.gyro_sample_std(rate)),
    }


def check_integration_step(rate: float, substeps: int, airframe: Airframe, autopilot: Autopilot,
                           *, where: str = "scenario") -> None:
    """ValueError naming ``simulation.substeps`` if the RK4 step is too long for the UAV.

    The step ``1 / (rate substeps)`` times the fastest attitude mode
    (:func:`steadyaim.sim.uav.fastest_mode`) must be <= :data:`MAX_STEP_TIMES_RATE`;
    beyond it the integration loses accuracy and then diverges to NaN.
    """
    lam = fastest_mode(airframe, autopilot)
    h = 1.0 / (rate * substeps)
    if lam * h > MAX_STEP_TIMES_RATE:
        need = math.ceil(lam / (rate * MAX_STEP_TIMES_RATE))
        raise ValueError(
            f"{where}: simulation.substeps = {substeps} at simulation.rate_hz = {rate:g} is an "
            f"RK4 step of {h * 1e3:.3g} ms, too long for the UAV's fastest attitude mode "
            f"({lam:.1f} rad/s, autopilot + aerodynamic damping); use simulation.substeps "
            f">= {need}")


class _Reader:
    def __init__(self, data: dict, where: str):
        self.data = data
        self.where = where
        self.read: set[str] = set()

    def unknown(self) -> list[str]:
        """Keys in the file that no field read (a misspelt key would be ignored otherwise)."""
        out = []

        def walk(node, prefix):
            for k, v in node.items():
                key = f"{prefix}{k}"
                if isinstance(v, dict):
                    walk(v, key + ".")
                elif key not in self.read:
                    out.append(key)

        walk(self.data, "")
        return out

    def _get(self, key: str):
        self.read.add(key)
        node = self.data
        parts = key.split(".")
        for i, p in enumerate(parts):
            if not isinstance(node, dict) or p not in node:
                raise ValueError(f"{self.where}: missing field {key!r}")
            node = node[p]
            if i < len(parts) - 1 and not isinstance(node, dict):
                raise ValueError(f"{self.where}: {'.'.join(parts[: i + 1])} must be a table")
        return node

    def _err(self, key, msg, v):
        return ValueError(f"{self.where}: {key} {msg}; got {v!r}")

    def _bounds(self, key, v, lo, hi, lo_open):
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self._err(key, f"must be {'>' if lo_open else '>='} {lo:g}", v)
        if hi is not None and v > hi:
            raise self._err(key, f"must be <= {hi:g}", v)

    def num(self, key, *, lo=None, hi=None, lo_open=False, allow_inf=False) -> float:
        v = self._get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self._err(key, "must be a number", v)
        v = float(v)
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            raise self._err(key, "must be finite", v)
        self._bounds(key, v, lo, hi, lo_open)
        return v

    def vec(self, key, *, lo=None, hi=None, lo_open=False,
            allow_inf=False) -> tuple[float, float, float]:
        n = 3  # every vector in a scenario file is a 3-vector
        v = self._get(key)
        if not isinstance(v, list) or len(v) != n:
            raise self._err(key, f"must be a list of {n} numbers", v)
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or math.isnan(x) or (
                    math.isinf(x) and not (allow_inf and x > 0)):
                raise self._err(f"{key}[{i}]", "must be a finite number", x)
            self._bounds(f"{key}[{i}]", x, lo, hi, lo_open)
            out.append(float(x))
        return out[0], out[1], out[2]

    def text(self, key, choices=None) -> str:
        v = self._get(key)
        if not isinstance(v, str):
            raise self._err(key, "must be a string", v)
        if choices is not None and v not in choices:
            raise self._err(key, f"must be one of {', '.join(map(repr, choices))}", v)
        return v

    def flag(self, key) -> bool:
        v = self._get(key)
        if not isinstance(v, bool):
            raise self._err(key, "must be true or false", v)
        return v

    def integer(self, key, *, lo=1, hi=1000) -> int:
        v = self._get(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self._err(key, "must be an integer", v)
        if not lo <= v <= hi:
            raise self._err(key, f"must be within {lo}..{hi}", v)
        return v


def _rad3(v) -> tuple[float, float, float]:
    a, b, c = (math.radians(x) for x in v)
    return a, b, c


def parse_scenario(data: dict, *, where: str = "scenario") -> Scenario:
    """Build a :class:`Scenario` from the parsed TOML ``data`` (degrees in, radians out).

    ``where`` prefixes every error message (the file name).
    """
    r = _Reader(data, where)
    att = r.vec("uav.attitude_deg", lo=-360, hi=360)
    if abs(att[1]) >= 89.0:
        raise ValueError(f"{where}: uav.attitude_deg[1] (pitch) must be within ±89; got {att[1]!r}")
    airframe = Airframe(
        inertia=r.vec("uav.inertia_kgm2", lo=0, lo_open=True),
        airspeed=r.num("uav.airspeed_mps", lo=1.0, hi=150.0),
        air_density=r.num("uav.air_density_kgm3", lo=0.3, hi=1.5),
        wing_area=r.num("uav.wing_area_m2", lo=0, lo_open=True, hi=100.0),
        span=r.num("uav.span_m", lo=0, lo_open=True, hi=100.0),
        chord=r.num("uav.chord_m", lo=0, lo_open=True, hi=20.0),
        cm_alpha=r.num("uav.cm_alpha_per_rad", lo=-10.0, hi=10.0),
        cl_beta=r.num("uav.cl_beta_per_rad", lo=-10.0, hi=10.0),
        cn_beta=r.num("uav.cn_beta_per_rad", lo=-10.0, hi=10.0),
        damping=r.vec("uav.damping_per_rad", lo=0.0),
    )
    autopilot = Autopilot(
        natural_frequency=r.vec("autopilot.natural_frequency_radps", lo=0, lo_open=True, hi=100.0),
        damping_ratio=r.vec("autopilot.damping_ratio", lo=0, lo_open=True, hi=5.0),
    )
    rate = r.num("simulation.rate_hz", lo=1.0, hi=2000.0)
    duration = r.num("simulation.duration_s", lo=0, lo_open=True, hi=MAX_DURATION_S)
    lead_in = r.num("simulation.lead_in_s", lo=0.0, hi=3600.0)
    substeps = r.integer("simulation.substeps", lo=1, hi=100)
    altitude = r.num("wind.altitude_m", lo=10 * 0.3048, hi=1000 * 0.3048)
    w20 = r.num("wind.w20_mps", lo=0.0, hi=50.0)
    turbulence = r.flag("wind.turbulence")
    wind_raw = data.get("wind")
    wind_tab = wind_raw if isinstance(wind_raw, dict) else {}
    taxes = "body"
    wfrom = 0.0
    if "turbulence_axes" in wind_tab:
        taxes = r.text("wind.turbulence_axes", ("body", "wind"))
    rot = r.flag("wind.rotational") if "rotational" in wind_tab else False
    if taxes == "wind" or "mean_wind_from_deg" in wind_tab:
        wfrom = _D(r.num("wind.mean_wind_from_deg", lo=-360.0, hi=360.0))
    onset = r.num("wind.gust.onset_s", lo=0.0, hi=3600.0)
    length = r.num("wind.gust.length_m", lo=0, lo_open=True, hi=10000.0)
    amp = r.vec("wind.gust.amplitude_mps", lo=-50.0, hi=50.0)
    sensors = None
    if "sensors" in data:
        if "ins" in data:
            raise ValueError(f"{where}: give either an [ins] table (Table 1 model) or a "
                             "[sensors] table (docs/simulation.md), not both")
        sensors = parse_sensors(r, where=where)
        summ = _ins_summary(sensors, rate)
        noise = tuple(math.degrees(x) for x in summ["ins_noise_std"])
        err = math.degrees(summ["ins_error_std"])
        tau = summ["ins_error_tau"]
        gyro = math.degrees(summ["gyro_noise_std"])
    else:
        noise = r.vec("ins.noise_std_deg", lo=0.0, hi=10.0)
        err = r.num("ins.attitude_error_std_deg", lo=0.0, hi=10.0)
        tau = r.num("ins.attitude_error_tau_s", lo=0.0, allow_inf=True)
        gyro = r.num("ins.gyro_noise_std_dps", lo=0.0, hi=100.0)
    mount = r.vec("mount.angles_deg", lo=-180.0, hi=180.0)
    if abs(mount[1]) > 90.0:  # the rule of --mount and mount_matrix: pitch within ±90°
        raise r._err("mount.angles_deg[1]", "(the mount pitch) must be within ±90°", mount[1])
    mseq = r.text("mount.sequence", SEQUENCES)
    taz = r.num("target.azimuth_deg", lo=-360.0, hi=360.0)
    tel = r.num("target.pitch_deg", lo=-90.0, hi=90.0)
    x0 = r.vec("kalman.initial_estimate_deg", lo=-360.0, hi=360.0)
    P0 = r.num("kalman.P0_deg2", lo=0, lo_open=True)
    Q = r.num("kalman.Q_deg2", lo=0.0)
    R = r.num("kalman.R_deg2", lo=0, lo_open=True)
    name = r.text("scenario.name")
    desc = r.text("scenario.description")
    extra = r.unknown()
    if extra:
        raise ValueError(
            f"{where}: unknown field {extra[0]!r} (misspelt? the keys are listed in "
            "docs/simulation.md)")
    check_integration_step(rate, substeps, airframe, autopilot, where=where)
    return Scenario(
        name=name,
        description=desc,
        duration=duration,
        lead_in=lead_in,
        rate=rate,
        substeps=substeps,
        attitude=_rad3(att),
        airframe=airframe,
        autopilot=autopilot,
        altitude=altitude,
        w20=w20,
        turbulence=turbulence,
        gust_onset=onset,
        gust_length=length,
        gust_amplitude=amp,
        ins_noise_std=_rad3(noise),
        ins_error_std=_D(err),
        ins_error_tau=tau,
        gyro_noise_std=_D(gyro),
        mount=_rad3(mount),
        mount_sequence=mseq,
        target_azimuth=_D(taz),
        target_pitch=_D(tel),
        initial_estimate=_rad3(x0),
        kalman_P0=P0,
        kalman_Q=Q,
        kalman_R=R,
        source=where,
        sensors=sensors,
        turbulence_axes=taxes,
        mean_wind_from=wfrom,
        rotational_turbulence=rot,
    )


def load_scenario(path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ValueError
        The file is missing or not TOML, or a field is missing, mistyped or out
        of range (the message names the field, e.g. ``wind.gust.onset_s``).

    Examples
    --------
    The shipped presets are such files:

    >>> import steadyaim as sa
    >>> from steadyaim.sim.scenario import preset_path
    >>> sa.load_scenario(preset_path("strong")) == sa.preset_scenario("strong")
    True
    """
    p = Path(path)
    # a regular UTF-8 file of at most 1 MiB (no /dev/zero, FIFO or directory), valid TOML
    data = read_toml(path, "scenario file", max_bytes=MAX_CONFIG_BYTES)
    return parse_scenario(data, where=f"scenario file {p.name}")


def preset_scenario(name: str) -> Scenario:
    """One of the shipped scenarios (:data:`PRESETS`): ``"weak"`` or ``"strong"`` wind.

    Examples
    --------
    The presets carry Table 1 of the paper:

    >>> import math
    >>> import steadyaim as sa
    >>> s = sa.preset_scenario("weak")
    >>> [round(math.degrees(a), 9) for a in s.initial_estimate]
    [120.2, 60.1, 80.0]
    >>> s.duration, s.kalman_P0, s.kalman_Q, s.kalman_R
    (60.0, 1.0, 0.0001, 0.09)

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, Sec. IV.A and Table 1.
    """
    text = resources.files("steadyaim").joinpath(_preset_file(name)).read_text()
    return parse_scenario(tomllib.loads(text), where=f"scenario {name}.toml")


def as_scenario(scenario, name: str = "scenario") -> Scenario:
    """``scenario`` itself, or the shipped scenario of that preset name (``"weak"``).

    Another string is a ValueError listing the presets; anything else a TypeError (a
    file path is :func:`load_scenario`'s, never guessed here).
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str):
        if scenario not in PRESETS:
            raise ValueError(f"{name} must be a Scenario or a preset name "
                             f"({', '.join(map(repr, PRESETS))}); got {scenario!r} (a file: "
                             "load_scenario(path))")
        return preset_scenario(scenario)
    raise TypeError(f"{name} must be a Scenario or a preset name "
                    f"({', '.join(map(repr, PRESETS))}); got {type(scenario).__name__}")


def _preset_file(name: str) -> str:
    """``scenarios/<name>.toml``, the package resource of a shipped scenario."""
    if name not in PRESETS:
        raise ValueError(f"name must be one of {', '.join(map(repr, PRESETS))}; got {name!r}")
    return f"scenarios/{name}.toml"


def preset_path(name: str) -> Path:
    """Filesystem path of a shipped scenario file (for copying and editing)."""
    return Path(str(resources.files("steadyaim").joinpath(_preset_file(name))))
