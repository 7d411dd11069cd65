"""Real-time stabilisation stepper: INS sample + gyro + encoders in, joint commands out.

One :meth:`StabilizationStepper.step` is one control period: filter the attitude in the
package's one :class:`steadyaim.estimation.attitude.AttitudeFilter` (propagated with the
gyro between INS samples, a late sample predicted to ``t``), aim with the compiled
:func:`steadyaim.geometry._kernels.aim_one` and the held mount L3, and run the controller
of :mod:`steadyaim.control.controller` with the gyro feed-forward; aim and control are one
compiled call. No I/O, deterministic, :attr:`state` / :meth:`restore`; the batch
:func:`steadyaim.analysis.closed_loop.simulate_closed_loop` calls this class. See
docs/stabilization.md, "Real-time stepper".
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
from steadyaim.estimation.attitude import (
    AttitudeFilter,
    AttitudeFilterParams,
    AttitudeFilterState,
    euler_rates_zxy,
)
from steadyaim.geometry import _kernels
from steadyaim.geometry.rotations import mount_matrix

if TYPE_CHECKING:
    from steadyaim.estimation.kalman import KalmanState

__all__ = ["StabilizationStepper", "StepperState", "JointCommand", "euler_rates_zxy",
           "OUT_FIELDS"]

#: Names of the entries of the array :meth:`StabilizationStepper.step` returns.
OUT_FIELDS = ("azimuth_ref", "pitch_ref", "azimuth_rate_cmd", "pitch_rate_cmd",
              "azimuth_torque", "pitch_torque", "azimuth_rate_ff", "pitch_rate_ff",
              "torque_saturated", "rate_saturated")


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
    """Everything of a :class:`StabilizationStepper` that evolves (restorable): the filter's
    ``kalman`` state (or None), the ``attitude`` estimate (3,) (yaw, pitch, roll; rad), the
    ``controller`` state (11,) (integrators, rate estimates, last encoder readings and
    references), ``t_last`` (NaN before the first call), ``started`` (an attitude sample
    arrived) and the remembered gyro samples of latency compensation, ``history`` (times,
    rates, ring-buffer head and count, last latency).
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
        Predict a late sample (a step's ``attitude_time``) to the step's ``t`` with the
        gyro, else a cv filter's Euler rates, else not at all; False uses it as if valid at
        ``t`` (the uncompensated baseline). See docs/simulation.md, "Latency compensation".
    euler_rates_from : "measurement" or "prediction"
        The attitude a cv filter turns the gyro into Euler rates with: the INS sample's
        angles (default) or the filter's prediction ``Φ x`` for it, which keeps the INS
        angle error out of the rate channel, as :meth:`pointing_uncertainty` assumes
        (docs/simulation.md, "Pointing uncertainty").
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
        L3 = mount_matrix(mount, sequence=sequence, degrees=degrees)
        if L3.ndim != 2:
            raise ValueError("mount must be a single mount for a stepper")
        self.C_turntable_from_body = np.array(L3, dtype=np.float64)
        self._mode = mode_code(self.controller.mode)
        self._use_ff = bool(self.controller.rate_feedforward)
        # the attitude is filtered, propagated and predicted in the one attitude filter
        self._filter_params = AttitudeFilterParams(
            kalman, sequence=sequence, latency_compensation=latency_compensation,
            euler_rates_from=euler_rates_from)
        self._af = AttitudeFilter(self._filter_params, kalman_state)
        self._att = self._af.estimate  # the live estimate (the filter writes it in place)
        self._cst = np.zeros(N_CTRL_STATE)
        self._meas = np.zeros(3)
        self._gyro = np.zeros(3)
        self._out = np.zeros(N_CTRL_OUT)
        self._t_last = math.nan
        self._started = False
        self.latency_compensation = self._filter_params.latency_compensation
        self.euler_rates_from = euler_rates_from

    # -- state --------------------------------------------------------------------------

    @property
    def state(self) -> StepperState:
        """A snapshot copy of everything that evolves."""
        f = self._af.state
        return StepperState(f.kalman, f.attitude, self._cst.copy(), self._t_last,
                            self._started, f.history + (f.last_latency,))

    def restore(self, state: StepperState) -> None:
        """Continue from a :attr:`state` snapshot (copied)."""
        if not isinstance(state, StepperState):
            raise ValueError(f"state must be a StepperState; got {type(state).__name__}")
        hist = state.history
        if hist is None:  # a snapshot without a gyro history keeps the remembered gyro
            cur = self._af.state
            hist = cur.history + (cur.last_latency,)
        self._af.restore(AttitudeFilterState(state.kalman, np.array(state.attitude, dtype=float),
                                             bool(state.started), tuple(hist[:3]),
                                             float(hist[3])))
        self._cst[:] = state.controller
        self._t_last = float(state.t_last)
        self._started = bool(state.started)

    @property
    def attitude(self) -> np.ndarray:
        """Current attitude estimate (yaw, pitch, roll), rad (a copy)."""
        return self._att.copy()

    @property
    def command(self) -> JointCommand:
        """The last step's output as a :class:`JointCommand` (SI units)."""
        o = self._out
        return JointCommand(*(float(v) for v in o[:8]), bool(o[8]), bool(o[9]))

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
        P = self._af.angle_covariance()
        rates = self._af.angle_rates()
        if rates is not None:
            rates = rates[None, :]
        if attitude_excess_cov is not None:
            P = P + np.asarray(attitude_excess_cov, dtype=float)
        mount = self.C_turntable_from_body if mount_angles is None else mount_angles
        return pointing_covariance(self._att, target=(taz, tel), mount=mount,
                                   attitude_cov=P, body_cov=body_cov, mount_cov=mount_cov,
                                   attitude_rates=rates, latency_std=latency_std,
                                   position_cov=position_cov, target_range=target_range,
                                   servo_std=servo_std)

    # -- the door -----------------------------------------------------------------------

    @property
    def last_latency(self) -> float:
        """Age of the last INS sample at the step it arrived, s (``t − attitude_time``)."""
        return self._af.last_latency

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
                self._af.remember_gyro(tg, g)
        dtc = self.dt if not self._started else t - self._t_last
        if has_att:
            m = self._meas
            m[0] = ya
            m[1] = pa
            m[2] = ra
            if deg:
                m *= math.pi / 180.0
            # filter (+ predict a late sample to t): writes the live estimate self._att
            self._af.update(m, self._gyro if has_gyro else None, latency=lat, t=t)
            self._started = True
        elif has_gyro:
            self._af.propagate(self._gyro, dtc)
        if encoders is not None:
            qa, qe = qa_in, qe_in
        elif self._cst[10]:  # the joints sit at the last reference
            qa, qe = self._cst[4], self._cst[9]
        else:
            qa, qe, _s = _kernels.aim_one(self._att[0], self._att[1], self._att[2],
                                          taz + (self._att[0] if self._mode else 0.0), tel,
                                          self.C_turntable_from_body, self._code)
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
