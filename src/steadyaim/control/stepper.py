r"""Real-time stabilisation stepper: INS sample + gyro + encoders in, joint commands out.

One call of :meth:`StabilizationStepper.step` is one control period:

1. **Filter** (when an INS attitude sample arrives): a
   :class:`steadyaim.estimation.kalman.KalmanFilter` on (yaw, pitch, roll) — any model
   whose measurement is the three angles (``k = 3``, e.g. the paper's
   :func:`~steadyaim.estimation.kalman.paper_params` or ``cv_params``)
   or the three angles and their rates (``k = 6``, ``cv_params(..., gyro_r=...)``;
   the stepper turns the body-axis gyro into Euler-angle rates for it).
   Between INS samples the filtered attitude is propagated with the gyro
   (Euler-angle kinematics of the ``"zxy"`` sequence; held for ``"paper"``).
2. **Aim**: the compiled eq. 14-19 kernel :func:`steadyaim.geometry._kernels.aim_one`
   with the held mount matrix ``C_turntable_from_body`` (L3).
3. **Control**: the cascaded controller of :mod:`steadyaim.control.controller`
   with the gyro rate, rotated into turntable axes, as feed-forward.

Steps 2-3 run in one compiled call; the stepper allocates nothing per call
except inside the Kalman step. It does no I/O and is deterministic: the same
inputs from the same state give the same outputs bit for bit; :attr:`state` /
:meth:`restore` snapshot and resume it. The batch simulation
(:func:`steadyaim.analysis.closed_loop.simulate_closed_loop`) calls this class, so
batch and real time share the code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from steadyaim.control.controller import (
    N_CTRL_OUT,
    N_CTRL_STATE,
    ControllerParams,
    control_step,
    mode_code,
)
from steadyaim.control.plant import GimbalParams
from steadyaim.conventions import sequence_code
from steadyaim.geometry import _kernels
from steadyaim.geometry import latency as _latency
from steadyaim.geometry.aiming import _resolve_mount

if TYPE_CHECKING:
    from steadyaim.estimation.kalman import KalmanState

__all__ = ["StabilizationStepper", "StepperState", "JointCommand", "euler_rates_zxy",
           "OUT_FIELDS"]

#: Names of the entries of the array :meth:`StabilizationStepper.step` returns.
OUT_FIELDS = ("azimuth_ref", "pitch_ref", "azimuth_rate_cmd", "pitch_rate_cmd",
              "azimuth_torque", "pitch_torque", "azimuth_rate_ff", "pitch_rate_ff",
              "torque_saturated", "rate_saturated")

_COS_MIN = 1e-6


class JointCommand(NamedTuple):
    """Joint commands of one control period (radians, rad/s, N m)."""

    azimuth_ref: float
    pitch_ref: float
    azimuth_rate_cmd: float
    pitch_rate_cmd: float
    azimuth_torque: float
    pitch_torque: float
    azimuth_rate_ff: float
    pitch_rate_ff: float
    torque_saturated: bool
    rate_saturated: bool


@njit(cache=True, inline="always")
def _euler_rates(pitch, roll, wx, wy, wz):
    """zxy Euler-angle rates (yaw, pitch, roll) from body rates (x right, y fwd, z up)."""
    sg = math.sin(roll)
    cg = math.cos(roll)
    sb = math.sin(pitch)
    cb = math.cos(pitch)
    if abs(cb) < _COS_MIN:
        cb = _COS_MIN if cb >= 0.0 else -_COS_MIN
    ad = (sg * wx - cg * wz) / cb
    return ad, cg * wx + sg * wz, wy + sb * ad


def euler_rates_zxy(attitude, rates_body) -> np.ndarray:
    r"""Yaw, pitch and roll rates of the ``"zxy"`` sequence from body rates.

    With ``C_body_from_geo = Ly(γ) Lx(β) Lz(α)`` and ``dC/dt = -[ω×] C``:

    .. math:: \dot\alpha = (\sin\gamma\,\omega_x - \cos\gamma\,\omega_z)/\cos\beta,\quad
              \dot\beta = \cos\gamma\,\omega_x + \sin\gamma\,\omega_z,\quad
              \dot\gamma = \omega_y + \sin\beta\,\dot\alpha

    Parameters
    ----------
    attitude : array_like, shape (..., 3)
        (yaw, pitch, roll), rad.
    rates_body : array_like, shape (..., 3)
        Body rates, rad/s (x right, y forward, z up).

    Returns
    -------
    ndarray, shape (..., 3)
        rad/s; singular at pitch ±90° (``cos β`` is bounded at 1e-6).
    """
    a = np.asarray(attitude, dtype=float)
    w = np.asarray(rates_body, dtype=float)
    sg, cg = np.sin(a[..., 2]), np.cos(a[..., 2])
    sb, cb = np.sin(a[..., 1]), np.cos(a[..., 1])
    cb = np.where(np.abs(cb) < _COS_MIN, np.where(cb >= 0, _COS_MIN, -_COS_MIN), cb)
    ad = (sg * w[..., 0] - cg * w[..., 2]) / cb
    return np.stack([ad, cg * w[..., 0] + sg * w[..., 2], w[..., 1] + sb * ad], axis=-1)


@njit(cache=True)
def _propagate(att, gyro, dt):
    """Advance (yaw, pitch, roll) in place by the gyro over ``dt`` (zxy kinematics)."""
    ad, bd, gd = _euler_rates(att[1], att[2], gyro[0], gyro[1], gyro[2])
    att[0] += ad * dt
    att[1] += bd * dt
    att[2] += gd * dt


@njit(cache=True)
def _fill_z(z, att_meas, gyro, has_gyro, rate_att):
    z[0] = att_meas[0]
    z[1] = att_meas[1]
    z[2] = att_meas[2]
    if z.shape[0] == 6:
        if has_gyro:
            ad, bd, gd = _euler_rates(rate_att[1], rate_att[2], gyro[0], gyro[1], gyro[2])
            z[3] = ad
            z[4] = bd
            z[5] = gd
        else:
            z[3] = math.nan
            z[4] = math.nan
            z[5] = math.nan


#: Gyro samples the stepper remembers for latency compensation (a ring buffer).
HISTORY = 512


@njit(cache=True)
def _history_push(buf_t, buf_w, meta, t, wx, wy, wz):
    """Append (t, ω) to the ring buffer; meta = [head, count]."""
    n = buf_t.shape[0]
    h = (meta[0] + 1) % n
    buf_t[h] = t
    buf_w[h, 0] = wx
    buf_w[h, 1] = wy
    buf_w[h, 2] = wz
    meta[0] = h
    if meta[1] < n:
        meta[1] += 1


@njit(cache=True)
def _history_at(buf_t, buf_w, meta, ts, out):
    """The gyro sample valid at ``ts`` (the latest with time <= ts, else the oldest)."""
    n = buf_t.shape[0]
    h = meta[0]
    for i in range(meta[1]):
        j = (h - i) % n
        out[0] = buf_w[j, 0]
        out[1] = buf_w[j, 1]
        out[2] = buf_w[j, 2]
        if buf_t[j] <= ts:
            return


@njit(cache=True)
def _predict_history(att, buf_t, buf_w, meta, ts, t):
    """Advance ``att`` (zxy, in place) from ``ts`` to ``t`` with the remembered gyro:
    each sample's rate held from its time to the next one's (constant-rate Rodrigues
    steps, :func:`steadyaim.geometry.latency.predict_one`)."""
    n = buf_t.shape[0]
    h = meta[0]
    cnt = meta[1]
    # oldest sample that is still needed: the latest with time <= ts
    k = 0
    while k < cnt - 1 and buf_t[(h - k) % n] > ts:
        k += 1
    t0 = ts
    for i in range(k, -1, -1):
        j = (h - i) % n
        t1 = t if i == 0 else buf_t[(h - i + 1) % n]
        if t1 > t:
            t1 = t
        if t1 > t0:
            a, b, g = _latency.predict_one(att[0], att[1], att[2], buf_w[j, 0], buf_w[j, 1],
                                           buf_w[j, 2], t1 - t0)
            att[0] = a
            att[1] = b
            att[2] = g
            t0 = t1


@njit(cache=True)
def stepper_tick(coef, cst, att, gyro, has_gyro, L3, code, taz, tel, mode, use_ff,
                 q_az, q_el, dt, out):
    """Aim (eqs. 14-19) + feed-forward + control for one period; results in ``out``."""
    yaw = att[0]
    pitch = att[1]
    roll = att[2]
    if mode == 1:  # follow: target azimuth relative to the heading
        taz = taz + yaw
    a, e, sing = _kernels.aim_one(yaw, pitch, roll, taz, tel, L3, code)
    wx = 0.0
    wy = 0.0
    wz = 0.0
    if has_gyro:
        wx = gyro[0]
        wy = gyro[1]
        wz = gyro[2]
        if mode == 1:
            # follow the heading: drop the base rate about the geographic vertical
            cb = math.cos(pitch)
            sb = math.sin(pitch)
            cg = math.cos(roll)
            sg = math.sin(roll)
            if code == 0:  # L1 e_z for Ly Lx Lz
                ux, uy, uz = -sg * cb, sb, cg * cb
            else:  # Lz Lx Ly
                ca = math.cos(yaw)
                sa = math.sin(yaw)
                x0, y0, z0 = -sg, sb * cg, cb * cg
                ux, uy, uz = ca * x0 - sa * y0, sa * x0 + ca * y0, z0
            d = ux * wx + uy * wy + uz * wz
            wx -= d * ux
            wy -= d * uy
            wz -= d * uz
    tx = L3[0, 0] * wx + L3[0, 1] * wy + L3[0, 2] * wz
    ty = L3[1, 0] * wx + L3[1, 1] * wy + L3[1, 2] * wz
    tz = L3[2, 0] * wx + L3[2, 1] * wy + L3[2, 2] * wz
    control_step(coef, cst, a, e, sing, q_az, q_el, tx, ty, tz, use_ff and has_gyro, dt, out)


@dataclass(frozen=True)
class StepperState:
    """Everything of a :class:`StabilizationStepper` that evolves (restorable).

    Attributes
    ----------
    kalman : steadyaim.estimation.kalman.KalmanState or None
    attitude : ndarray, shape (3,)
        Current attitude estimate (yaw, pitch, roll), rad.
    controller : ndarray, shape (11,)
        Integrators, rate estimates, last encoder readings and references.
    t_last : float
        Time of the last call (NaN before the first).
    started : bool
        An attitude sample has been received.
    history : tuple of ndarray, optional
        The remembered gyro samples (times, rates, ring-buffer head and count) used by
        latency compensation.
    """

    kalman: KalmanState | None
    attitude: np.ndarray
    controller: np.ndarray
    t_last: float
    started: bool
    history: tuple | None = None


class StabilizationStepper:
    """I/O-free real-time stabiliser: one call per control period.

    Parameters
    ----------
    mount : array_like
        The installation ``C_turntable_from_body`` (L3) as (yaw, pitch, roll) in
        ``sequence`` or a (3, 3) matrix, as in :func:`steadyaim.aim`.
    controller : ControllerParams
    gimbal : GimbalParams
        The *nominal* plant the gains and the friction feed-forward are based on.
    dt : float
        Nominal control period, s (gains are derived for it; the actual period of
        each call is the difference of successive ``t``).
    kalman : steadyaim.estimation.kalman.KalmanParams, optional
        Attitude filter with ``k = 3`` or ``k = 6`` measurement components (see
        the module docstring), built for the INS sample interval (one filter
        step per INS sample, whatever the control rate). ``None``: the INS
        angles are used as they come.
    kalman_state : steadyaim.estimation.kalman.KalmanState, optional
        Initial filter state; by default it is initialised from the first sample
        (angles and, with ``k = 6``, Euler rates from the gyro, with their
        measurement variances; unobserved states 1 rad² or (rad/s)²).
    sequence : {"zxy", "ned-zyx", "paper"}
        Euler sequence of the attitude.
    degrees : bool
        Angles (and gyro rates) in and reference angles out in degrees; rates
        out in deg/s, torques always N m.
    latency_compensation : bool
        When a step gets ``attitude_time`` (the validity time of a late INS sample),
        predict the filtered attitude from that time to the step's ``t``: with the
        gyro (:func:`steadyaim.geometry.latency.predict_one`, ``"zxy"``), or, without a
        gyro, with the filter's Euler-rate states (a constant-velocity filter), else
        not at all. False: use the sample as if valid at ``t`` (the uncompensated
        baseline). Without ``attitude_time`` nothing changes.
    euler_rates_from : "measurement" or "prediction"
        The attitude a cv filter's gyro body rates are turned into Euler rates with:
        the INS sample's own angles (default, as measured so far), or the filter's
        prediction ``Φ x`` for the sample (known before it arrives), which keeps the INS
        angle error out of the rate channel: what :meth:`pointing_uncertainty` assumes
        (its coverage in strong wind needs it; docs/simulation.md).
    """

    def __init__(self, mount=(0.0, 0.0, 0.0), *, controller: ControllerParams | None = None,
                 gimbal: GimbalParams | None = None, dt: float = 1e-3, kalman=None,
                 kalman_state=None, sequence: str = "zxy", degrees: bool = False,
                 latency_compensation: bool = True, euler_rates_from: str = "measurement"):
        self.controller = controller or ControllerParams()
        self.gimbal = gimbal or GimbalParams()
        if not isinstance(self.controller, ControllerParams):
            raise ValueError(
                f"controller must be a ControllerParams; got {type(self.controller).__name__}")
        if not isinstance(self.gimbal, GimbalParams):
            raise ValueError(f"gimbal must be a GimbalParams; got {type(self.gimbal).__name__}")
        self.dt = float(dt)
        self._coef = self.controller.coefficients(self.gimbal, self.dt)
        self._code = sequence_code(sequence)
        self.sequence = sequence
        self.degrees = bool(degrees)
        L3 = _resolve_mount(mount, sequence, degrees, False)
        if L3.ndim != 2:
            raise ValueError("mount must be a single mount for a stepper")
        self.C_turntable_from_body = np.array(L3, dtype=np.float64)
        self._mode = mode_code(self.controller.mode)
        self._use_ff = bool(self.controller.rate_feedforward)
        self._kparams = kalman
        self._kf = None
        if kalman is not None:
            from steadyaim.estimation.kalman import KalmanFilter, KalmanParams

            if not isinstance(kalman, KalmanParams):
                raise ValueError(f"kalman must be a KalmanParams; got {type(kalman).__name__}")
            if kalman.k not in (3, 6):
                raise ValueError(
                    f"kalman must measure 3 angles or 3 angles + 3 rates; k = {kalman.k}")
            self._angle_idx = np.array(
                [int(np.flatnonzero(kalman.H[i])[0]) for i in range(3)], dtype=np.int64)
            if kalman_state is not None:
                self._kf = KalmanFilter(kalman, kalman_state)
        self._cst = np.zeros(N_CTRL_STATE)
        self._att = np.zeros(3)
        self._meas = np.zeros(3)
        self._gyro = np.zeros(3)
        self._z = np.zeros(kalman.k if kalman is not None else 3)
        self._out = np.zeros(N_CTRL_OUT)
        self._t_last = math.nan
        self._started = False
        self.latency_compensation = bool(latency_compensation)
        if euler_rates_from not in ("measurement", "prediction"):
            raise ValueError(f"euler_rates_from must be 'measurement' or 'prediction'; got "
                             f"{euler_rates_from!r}")
        self.euler_rates_from = euler_rates_from
        self._rate_idx = None
        if kalman is not None:
            # Euler-rate state of each angle state (constant-velocity models): the state
            # the angle's row of Phi couples to
            idx = []
            for a in self._angle_idx:
                cand = [j for j in np.flatnonzero(kalman.Phi[a]) if j != a]
                idx.append(int(cand[0]) if len(cand) == 1 else -1)
            if all(i >= 0 for i in idx):
                self._rate_idx = np.array(idx, dtype=np.int64)
        self._last_latency = 0.0
        self._hist_t = np.zeros(HISTORY)
        self._hist_w = np.zeros((HISTORY, 3))
        self._hist_meta = np.zeros(2, dtype=np.int64)
        self._gyro_at = np.zeros(3)

    # -- state --------------------------------------------------------------------------

    @property
    def state(self) -> StepperState:
        """A snapshot copy of everything that evolves."""
        return StepperState(None if self._kf is None else self._kf.state, self._att.copy(),
                            self._cst.copy(), self._t_last, self._started,
                            (self._hist_t.copy(), self._hist_w.copy(), self._hist_meta.copy(),
                             self._last_latency))

    def restore(self, state: StepperState) -> None:
        """Continue from a :attr:`state` snapshot (copied)."""
        if not isinstance(state, StepperState):
            raise ValueError(f"state must be a StepperState; got {type(state).__name__}")
        if state.kalman is not None:
            from steadyaim.estimation.kalman import KalmanFilter

            if self._kf is None:
                self._kf = KalmanFilter(self._kparams, state.kalman)
            else:
                self._kf.restore(state.kalman)
        elif self._kparams is not None:
            self._kf = None
        self._att[:] = state.attitude
        self._cst[:] = state.controller
        self._t_last = float(state.t_last)
        self._started = bool(state.started)
        if state.history is not None:
            self._hist_t[:] = state.history[0]
            self._hist_w[:] = state.history[1]
            self._hist_meta[:] = state.history[2]
            self._last_latency = float(state.history[3])

    @property
    def attitude(self) -> np.ndarray:
        """Current attitude estimate (yaw, pitch, roll), rad (a copy)."""
        return self._att.copy()

    @property
    def command(self) -> JointCommand:
        """The last step's output as a :class:`JointCommand` (SI units)."""
        o = self._out
        return JointCommand(
            float(o[0]), float(o[1]), float(o[2]), float(o[3]),
            float(o[4]), float(o[5]), float(o[6]), float(o[7]),
            bool(o[8]), bool(o[9]),
        )

    def pointing_uncertainty(self, target, *, attitude_excess_cov=None, body_cov=None,
                             mount_angles=None, mount_cov=None, position_cov=None,
                             target_range: float = math.inf, latency_std: float = 0.0,
                             servo_std: float = 0.0):
        """1σ pointing uncertainty of the current estimate
        (:func:`steadyaim.geometry.uncertainty.pointing_covariance`, SI radians).

        The attitude covariance is the filter's angle block of ``P`` (zero without a
        filter) plus ``attitude_excess_cov`` (the sensor errors the filter does not
        model, e.g. from :func:`steadyaim.analysis.uncertainty.error_terms`); the Euler
        rates for the latency term are the filter's rate states (cv models).
        ``target`` in degrees with ``degrees``; ``mount_angles`` (rad, ``"zxy"``) are
        needed with ``mount_cov``. Computed on demand, not in :meth:`step`.
        """
        from steadyaim.geometry.uncertainty import pointing_covariance

        if not self._started:
            raise ValueError("no attitude yet: call step() with an attitude sample first")
        taz, tel = float(target[0]), float(target[1])
        if self.degrees:
            taz, tel = math.radians(taz), math.radians(tel)
        if self._mode == 1:
            taz += self._att[0]
        P = np.zeros((3, 3))
        rates = None
        if self._kf is not None:
            st = self._kf.state
            P = np.asarray(st.P)[np.ix_(self._angle_idx, self._angle_idx)].copy()
            if self._rate_idx is not None:
                rates = np.asarray(st.x)[self._rate_idx][None, :]
        if attitude_excess_cov is not None:
            P = P + np.asarray(attitude_excess_cov, dtype=float)
        mount = self.C_turntable_from_body if mount_angles is None else mount_angles
        return pointing_covariance(self._att, target=(taz, tel), mount=mount,
                                   attitude_cov=P, body_cov=body_cov, mount_cov=mount_cov,
                                   attitude_rates=rates, latency_std=latency_std,
                                   position_cov=position_cov, target_range=target_range,
                                   servo_std=servo_std)

    # -- the door -----------------------------------------------------------------------

    def _init_filter(self):
        from steadyaim.estimation.kalman import KalmanFilter, KalmanState

        p = self._kparams
        Hp = np.linalg.pinv(p.H)
        z = np.nan_to_num(self._z, nan=0.0)
        x0 = Hp @ z
        P0 = Hp @ p.R @ Hp.T
        observed = np.abs(p.H[np.isfinite(self._z)]).sum(axis=0) > 0
        P0[~observed, :] = 0.0
        P0[:, ~observed] = 0.0
        P0[np.diag_indices_from(P0)] += np.where(observed, 0.0, 1.0)
        self._kf = KalmanFilter(p, KalmanState(x0, P0))

    @property
    def last_latency(self) -> float:
        """Age of the last INS sample at the step it arrived, s (``t − attitude_time``)."""
        return self._last_latency

    def step(self, t, yaw=None, pitch=None, roll=None, gyro=None, target=(0.0, 0.0),
             encoders=None, attitude_time=None, gyro_time=None) -> np.ndarray:
        """One control period.

        Parameters
        ----------
        t : float
            Time of this call, s (increasing).
        yaw, pitch, roll : float or None
            A new INS attitude sample (``sequence``), or None (all three) when
            none arrived this period (the estimate is propagated with the gyro).
        gyro : array_like, shape (3,), optional
            Body rates (x right, y forward, z up), rad/s (deg/s with ``degrees``).
            Without it there is no feed-forward and no propagation.
        target : (float, float)
            Target azimuth and pitch, geographic ("lock"); in "follow" mode the
            azimuth is relative to the body heading.
        encoders : (float, float), optional
            Measured joint angles (azimuth, pitch). ``None``: the joints are taken
            to sit at the reference (a position servo downstream; the rates and
            torques returned are then feed-forward only).
        attitude_time : float, optional
            Validity time of the attitude sample (s, same clock as ``t``, <= ``t``):
            with ``latency_compensation`` the attitude is predicted to ``t``.
        gyro_time : float, optional
            Validity time of the gyro sample (default ``t``). A sample whose time is
            not newer than the last one remembered (a gyro held between its samples)
            is not remembered again.

        Returns
        -------
        ndarray, shape (10,)
            The entries named in :data:`OUT_FIELDS` (a view, overwritten by the
            next call; :attr:`command` gives a named copy). Angles and rates in
            radians unless ``degrees``.
        """
        deg = self.degrees
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite; got {t}")
        if self._started and not t > self._t_last:
            raise ValueError(f"t must increase; got {t} after {self._t_last}")
        has_att = yaw is not None
        if has_att != (pitch is not None) or has_att != (roll is not None):
            raise ValueError("yaw, pitch and roll must be given together (or all None)")
        # validate every input before any state changes: a rejected call leaves the
        # stepper as it was (and a NaN never reaches the integrators)
        taz = float(target[0])
        tel = float(target[1])
        if deg:
            taz = math.radians(taz)
            tel = math.radians(tel)
        if not (math.isfinite(taz) and math.isfinite(tel) and abs(tel) <= math.pi / 2 + 1e-12):
            raise ValueError(f"target must be finite with pitch within ±90°; got {target!r}")
        if encoders is not None:
            qa_in = float(encoders[0])
            qe_in = float(encoders[1])
            if not (math.isfinite(qa_in) and math.isfinite(qe_in)):
                raise ValueError(f"encoders must be finite; got {encoders!r}")
            if deg:
                qa_in = math.radians(qa_in)
                qe_in = math.radians(qe_in)
        lat = 0.0
        if has_att:
            ya, pa, ra = float(yaw), float(pitch), float(roll)
            if not (math.isfinite(ya) and math.isfinite(pa) and math.isfinite(ra)):
                raise ValueError("yaw, pitch and roll must be finite")
            if attitude_time is not None:
                ts = float(attitude_time)
                if not (math.isfinite(ts) and ts <= t):
                    raise ValueError(
                        f"attitude_time must be finite and <= t; got {attitude_time!r} at t = {t}")
                lat = t - ts
        elif attitude_time is not None:
            raise ValueError("attitude_time needs an attitude sample (yaw, pitch, roll)")
        elif not self._started:
            raise ValueError("the first call needs an attitude sample (yaw, pitch, roll)")
        has_gyro = gyro is not None
        if has_gyro:
            gx, gy, gz = float(gyro[0]), float(gyro[1]), float(gyro[2])
            if not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)):
                raise ValueError("gyro must be finite")
            g = self._gyro
            g[0] = gx
            g[1] = gy
            g[2] = gz
            if deg:
                g *= math.pi / 180.0
            if self.latency_compensation:
                tg = t if gyro_time is None else float(gyro_time)
                if not math.isfinite(tg):
                    raise ValueError(f"gyro_time must be finite; got {gyro_time!r}")
                if self._hist_meta[1] == 0 or tg > self._hist_t[self._hist_meta[0]]:
                    _history_push(self._hist_t, self._hist_w, self._hist_meta, tg,
                                  g[0], g[1], g[2])
        dtc = self.dt if not self._started else t - self._t_last
        if has_att:
            m = self._meas
            m[0] = ya
            m[1] = pa
            m[2] = ra
            if deg:
                m *= math.pi / 180.0
            comp = lat > 0.0 and self.latency_compensation
            w_z = self._gyro
            if comp and has_gyro:  # the filter fuses angles and rates valid at the same time
                _history_at(self._hist_t, self._hist_w, self._hist_meta, t - lat, self._gyro_at)
                w_z = self._gyro_at
            if self._kparams is None:
                self._att[:] = m
            else:
                ang_rates_from = m
                if self._kf is not None and self.euler_rates_from == "prediction":
                    # the filter's prediction for this sample (known before it arrives):
                    # the INS angle error then does not leak into the rate channel
                    ang_rates_from = (self._kparams.Phi @ self._kf.x)[self._angle_idx]
                _fill_z(self._z, m, w_z, has_gyro, ang_rates_from)
                if self._kf is None:
                    self._init_filter()
                    assert self._kf is not None  # _init_filter sets it
                    x = self._kf.x
                else:
                    x = self._kf.step(self._z)
                self._att[:] = x[self._angle_idx]
            self._last_latency = lat
            if comp:
                if has_gyro and self._code == 0:
                    _predict_history(self._att, self._hist_t, self._hist_w, self._hist_meta,
                                     t - lat, t)
                elif self._kf is not None and self._rate_idx is not None:
                    # (the filter exists here exactly when _kparams is set: made above)
                    self._att += self._kf.x[self._rate_idx] * lat
            self._started = True
        elif not self._started:
            raise ValueError("the first call needs an attitude sample (yaw, pitch, roll)")
        elif has_gyro and self._code == 0:
            _propagate(self._att, self._gyro, dtc)
        if encoders is None:
            qa = self._cst[4] if self._cst[10] else math.nan
            qe = self._cst[9] if self._cst[10] else math.nan
            if not self._cst[10]:
                a, e, _s = _kernels.aim_one(self._att[0], self._att[1], self._att[2],
                                            taz + (self._att[0] if self._mode else 0.0), tel,
                                            self.C_turntable_from_body, self._code)
                qa, qe = a, e
        else:
            qa = qa_in
            qe = qe_in
        stepper_tick(self._coef, self._cst, self._att, self._gyro, has_gyro,
                     self.C_turntable_from_body, self._code, taz, tel, self._mode,
                     self._use_ff, qa, qe, dtc, self._out)
        self._t_last = t
        if deg:
            out = self._out.copy()
            out[:4] *= 180.0 / math.pi
            out[6:8] *= 180.0 / math.pi
            return out
        return self._out
