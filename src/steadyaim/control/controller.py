"""Cascaded angle -> rate servo controller for the two-joint gimbal, with base-rate feed-forward.

Per joint and control period: the reference nearest the previous one among the aim
solution and its flip through the nadir/zenith (:func:`select_reference`), the gyro
feed-forward (:func:`feedforward_rates`; ``tan(q_el)`` bounded at 88.9° and the result
rate-limited, so the gimbal-lock neighbourhood saturates instead of exploding), an angle
PI, a rate PI with friction feed-forward, and anti-windup by conditional integration.
Gains from bandwidths: rate loop ``kp = 2ζω_v``, ``ki = ω_v²`` (poles at ω_v on the
nominal inertia), angle loop ``kp = ω_a``, ``ki = ω_a²/4`` (critically damped over an
ideal rate loop). See docs/stabilization.md, "Controller".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from steadyaim._validate import check_fields
from steadyaim.control.plant import GimbalParams
from steadyaim.geometry._kernels import wrap_pi

__all__ = ["ControllerParams", "MODES", "mode_code", "N_CTRL_STATE", "N_CTRL_OUT", "N_CTRL_COEF",
           "COEF_QMIN", "COEF_QMAX", "select_reference"]

#: Controller modes: "lock" holds the line of sight in the geographic frame;
#: "follow" holds pitch and roll in the geographic frame but turns with the body's
#: heading (the target azimuth is then relative to the body heading).
MODES = ("lock", "follow")

# per-joint coefficient columns; the joint limits' two are public: a caller that only needs
# :func:`select_reference` (the live manager) fills a (2, N_CTRL_COEF) array with them alone
(_KPA, _KIA, _KPV, _KIV, _JN, _CN, _FN, _TMAX, _RLIM, _ALPHA, COEF_QMIN, COEF_QMAX, _FFF,
 _VEPS) = range(14)
N_CTRL_COEF = 14
# state: per joint [I_angle, I_rate, v_est, q_prev, ref] at 5*j + ..., then initialised flag
N_CTRL_STATE = 11
# outputs: ref_az, ref_el, rate_az, rate_el, tau_az, tau_el, ff_az, ff_el, sat_tau, sat_rate
N_CTRL_OUT = 10
TAN_EL_MAX = math.tan(math.radians(88.9))


def mode_code(mode: str) -> int:
    """0 for "lock", 1 for "follow"; ValueError naming ``mode`` otherwise."""
    try:
        return MODES.index(mode)
    except ValueError:
        raise ValueError(f"mode must be one of {MODES}; got {mode!r}") from None


@dataclass(frozen=True)
class ControllerParams:
    """Tuning of the cascaded controller (see the module docstring): the rate loop's
    bandwidth ω_v / 2π and damping ζ (``rate_bandwidth_hz``, ``rate_damping``), the angle
    loop's ω_a / 2π (``angle_bandwidth_hz``, 4-6× below the rate loop), the largest joint
    rate command (``rate_limit``, rad/s), the encoder-rate low-pass (``rate_filter_hz``),
    the fraction 0..1 of the nominal friction fed forward as torque, the gyro feed-forward
    on or off, and a :data:`MODES` entry.
    """

    rate_bandwidth_hz: float = 25.0
    rate_damping: float = 0.8
    angle_bandwidth_hz: float = 5.0
    rate_limit: float = 6.0
    rate_filter_hz: float = 150.0
    friction_feedforward: float = 1.0
    rate_feedforward: bool = True
    mode: str = "lock"

    def __post_init__(self):
        check_fields(self, ("rate_bandwidth_hz", "rate_damping", "angle_bandwidth_hz",
                            "rate_limit", "rate_filter_hz"))
        if not (0.0 <= self.friction_feedforward <= 1.0):
            raise ValueError(
                f"friction_feedforward must be in [0, 1]; got {self.friction_feedforward}")
        mode_code(self.mode)

    def coefficients(self, gimbal: GimbalParams, dt: float) -> np.ndarray:
        """Kernel coefficients (2, 14) for the nominal plant ``gimbal`` at period ``dt`` (s)."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0; got {dt}")
        wv = 2 * math.pi * self.rate_bandwidth_hz
        wa = 2 * math.pi * self.angle_bandwidth_hz
        if wv * dt > 0.6:
            raise ValueError(
                f"rate_bandwidth_hz={self.rate_bandwidth_hz} is too high for a control period "
                f"of {dt * 1e3:.3g} ms (need 2π f dt <= 0.6); lower it or run the loop faster")
        alpha = 1.0 - math.exp(-2 * math.pi * self.rate_filter_hz * dt)
        rows = []
        for jp in (gimbal.azimuth, gimbal.pitch):
            rows.append([wa, wa * wa / 4.0, 2 * self.rate_damping * wv, wv * wv,
                         jp.inertia, jp.viscous, jp.coulomb, jp.torque_max,
                         min(self.rate_limit, jp.rate_max), alpha, jp.angle_min, jp.angle_max,
                         self.friction_feedforward, 1e-3])
        return np.ascontiguousarray(np.array(rows, dtype=np.float64))


@njit(cache=True, inline="always")
def _fit_azimuth(a, ref, lo, hi):
    """``a`` moved by whole turns to the one nearest ``ref`` inside [lo, hi]; (a, ok)."""
    a = ref + wrap_pi(a - ref)
    if a > hi:
        a -= 2.0 * math.pi
    elif a < lo:
        a += 2.0 * math.pi
    return a, (lo <= a <= hi)


@njit(cache=True, inline="always")
def select_reference(coef, a, e, singular, ref_a, ref_e):
    """Joint reference (az, el) for the aim solution ``(a, e)`` nearest ``(ref_a, ref_e)``."""
    alo = coef[0, COEF_QMIN]
    ahi = coef[0, COEF_QMAX]
    elo = coef[1, COEF_QMIN]
    ehi = coef[1, COEF_QMAX]
    if singular:
        a = ref_a
    # branch 0: (a, e); branch 1: flipped through the nadir/zenith
    a0, ok0 = _fit_azimuth(a, ref_a, alo, ahi)
    e0 = e
    ok0 = ok0 and (elo <= e0 <= ehi)
    a1, ok1 = _fit_azimuth(a + math.pi, ref_a, alo, ahi)
    e1 = (-math.pi - e) if e < 0.0 else (math.pi - e)
    ok1 = ok1 and (elo <= e1 <= ehi)
    c0 = abs(a0 - ref_a) + abs(e0 - ref_e) + (0.0 if ok0 else 1e3)
    c1 = abs(a1 - ref_a) + abs(e1 - ref_e) + 1e-6 + (0.0 if ok1 else 1e3)
    if c1 < c0:
        ra, re = a1, e1
    else:
        ra, re = a0, e0
    # clip into the limits (an unreachable line of sight: go to the nearest stop)
    if ra > ahi:
        ra = ahi
    elif ra < alo:
        ra = alo
    if re > ehi:
        re = ehi
    elif re < elo:
        re = elo
    return ra, re


@njit(cache=True, inline="always")
def feedforward_rates(q_az, q_el, wx, wy, wz):
    """Joint rates (az, el) that hold the boresight still in inertial space (see module)."""
    c = math.cos(q_az)
    s = math.sin(q_az)
    ux = c * wx - s * wy
    uy = s * wx + c * wy
    t = math.tan(q_el)
    if t > TAN_EL_MAX:
        t = TAN_EL_MAX
    elif t < -TAN_EL_MAX:
        t = -TAN_EL_MAX
    return wz - t * uy, -ux


@njit(cache=True, inline="always")
def _joint_control(coef, st, j, ref, q, ff, dt, out):
    """Angle PI -> rate PI for joint ``j``; writes rate and torque into ``out``.

    Returns a bitmask: 1 torque saturated, 2 rate command saturated.
    """
    o = 5 * j
    # encoder rate through the low-pass
    v_raw = (q - st[o + 3]) / dt
    v = st[o + 2] + coef[j, _ALPHA] * (v_raw - st[o + 2])
    st[o + 2] = v
    st[o + 3] = q
    # angle loop
    e = ref - q
    kpa = coef[j, _KPA]
    r_un = ff + kpa * e + coef[j, _KIA] * st[o + 0]
    rlim = coef[j, _RLIM]
    rhi = rlim
    rlo = -rlim
    qhi = coef[j, COEF_QMAX]
    qlo = coef[j, COEF_QMIN]
    if math.isfinite(qhi):
        m = kpa * (qhi - q)
        if m < rhi:
            rhi = m if m > 0.0 else 0.0
    if math.isfinite(qlo):
        m = kpa * (qlo - q)
        if m > rlo:
            rlo = m if m < 0.0 else 0.0
    r = r_un
    if r > rhi:
        r = rhi
    elif r < rlo:
        r = rlo
    # rate loop
    ev = r - v
    Jn = coef[j, _JN]
    fr = coef[j, _FFF] * (coef[j, _CN] * r + coef[j, _FN] * math.tanh(r / coef[j, _VEPS]))
    t_un = Jn * (coef[j, _KPV] * ev + coef[j, _KIV] * st[o + 1]) + fr
    tmax = coef[j, _TMAX]
    tau = t_un
    if tau > tmax:
        tau = tmax
    elif tau < -tmax:
        tau = -tmax
    sat_t = tau != t_un
    sat_r = r != r_un
    # conditional integration (anti-windup)
    if not (sat_t and ev * t_un > 0.0):
        st[o + 1] += ev * dt
    push = (sat_r and (r_un - r) * e > 0.0) or (sat_t and t_un * e > 0.0)
    if not push:
        st[o + 0] += e * dt
    out[2 + j] = r
    out[4 + j] = tau
    out[6 + j] = ff
    return (1 if sat_t else 0) | (2 if sat_r else 0)


@njit(cache=True)
def control_step(coef, st, a, e, singular, q_az, q_el, wx, wy, wz, use_ff, dt, out):
    """One control period for both joints.

    Parameters
    ----------
    coef : (2, 14) from :meth:`ControllerParams.coefficients`
    st : (11,) controller state, updated in place
    a, e, singular : aim solution (rad) and its singular flag
    q_az, q_el : encoder angles, rad
    wx, wy, wz : base rate for the feed-forward, turntable axes, rad/s
    use_ff : bool
    dt : control period, s
    out : (10,) ref_az, ref_el, rate_az, rate_el, tau_az, tau_el, ff_az, ff_el, sat_tau, sat_rate
    """
    if st[10] == 0.0:
        st[3] = q_az
        st[8] = q_el
        st[4] = q_az
        st[9] = q_el
        st[10] = 1.0
    ra, re = select_reference(coef, a, e, singular, st[4], st[9])
    st[4] = ra
    st[9] = re
    out[0] = ra
    out[1] = re
    if use_ff:
        fa, fe = feedforward_rates(q_az, q_el, wx, wy, wz)
    else:
        fa = 0.0
        fe = 0.0
    m0 = _joint_control(coef, st, 0, ra, q_az, fa, dt, out)
    m1 = _joint_control(coef, st, 1, re, q_el, fe, dt, out)
    out[8] = 1.0 if ((m0 | m1) & 1) else 0.0
    out[9] = 1.0 if ((m0 | m1) & 2) else 0.0
