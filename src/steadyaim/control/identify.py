"""Identification of a one-axis gimbal plant from a real bench recording.

The recording is read by :func:`steadyaim.io.bench.load_bench_recording` (and an
identified preset written by :func:`steadyaim.io.bench.write_bench_preset`); this module
computes on it and touches no file but the shipped preset. The model (second order plus
dead time, ZOH input, exact discretisation; a fractional dead time interpolates the held
input linearly, so the residual is smooth in ``tau``), the output-error fit and its
caveats: docs/stabilization.md, "Bench plant identified from a real recording".
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from importlib import resources

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares

from steadyaim._validate import check_fields

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

__all__ = [
    "BenchPlantModel",
    "IdentificationResult",
    "simulate_bench_plant",
    "identify_bench_plant",
    "bench_plant_preset",
    "PARAM_NAMES",
    "NUISANCE_NAMES",
    "FIRMWARE_GAINS",
    "bench_reference",
    "simulate_bench_closed_loop",
    "run_bench_identification",
]

#: Plant parameters, in the order of the Jacobian's first columns.
PARAM_NAMES = ("gain", "omega_n", "zeta", "delay_s", "command_offset_deg")
#: The nuisance parameter fitted with them (last Jacobian column).
NUISANCE_NAMES = ("gyro_drift_dps",)


@dataclass(frozen=True)
class BenchPlantModel:
    """Second-order-plus-dead-time model of the bench gimbal axis (see module docstring):
    static ``gain`` K (deg of angle per deg of command), natural frequency ``omega_n``
    (rad/s), damping ratio ``zeta``, dead time ``delay_s`` (s), ``command_offset_deg`` u0
    (the command at which the angle is zero) and the sample interval ``dt`` it was
    identified at (s; the input is held over it)."""

    gain: float
    omega_n: float
    zeta: float
    delay_s: float
    command_offset_deg: float
    dt: float = 0.005

    def __post_init__(self):
        check_fields(self, ("gain", "omega_n", "dt"), ("zeta", "delay_s"))
        if not math.isfinite(self.command_offset_deg):
            raise ValueError("command_offset_deg must be finite")

    def discrete(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH discretisation ``x[k+1] = Ad x[k] + Bd (u - u0)``, x = (angle, rate)."""
        return _discretise(self.gain, self.omega_n, self.zeta, self.dt)


def _discretise(gain, wn, zeta, dt):
    A = np.array([[0.0, 1.0, 0.0], [-wn * wn, -2 * zeta * wn, gain * wn * wn], [0.0, 0.0, 0.0]])
    E = expm(A * dt)
    return E[:2, :2], E[:2, 2]


def _delayed_input(u: np.ndarray, delay_samples: float, u_before: float) -> np.ndarray:
    """``u`` held per sample, delayed by a fractional number of samples (linear interpolation)."""
    d = int(math.floor(delay_samples))
    f = delay_samples - d
    pad = np.concatenate([np.full(d + 1, u_before), u])
    n = u.shape[0]
    a = pad[1 : n + 1]  # u[k - d]
    b = pad[0:n]  # u[k - d - 1]
    return (1.0 - f) * a + f * b


def _simulate(gain, wn, zeta, delay_s, u0, dt, u, x0):
    Ad, Bd = _discretise(gain, wn, zeta, dt)
    ud = _delayed_input(u - u0, delay_s / dt, x0[0] / gain)
    n = u.shape[0]
    out = np.empty(n)
    x = np.array(x0, dtype=float)
    for k in range(n):
        out[k] = x[0]
        x = Ad @ x + Bd * ud[k]
    return out


def simulate_bench_plant(model: BenchPlantModel, command_deg, *, angle0_deg=0.0, rate0_dps=0.0):
    """Simulate the angle (deg) from a command sequence sampled at ``model.dt``.

    Before the first sample the command is taken as the one that holds
    ``angle0_deg`` (the plant at rest).

    ``command_deg`` (N,), ``angle0_deg`` and ``rate0_dps`` the initial angle (deg) and
    rate (deg/s); returns the angle (N,) in degrees at each sample instant.
    """
    u = np.asarray(command_deg, dtype=float)
    if u.ndim != 1 or not np.all(np.isfinite(u)):
        raise ValueError("command_deg must be a finite 1-D array")
    m = model
    return _simulate(m.gain, m.omega_n, m.zeta, m.delay_s, m.command_offset_deg, m.dt, u,
                     (float(angle0_deg), float(rate0_dps)))


@dataclass(frozen=True)
class IdentificationResult:
    """Outcome of :func:`identify_bench_plant`: the ``model``, one standard error per name
    of :data:`PARAM_NAMES` + :data:`NUISANCE_NAMES` (``stderr``, same units), the fitted
    drift of the gyro-integrated angle (``gyro_drift_dps``), the RMS and max of measured
    minus simulated angle (deg), the ``simulated_deg`` (N,) angle, the (6, 6) parameter
    ``correlation`` and ``n_samples``."""

    model: BenchPlantModel
    stderr: dict
    gyro_drift_dps: float
    rms_error_deg: float
    max_error_deg: float
    simulated_deg: np.ndarray
    correlation: np.ndarray
    n_samples: int

    def summary(self) -> dict:
        """JSON-ready summary: parameters with standard errors and the fit error."""
        p = asdict(self.model)
        return {
            "parameters": {k: p[k] for k in PARAM_NAMES},
            "gyro_drift_dps": self.gyro_drift_dps,
            "stderr": dict(self.stderr),
            "dt": self.model.dt,
            "rms_error_deg": self.rms_error_deg,
            "max_error_deg": self.max_error_deg,
            "n_samples": self.n_samples,
        }


def identify_bench_plant(rec, *, x0=None) -> IdentificationResult:
    """Fit :class:`BenchPlantModel` to a recording by output-error least squares.

    ``rec``: a :class:`steadyaim.io.bench.BenchRecording`, or any record with its arrays
    (``t``, ``angle_deg``, ``rate_dps``, ``command_deg``) and ``dt``; ``x0``: 6 starting
    values in the order of :data:`PARAM_NAMES` + :data:`NUISANCE_NAMES` (default: a guess
    from the recording's steady states).

    Examples
    --------
    Data simulated from a known model are fitted back to it:

    >>> import numpy as np
    >>> from steadyaim.control.identify import (BenchPlantModel, identify_bench_plant,
    ...                                         simulate_bench_plant)
    >>> from steadyaim.io.bench import BenchRecording
    >>> t = np.arange(200) * 0.005
    >>> u = np.where((t % 0.5) < 0.25, 12.0, 7.0)  # steps of the command, deg
    >>> true = BenchPlantModel(gain=0.9, omega_n=80.0, zeta=0.3, delay_s=0.0,
    ...                        command_offset_deg=7.0, dt=0.005)
    >>> y = simulate_bench_plant(true, u)
    >>> rate = np.gradient(y, t)
    >>> rate[0] = 0.0  # it starts at rest
    >>> rec = BenchRecording(t, y, rate, np.zeros_like(t), u)
    >>> m = identify_bench_plant(rec).model
    >>> print(f"{m.gain:.4f} {m.omega_n:.2f} {m.zeta:.4f} {m.command_offset_deg:.3f}")
    0.9000 80.00 0.3000 7.000

    References
    ----------
    .. [1] L. Ljung, "System Identification: Theory for the User", 2nd ed.,
       Prentice Hall, 1999 (output-error models, Ch. 4 and 7).
    """
    dt = rec.dt
    jitter = np.max(np.abs(np.diff(rec.t) - dt))
    if jitter > 0.05 * dt:
        raise ValueError(f"rec.t is not evenly sampled (jitter {jitter:.2e} s)")
    y = rec.angle_deg
    u = rec.command_deg
    xinit = (float(y[0]), float(rec.rate_dps[0]))
    if x0 is None:
        # static map from the quiet samples: angle = K (u - u0)
        quiet = np.abs(rec.rate_dps) < 2.0
        K, c = np.polyfit(u[quiet], y[quiet], 1)
        x0 = (K, 60.0, 0.5, dt, -c / K, 0.0)
    lo = np.array([1e-3, 1.0, 0.0, 0.0, -np.inf, -np.inf])
    hi = np.array([10.0, 2000.0, 5.0, 10 * dt, np.inf, np.inf])
    tt = rec.t - rec.t[0]

    def resid(p):
        return _simulate(p[0], p[1], p[2], p[3], p[4], dt, u, xinit) + p[5] * tt - y

    sol = least_squares(resid, np.asarray(x0, float), bounds=(lo, hi), x_scale="jac",
                        diff_step=1e-6, method="trf")
    r = sol.fun
    n, k = r.size, sol.x.size
    s2 = float(r @ r) / (n - k)
    J = sol.jac
    cov = s2 * np.linalg.pinv(J.T @ J)
    se = np.sqrt(np.diag(cov))
    corr = cov / np.outer(se, se)
    gain, omega_n, zeta, delay_s, command_offset = map(float, sol.x[:5])
    model = BenchPlantModel(gain, omega_n, zeta, delay_s, command_offset, dt=dt)
    sim = resid(sol.x) + y
    return IdentificationResult(
        model=model,
        stderr={name: float(s) for name, s in zip(PARAM_NAMES + NUISANCE_NAMES, se)},
        gyro_drift_dps=float(sol.x[5]),
        rms_error_deg=float(np.sqrt(np.mean(r * r))),
        max_error_deg=float(np.max(np.abs(r))),
        simulated_deg=sim,
        correlation=corr,
        n_samples=n,
    )


def bench_plant_preset() -> tuple[BenchPlantModel, dict]:
    """The identified bench model shipped in ``steadyaim/data/bench_plant.toml``:
    ``(BenchPlantModel, the file's [fit] table)`` (RMS error, standard errors, source).

    Examples
    --------
    A held command ``u`` settles at the static gain times ``u - u0``:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> from steadyaim.control.identify import simulate_bench_plant
    >>> m, info = sa.bench_plant_preset()
    >>> y = simulate_bench_plant(m, np.full(400, m.command_offset_deg + 5.0))
    >>> bool(abs(y[-1] - 5.0 * m.gain) < 1e-6)
    True
    """
    text = resources.files("steadyaim").joinpath("data/bench_plant.toml").read_text()
    doc = tomllib.loads(text)
    p = doc["model"]
    return BenchPlantModel(**{k: float(p[k]) for k in (*PARAM_NAMES, "dt")}), doc.get("fit", {})


#: The bench firmware's state feedback ``u = -k0 phi - k1 omega - k2 w`` (closed-loop poles at
#: -101, -100, -102 rad/s), from ``record_closed_loop_data_for_matlab.ino`` of the recording.
FIRMWARE_GAINS = (1.473058724086584, 0.021489161153940, -0.354896359596025)


def bench_reference(t, *, step_deg: float = 5.0, period_s: float = 1.0) -> np.ndarray:
    """The recording's reference: ``step_deg`` for the first ``period_s``, 0 for the next, ..."""
    t = np.asarray(t, dtype=float)
    return np.where(np.floor((t - t[0]) / period_s + 1e-9) % 2 == 0, step_deg, 0.0)


def simulate_bench_closed_loop(model: BenchPlantModel, reference_deg, *, integrator0: float,
                               angle0_deg: float = 0.0, gains=FIRMWARE_GAINS) -> dict:
    """Re-run the bench firmware's closed loop on the identified model.

    The firmware integrates its gyro into ``phi``, integrates ``r - phi`` into
    ``w`` and commands ``u = -k0 phi - k1 omega - k2 w`` every sample (held, with
    the model's dead time). Only the reference and the initial integrator come
    from the recording, so agreement with the recorded angle checks the model
    in closed loop, independently of the open-loop fit. ``reference_deg`` (N,),
    ``integrator0`` the firmware's ``w`` before the first sample, ``gains`` (k0, k1, k2).
    Returns the firmware's variables ``angle_deg``, ``rate_dps``, ``command_deg`` ((N,)).
    """
    r = np.asarray(reference_deg, dtype=float)
    k0, k1, k2 = (float(g) for g in gains)
    m = model
    Ad, Bd = m.discrete()
    dt = m.dt
    ds = m.delay_s / dt
    d = int(math.floor(ds))
    f = ds - d
    n = r.shape[0]
    x = np.array([float(angle0_deg), 0.0])
    hist = [x[0] / m.gain] * (d + 2)  # held command minus offset, newest last
    phi = float(angle0_deg)
    w = float(integrator0)
    out_phi = np.empty(n)
    out_om = np.empty(n)
    out_u = np.empty(n)
    for k in range(n):
        om = x[1]
        phi = phi + om * dt
        w = w + r[k] - phi
        u = -k0 * phi - k1 * om - k2 * w
        out_phi[k], out_om[k], out_u[k] = phi, om, u
        hist.append(u - m.command_offset_deg)
        hist.pop(0)
        ud = (1.0 - f) * hist[-1 - d] + f * hist[-2 - d]
        x = Ad @ x + Bd * ud
    return {"angle_deg": out_phi, "rate_dps": out_om, "command_deg": out_u}


def run_bench_identification(rec):
    """Identify the bench plant of ``rec`` (:func:`steadyaim.io.bench.load_bench_recording`)
    and re-run the firmware loop on it: ``(IdentificationResult, closed-loop angle (N,) deg,
    summary)``, the summary :meth:`IdentificationResult.summary` plus
    ``closed_loop_rms_error_deg`` and ``closed_loop_max_error_deg``."""
    res = identify_bench_plant(rec)
    ref = bench_reference(rec.t)
    cl = simulate_bench_closed_loop(res.model, ref,
                                    integrator0=rec.integrator[0] - (ref[0] - rec.angle_deg[0]),
                                    angle0_deg=rec.angle_deg[0])
    e = cl["angle_deg"] - rec.angle_deg
    out = res.summary()
    out["closed_loop_rms_error_deg"] = float(np.sqrt(np.mean(e * e)))
    out["closed_loop_max_error_deg"] = float(np.max(np.abs(e)))
    return res, cl["angle_deg"], out
