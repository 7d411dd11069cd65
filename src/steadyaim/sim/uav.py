"""UAV rotational dynamics: a rigid body, gust moments and a PD attitude-hold autopilot.

Axes and matrices follow :mod:`steadyaim.conventions` (body x right, y forward,
z up; ``C_body_from_geo`` passive). The state is the attitude quaternion
``q_geo_from_body`` (wxyz) and the body rate ω (rad/s, body axes), integrated with classical
RK4, the inputs held over a sample: ``q̇ = ½ q ⊗ (0, ω)``, ``J ω̇ = M_ap + M_gust + M_damp −
ω × Jω``. The autopilot, gust-moment and damping terms:
docs/simulation.md#uav-rotational-dynamics-and-autopilot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from steadyaim.geometry.rotations import (
    attitude_matrix,
    euler_from_matrix,
    matrix_from_rotvec,
    quat_from_matrix,
)

__all__ = [
    "Airframe",
    "Autopilot",
    "gust_moment_matrix",
    "damping_coefficients",
    "attitude_error_body",
    "simulate_attitude",
    "steady_state_gust",
    "fastest_mode",
    "MAX_STEP_TIMES_RATE",
]

#: Largest RK4 step times the fastest attitude mode, ``h |λ|max``. RK4 is stable up to
#: 2.78 on the real axis (the presets at 11 Hz, 1 substep: NaN); at 2 the attitude of a
#: whole preset flight differs from a 64x finer integration by < 0.015 deg.
MAX_STEP_TIMES_RATE = 2.0


@dataclass(frozen=True)
class Airframe:
    """Rigid-body and aerodynamic parameters of the UAV (SI).

    Attributes
    ----------
    inertia : tuple of 3 float
        Principal moments of inertia about body x (pitch), y (roll), z (yaw), kg m².
    airspeed : float
        True airspeed, m/s.
    air_density : float
        kg/m³.
    wing_area, span, chord : float
        m², m, m.
    cm_alpha, cl_beta, cn_beta : float
        Static stability derivatives, 1/rad.
    damping : tuple of 3 float
        Magnitudes of the damping derivatives ``(C_mq, C_lp, C_nr)``, 1/rad.
    """

    inertia: tuple[float, float, float] = (0.9, 0.7, 1.5)
    airspeed: float = 20.0
    air_density: float = 1.225
    wing_area: float = 0.8
    span: float = 2.5
    chord: float = 0.32
    cm_alpha: float = -0.6
    cl_beta: float = -0.05
    cn_beta: float = 0.06
    damping: tuple[float, float, float] = (8.0, 0.45, 0.1)

    @property
    def dynamic_pressure(self) -> float:
        return 0.5 * self.air_density * self.airspeed**2


@dataclass(frozen=True)
class Autopilot:
    """PD attitude hold: natural frequency (rad/s) and damping ratio per body axis (x, y, z)."""

    natural_frequency: tuple[float, float, float] = (6.0, 8.0, 6.0)
    damping_ratio: tuple[float, float, float] = (0.8, 0.8, 0.8)

    @property
    def kp(self) -> np.ndarray:
        return np.asarray(self.natural_frequency, dtype=float) ** 2

    @property
    def kd(self) -> np.ndarray:
        zeta = np.asarray(self.damping_ratio, float)
        return 2.0 * zeta * np.asarray(self.natural_frequency, float)


def fastest_mode(af: Airframe, ap: Autopilot) -> float:
    """Largest |eigenvalue| (rad/s) of the linearised attitude loops, over the three axes.

    Per body axis ``s² + (K_d + D/J) s + K_p = 0`` (autopilot PD plus aerodynamic
    damping); the RK4 step must be short against it (:data:`MAX_STEP_TIMES_RATE`).
    """
    b = ap.kd + damping_coefficients(af) / np.asarray(af.inertia, dtype=float)
    c = ap.kp
    disc = b * b - 4.0 * c
    mag = np.where(disc > 0, 0.5 * (b + np.sqrt(np.maximum(disc, 0.0))), np.sqrt(c))
    return float(np.max(mag))


def gust_moment_matrix(af: Airframe) -> np.ndarray:
    """``K_gust`` (3, 3), N·m per m/s: ``M_gust_body = K_gust @ w_gust_body``."""
    qS = af.dynamic_pressure * af.wing_area / af.airspeed
    K = np.zeros((3, 3))
    K[0, 2] = qS * af.chord * af.cm_alpha
    K[1, 0] = -qS * af.span * af.cl_beta
    K[2, 0] = qS * af.span * af.cn_beta
    return K


def damping_coefficients(af: Airframe) -> np.ndarray:
    """Per-axis aerodynamic damping (N·m per rad/s), ``M_damp = -D ⊙ ω``."""
    qS = af.dynamic_pressure * af.wing_area / (2 * af.airspeed)
    lengths = np.array([af.chord, af.span, af.span])
    return qS * lengths**2 * np.abs(np.asarray(af.damping, float))


@njit(cache=True, inline="always", error_model="numpy")
def _err_vec(C, Csp):  # pragma: no cover - compiled
    # E = C_body_from_sp = C @ Csp^T; body rotated by δ from sp: E = exp(-[δ]x)
    e00 = C[0, 0] * Csp[0, 0] + C[0, 1] * Csp[0, 1] + C[0, 2] * Csp[0, 2]
    e11 = C[1, 0] * Csp[1, 0] + C[1, 1] * Csp[1, 1] + C[1, 2] * Csp[1, 2]
    e22 = C[2, 0] * Csp[2, 0] + C[2, 1] * Csp[2, 1] + C[2, 2] * Csp[2, 2]
    e01 = C[0, 0] * Csp[1, 0] + C[0, 1] * Csp[1, 1] + C[0, 2] * Csp[1, 2]
    e10 = C[1, 0] * Csp[0, 0] + C[1, 1] * Csp[0, 1] + C[1, 2] * Csp[0, 2]
    e02 = C[0, 0] * Csp[2, 0] + C[0, 1] * Csp[2, 1] + C[0, 2] * Csp[2, 2]
    e20 = C[2, 0] * Csp[0, 0] + C[2, 1] * Csp[0, 1] + C[2, 2] * Csp[0, 2]
    e12 = C[1, 0] * Csp[2, 0] + C[1, 1] * Csp[2, 1] + C[1, 2] * Csp[2, 2]
    e21 = C[2, 0] * Csp[1, 0] + C[2, 1] * Csp[1, 1] + C[2, 2] * Csp[1, 2]
    tr = e00 + e11 + e22
    c = max(-1.0, min(1.0, 0.5 * (tr - 1.0)))
    ang = math.acos(c)
    vx = 0.5 * (e21 - e12)
    vy = 0.5 * (e02 - e20)
    vz = 0.5 * (e10 - e01)
    s = math.sin(ang)
    f = 1.0 if s < 1e-12 else ang / s
    # E = I - sin θ [n]x + ...  ->  vee(E - E^T)/2 = -sin θ n
    return -f * vx, -f * vy, -f * vz


def attitude_error_body(C_body_from_geo, C_sp_from_geo) -> np.ndarray:
    """Rotation vector ``δ`` (rad, body axes) of the body relative to the set-point attitude.

    The shortest rotation: ``|δ| <= π`` (``C_body_from_geo = exp([δ]×)ᵀ C_sp_from_geo``).

    Parameters
    ----------
    C_body_from_geo, C_sp_from_geo : ndarray, shape (3, 3)

    Returns
    -------
    ndarray, shape (3,)
    """
    C = np.ascontiguousarray(C_body_from_geo, dtype=float)
    S = np.ascontiguousarray(C_sp_from_geo, dtype=float)
    return np.array(_err_vec(C, S))


@njit(cache=True, inline="always", error_model="numpy")
def _quat_to_C_body_from_geo(q, C, s2):  # pragma: no cover - compiled
    # s2 = 1 / |q|^2 normalises on the fly
    r = math.sqrt(s2)
    w, x, y, z = q[0] * r, q[1] * r, q[2] * r, q[3] * r
    # R = C_geo_from_body; C_body_from_geo = R^T
    C[0, 0] = 1 - 2 * (y * y + z * z)
    C[1, 0] = 2 * (x * y - w * z)
    C[2, 0] = 2 * (x * z + w * y)
    C[0, 1] = 2 * (x * y + w * z)
    C[1, 1] = 1 - 2 * (x * x + z * z)
    C[2, 1] = 2 * (y * z - w * x)
    C[0, 2] = 2 * (x * z - w * y)
    C[1, 2] = 2 * (y * z + w * x)
    C[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True, error_model="numpy")
def _deriv(q, om, Csp, J, kp, kd, D, Mg, dq, dom, C):  # pragma: no cover - compiled
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    qn0, qn1, qn2, qn3 = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    _quat_to_C_body_from_geo(q, C, 1.0 / (n * n))
    ex, ey, ez = _err_vec(C, Csp)
    wx, wy, wz = om[0], om[1], om[2]
    # q_dot = 0.5 q ⊗ (0, ω)
    dq[0] = 0.5 * (-qn1 * wx - qn2 * wy - qn3 * wz)
    dq[1] = 0.5 * (qn0 * wx + qn2 * wz - qn3 * wy)
    dq[2] = 0.5 * (qn0 * wy + qn3 * wx - qn1 * wz)
    dq[3] = 0.5 * (qn0 * wz + qn1 * wy - qn2 * wx)
    Jw0, Jw1, Jw2 = J[0] * wx, J[1] * wy, J[2] * wz
    gx = wy * Jw2 - wz * Jw1
    gy = wz * Jw0 - wx * Jw2
    gz = wx * Jw1 - wy * Jw0
    e = (ex, ey, ez)
    g = (gx, gy, gz)
    for i in range(3):
        Map = -J[i] * (kp[i] * e[i] + kd[i] * om[i])
        dom[i] = (Map + Mg[i] - D[i] * om[i] - g[i]) / J[i]


@njit(cache=True, inline="always", error_model="numpy")
def _rk4_stage(q, om, c, kq, kw, qt, wt):  # pragma: no cover - compiled
    """The RK4 stage's state ``(qt, wt) = (q, om) + c (kq, kw)``."""
    for i in range(4):
        qt[i] = q[i] + c * kq[i]
    for i in range(3):
        wt[i] = om[i] + c * kw[i]


# error_model="numpy": a division is the IEEE one, with no Python ZeroDivisionError check
# around it; no divisor here can be zero (|q| > 0, J > 0, nsub >= 1), so the results are
# bit for bit those of the checked build, in half the time (the RK4 loop divides often)
@njit(cache=True, error_model="numpy")
def _simulate(q0, om0, Csp, J, kp, kd, D, Kg, gust, dt, nsub):  # pragma: no cover - compiled
    N = gust.shape[0]
    Cs = np.empty((N, 3, 3))
    rates = np.empty((N, 3))
    q = q0.copy()
    om = om0.copy()
    h = dt / nsub
    k1q, k2q, k3q, k4q = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    k1w, k2w, k3w, k4w = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    qt, wt = np.empty(4), np.empty(3)
    Mg = np.empty(3)
    C = np.empty((3, 3))
    for k in range(N):
        nrm = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
        for i in range(4):
            q[i] /= nrm
        _quat_to_C_body_from_geo(q, C, 1.0)
        for i in range(3):
            for j in range(3):
                Cs[k, i, j] = C[i, j]
            rates[k, i] = om[i]
        for i in range(3):
            Mg[i] = Kg[i, 0] * gust[k, 0] + Kg[i, 1] * gust[k, 1] + Kg[i, 2] * gust[k, 2]
            for j in range(3, gust.shape[1]):  # rotational gusts (a damping moment D ω_g)
                Mg[i] += Kg[i, j] * gust[k, j]
        for _ in range(nsub):
            _deriv(q, om, Csp, J, kp, kd, D, Mg, k1q, k1w, C)
            _rk4_stage(q, om, 0.5 * h, k1q, k1w, qt, wt)
            _deriv(qt, wt, Csp, J, kp, kd, D, Mg, k2q, k2w, C)
            _rk4_stage(q, om, 0.5 * h, k2q, k2w, qt, wt)
            _deriv(qt, wt, Csp, J, kp, kd, D, Mg, k3q, k3w, C)
            _rk4_stage(q, om, h, k3q, k3w, qt, wt)
            _deriv(qt, wt, Csp, J, kp, kd, D, Mg, k4q, k4w, C)
            for i in range(4):
                q[i] += h / 6.0 * (k1q[i] + 2 * k2q[i] + 2 * k3q[i] + k4q[i])
            for i in range(3):
                om[i] += h / 6.0 * (k1w[i] + 2 * k2w[i] + 2 * k3w[i] + k4w[i])
    return Cs, rates


def simulate_attitude(
    attitude0,
    gust_body,
    dt: float,
    *,
    airframe: Airframe,
    autopilot: Autopilot,
    setpoint=None,
    substeps: int = 2,
    gust_rates_body=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the UAV's rotation under a gust time series.

    Parameters
    ----------
    attitude0 : array_like, shape (3,)
        Initial (yaw, pitch, roll), rad, sequence ``"zxy"``; the body starts at rest.
    gust_body : ndarray, shape (N, 3)
        Gust velocity in body axes, m/s, held constant over each sample.
    dt : float
        Sample interval, s; each sample is integrated with ``substeps`` RK4 steps.
    airframe, autopilot
    setpoint : array_like, shape (3,), optional
        Attitude the autopilot holds (default ``attitude0``).
    gust_rates_body : ndarray, shape (N, 3), optional
        Rotational gust (p_g, q_g, r_g as body-axis rates, rad/s): the aerodynamic damping
        acts on the rate relative to the air, ``M_damp = −D ⊙ (ω − ω_g)``.

    Returns
    -------
    C_body_from_geo : ndarray, shape (N, 3, 3)
        Attitude at the start of each sample.
    rates_body : ndarray, shape (N, 3)
        Body rates, rad/s.
    """
    a0 = np.asarray(attitude0, dtype=float)
    sp = a0 if setpoint is None else np.asarray(setpoint, dtype=float)
    C0 = attitude_matrix(*a0)
    Csp = np.ascontiguousarray(attitude_matrix(*sp))
    q0 = quat_from_matrix(C0.T, order="wxyz")  # q_geo_from_body
    gust = np.ascontiguousarray(gust_body, dtype=float)
    Kg = gust_moment_matrix(airframe)
    if gust_rates_body is not None:
        gust = np.ascontiguousarray(np.hstack([gust, np.asarray(gust_rates_body, dtype=float)]))
        Kg = np.ascontiguousarray(np.hstack([Kg, np.diag(damping_coefficients(airframe))]))
    return _simulate(
        np.ascontiguousarray(q0, dtype=float),
        np.zeros(3),
        Csp,
        np.asarray(airframe.inertia, dtype=float),
        autopilot.kp,
        autopilot.kd,
        damping_coefficients(airframe),
        Kg,
        gust,
        float(dt),
        int(substeps),
    )


def steady_state_gust(
    attitude0, deviation, *, airframe: Airframe, autopilot: Autopilot
) -> tuple[np.ndarray, np.ndarray]:
    """Gust amplitude (body x, y, z; m/s) whose quasi-steady response is ``deviation``.

    At rest under a constant gust ``w`` the autopilot balances the gust moment,
    ``J K_p δ = K_gust w``. This solves that for ``w`` (least squares; the
    longitudinal component is zero because it makes no moment) given the
    attitude ``attitude0 + deviation``, and returns ``(w, residual)`` where
    ``residual`` is the deviation (yaw, pitch, roll, rad) the solved gust really
    produces minus the requested one.

    Parameters
    ----------
    attitude0, deviation : array_like, shape (3,)
        (yaw, pitch, roll), rad.
    """
    a0 = np.asarray(attitude0, float)
    target = a0 + np.asarray(deviation, float)
    Csp = attitude_matrix(*a0)
    delta = attitude_error_body(attitude_matrix(*target), Csp)
    M = np.asarray(airframe.inertia) * autopilot.kp * delta
    K = gust_moment_matrix(airframe)
    cols = [0, 2]
    w_sub, *_ = np.linalg.lstsq(K[:, cols], M, rcond=None)
    w = np.zeros(3)
    w[cols] = w_sub
    # the deviation this gust gives: solve J Kp δ = K w for the attitude
    d_eq = K @ w / (np.asarray(airframe.inertia) * autopilot.kp)
    # body rotated by δ (body axes) from the set point: C = exp(-[δ]x) Csp
    C_eq = matrix_from_rotvec(d_eq).T @ Csp
    got = np.array(euler_from_matrix(C_eq))
    return w, got - target
