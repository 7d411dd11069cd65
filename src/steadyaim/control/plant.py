"""Two-joint gimbal plant: azimuth joint, then pitch joint, on a moving base.

The turntable frame T is fixed to the body by the mount L3; the azimuth stage is
``Lz(q_az)`` from T, the pitch stage ``Lx(q_el)`` from it, the boresight the pitch
stage's y axis (eq. 15 with the joint angles). Each joint: inertia, viscous and Coulomb
friction on the relative rate ``v = W + g`` (``W`` the stage's inertial rate, ``g`` the
base-rate coupling), motor torque-speed line, hard stops, encoder quantisation; fixed
sub-steps with stick/slip friction. Equations and defaults: docs/stabilization.md, "Plant".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from steadyaim._validate import check_fields

__all__ = ["JointParams", "GimbalParams", "PlantState", "GimbalPlant"]

# per-joint coefficient columns
_J, _C, _F, _TMAX, _VMAX, _QMIN, _QMAX, _RES = range(8)
# plant state layout: q_az, q_el, v_az, v_el, W_az, W_el
N_PLANT_STATE = 6


@dataclass(frozen=True)
class JointParams:
    """One gimbal joint: ``inertia`` about its axis (kg m²), ``viscous`` friction (N m s/rad),
    ``coulomb`` (and static) friction torque (N m), motor ``torque_max`` (N m) and no-load
    speed relative to the base ``rate_max`` (rad/s; the torque falls linearly to 0 there),
    joint limits ``angle_min``, ``angle_max`` (rad; ``-inf``/``inf`` for a continuous joint
    on a slip ring) and ``2**encoder_bits`` encoder counts per revolution (0: exact angle).
    """

    inertia: float
    viscous: float
    coulomb: float
    torque_max: float
    rate_max: float
    angle_min: float = -math.inf
    angle_max: float = math.inf
    encoder_bits: int = 18

    def __post_init__(self):
        check_fields(self, ("inertia", "torque_max", "rate_max"), ("viscous", "coulomb"))
        if math.isnan(self.angle_min) or math.isnan(self.angle_max):
            raise ValueError("angle_min and angle_max must not be NaN")
        if not self.angle_min < self.angle_max:
            raise ValueError(f"angle_min ({self.angle_min}) must be < angle_max ({self.angle_max})")
        if not (isinstance(self.encoder_bits, (int, np.integer)) and 0 <= self.encoder_bits <= 32):
            raise ValueError(f"encoder_bits must be an integer in [0, 32]; got {self.encoder_bits}")

    @property
    def encoder_resolution(self) -> float:
        """One encoder count in rad (0 for an exact angle)."""
        return 0.0 if self.encoder_bits == 0 else 2 * math.pi / 2**self.encoder_bits

    def row(self) -> np.ndarray:
        return np.array([self.inertia, self.viscous, self.coulomb, self.torque_max,
                         self.rate_max, self.angle_min, self.angle_max,
                         self.encoder_resolution])


def _default_azimuth() -> JointParams:
    return JointParams(inertia=0.02, viscous=0.02, coulomb=0.03, torque_max=1.5,
                       rate_max=8.0, encoder_bits=18)


def _default_pitch() -> JointParams:
    return JointParams(inertia=0.01, viscous=0.015, coulomb=0.02, torque_max=1.0,
                       rate_max=8.0, angle_min=math.radians(-135.0),
                       angle_max=math.radians(135.0), encoder_bits=18)


@dataclass(frozen=True)
class GimbalParams:
    """The two-joint plant.

    Defaults describe a small stabilised camera turret (payload about 1 kg):
    azimuth continuous (slip ring), pitch ±135° so the line of sight can pass
    through the nadir and the zenith without an azimuth flip, 18-bit encoders
    (24 µrad), motors 1.5 / 1.0 N m and 8 rad/s. They are illustrative values
    of that class of gimbal, not a datasheet. ``integration_step``: the largest plant
    sub-step, s.
    """

    azimuth: JointParams = field(default_factory=_default_azimuth)
    pitch: JointParams = field(default_factory=_default_pitch)
    integration_step: float = 2.5e-4

    def __post_init__(self):
        check_fields(self, ("integration_step",))

    def coefficients(self) -> np.ndarray:
        """Kernel coefficients, shape (2, 8): one row per joint (azimuth, pitch)."""
        return np.ascontiguousarray(np.stack([self.azimuth.row(), self.pitch.row()]))


@dataclass(frozen=True)
class PlantState:
    """Restorable plant state: joint angles ``q`` (azimuth, pitch; rad, the azimuth not
    wrapped), joint rates relative to the base ``v`` (rad/s), each stage's inertial rate
    about its own axis ``W`` (rad/s), each (2,), and the base rate ``omega_T`` (3,) in
    turntable axes (rad/s) at the end of the last step.
    """

    q: np.ndarray
    v: np.ndarray
    W: np.ndarray
    omega_T: np.ndarray


@njit(cache=True, inline="always")
def _joint_substep(coef, j, q, v, W, g, tau, h):
    """One sub-step of joint ``j``; returns ``(q, v, W, tau_applied)``."""
    J = coef[j, _J]
    tmax = coef[j, _TMAX]
    vmax = coef[j, _VMAX]
    if tau > tmax:
        tau = tmax
    elif tau < -tmax:
        tau = -tmax
    if tau * v > 0.0:
        lim = tmax * (1.0 - abs(v) / vmax)
        if lim < 0.0:
            lim = 0.0
        if abs(tau) > lim:
            tau = lim if tau > 0.0 else -lim
    w = W + g + h * tau / J
    f = h * coef[j, _F] / J
    den = 1.0 + h * coef[j, _C] / J
    if w > f:
        vn = (w - f) / den
    elif w < -f:
        vn = (w + f) / den
    else:
        vn = 0.0  # static friction holds the joint
    qn = q + h * vn
    if qn > coef[j, _QMAX]:
        qn = coef[j, _QMAX]
        if vn > 0.0:
            vn = 0.0
    elif qn < coef[j, _QMIN]:
        qn = coef[j, _QMIN]
        if vn < 0.0:
            vn = 0.0
    return qn, vn, vn - g, tau


@njit(cache=True)
def plant_advance(coef, state, tau_az, tau_el, wT0, wT1, dt, h_max, applied):
    """Advance ``state`` (6,) in place over ``dt`` with held torques.

    ``wT0``/``wT1``: base angular rate in turntable axes (rad/s) at the start and
    the end of the interval, interpolated linearly. ``applied`` (2,) receives the
    torques actually applied in the last sub-step (after the motor limits).
    """
    n = int(math.ceil(dt / h_max - 1e-9))
    if n < 1:
        n = 1
    h = dt / n
    q_az = state[0]
    q_el = state[1]
    v_az = state[2]
    v_el = state[3]
    W_az = state[4]
    W_el = state[5]
    ta = 0.0
    te = 0.0
    for i in range(n):
        s = (i + 1.0) / n
        wx = wT0[0] + s * (wT1[0] - wT0[0])
        wy = wT0[1] + s * (wT1[1] - wT0[1])
        wz = wT0[2] + s * (wT1[2] - wT0[2])
        q_az, v_az, W_az, ta = _joint_substep(coef, 0, q_az, v_az, W_az, wz, tau_az, h)
        g_el = -(math.cos(q_az) * wx - math.sin(q_az) * wy)
        q_el, v_el, W_el, te = _joint_substep(coef, 1, q_el, v_el, W_el, g_el, tau_el, h)
    state[0] = q_az
    state[1] = q_el
    state[2] = v_az
    state[3] = v_el
    state[4] = W_az
    state[5] = W_el
    applied[0] = ta
    applied[1] = te


@njit(cache=True, inline="always")
def quantise(q, res):
    """Encoder reading of angle ``q`` (rad) with resolution ``res`` (0: exact)."""
    if res <= 0.0:
        return q
    return res * math.floor(q / res + 0.5)


@njit(cache=True)
def plant_encoders(coef, state, out):
    out[0] = quantise(state[0], coef[0, _RES])
    out[1] = quantise(state[1], coef[1, _RES])


class GimbalPlant:
    """Stepper for the two-joint plant (no I/O).

    Parameters
    ----------
    params : GimbalParams
    q0 : (float, float)
        Initial joint angles, rad (at rest relative to a base at rest).
    """

    def __init__(self, params: GimbalParams | None = None, q0=(0.0, 0.0)):
        self.params = params or GimbalParams()
        self._coef = self.params.coefficients()
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (2,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"q0 must be two finite joint angles; got {q0!r}")
        lo = self._coef[:, _QMIN]
        hi = self._coef[:, _QMAX]
        if np.any(q0 < lo) or np.any(q0 > hi):
            raise ValueError("q0 is outside the joint limits")
        self._x = np.zeros(N_PLANT_STATE)
        self._x[:2] = q0
        self._applied = np.zeros(2)
        self._enc = np.zeros(2)
        self._w0 = np.zeros(3)
        self._w1 = np.zeros(3)

    def set_base_rate(self, omega_T) -> None:
        """Declare the base's current angular rate (turntable axes, rad/s) without stepping.

        The stage is taken to be moving with the base (``W = v - g``) — call this
        once before the first :meth:`advance` when the base is already rotating.
        """
        w = np.asarray(omega_T, dtype=float)
        self._w0[:] = w
        x = self._x
        x[4] = x[2] - w[2]
        x[5] = x[3] + (math.cos(x[0]) * w[0] - math.sin(x[0]) * w[1])

    def advance(self, torque, omega_T_end, dt: float) -> np.ndarray:
        """Advance by ``dt`` seconds with held ``torque`` (N m, (2,)).

        The base rate goes linearly from the previous call's ``omega_T_end`` (or
        :meth:`set_base_rate`) to this one's. Returns the applied torques (2,)
        after the motor limits (a view, overwritten by the next call).
        """
        self._w1[:] = omega_T_end
        plant_advance(self._coef, self._x, float(torque[0]), float(torque[1]), self._w0,
                      self._w1, float(dt), self.params.integration_step, self._applied)
        self._w0[:] = self._w1
        return self._applied

    def encoders(self) -> np.ndarray:
        """Quantised joint angles (2,), rad (a view, overwritten by the next call)."""
        plant_encoders(self._coef, self._x, self._enc)
        return self._enc

    @property
    def q(self) -> np.ndarray:
        """True joint angles (2,), rad (a copy)."""
        return self._x[:2].copy()

    @property
    def state(self) -> PlantState:
        x = self._x
        return PlantState(x[:2].copy(), x[2:4].copy(), x[4:6].copy(), self._w0.copy())

    def restore(self, state: PlantState) -> None:
        """Continue from a :attr:`state` snapshot."""
        self._x[:2] = state.q
        self._x[2:4] = state.v
        self._x[4:6] = state.W
        self._w0[:] = state.omega_T
