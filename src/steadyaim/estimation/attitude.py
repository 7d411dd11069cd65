r"""The one place where the body attitude is filtered (and propagated) before aiming.

Two doors onto one compiled Kalman step (:class:`steadyaim.estimation.kalman.KalmanFilter`):
:class:`AttitudeFilter`, one sample at a time for real time (the stepper's: Kalman
update of an INS sample, optionally fused with gyro rates; gyro propagation between
samples; latency compensation with the remembered gyro), and :func:`filter_attitude`, a
whole (N, 3) series at once (what the log replay runs). Attitudes are Euler angles
(yaw, pitch, roll), rad, of a named sequence; body rates rad/s about x right, y
forward, z up; gyro propagation and latency prediction use the ``"zxy"`` kinematics.
See docs/architecture.md ("How data travels") and docs/stabilization.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from steadyaim.conventions import sequence_code
from steadyaim.estimation.kalman import KalmanFilter, KalmanParams, KalmanState, filter_angles
from steadyaim.geometry import latency as _latency

__all__ = [
    "AttitudeFilter",
    "AttitudeFilterParams",
    "AttitudeFilterState",
    "filter_attitude",
    "euler_rates_zxy",
    "HISTORY",
]

_COS_MIN = 1e-6

#: Gyro samples an :class:`AttitudeFilter` remembers for latency compensation (a ring
#: buffer).
HISTORY = 512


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


@dataclass(frozen=True, eq=False)
class AttitudeFilterParams:
    """What an :class:`AttitudeFilter` is (frozen; derived indices computed once).

    Parameters
    ----------
    kalman : KalmanParams, optional
        Attitude model whose measurement is the three angles (``k = 3``: the paper's
        :func:`~steadyaim.estimation.kalman.paper_params`, ``cv_params(dt, ...)``,
        :func:`~steadyaim.estimation.kalman.adaptive_params`) or the three angles and
        their ``"zxy"`` Euler rates (``k = 6``: ``cv_params(..., gyro_r=...)``; the
        filter turns the body gyro into Euler rates for it). Built for the INS sample
        interval: one filter step per INS sample. ``None``: the INS angles are used as
        they come (propagation and latency prediction still apply).
    sequence : str
        Euler sequence of the angles (:data:`steadyaim.conventions.SEQUENCES`).
    latency_compensation : bool
        Predict a late sample (``latency > 0`` in :meth:`AttitudeFilter.update`) to the
        command time: with the remembered gyro (``"zxy"``), else with the filter's
        Euler-rate states (a constant-velocity model), else not at all.
    euler_rates_from : {"measurement", "prediction"}
        The attitude a ``k = 6`` filter's gyro body rates are turned into Euler rates
        with: the INS sample's own angles, or the filter's prediction ``Φ x`` for the
        sample (keeps the INS angle error out of the rate channel).
    """

    kalman: KalmanParams | None = None
    sequence: str = "zxy"
    latency_compensation: bool = True
    euler_rates_from: str = "measurement"
    #: kernel code of :attr:`sequence` (0 for ``"zxy"``); derived
    code: int = field(init=False, repr=False, default=0)
    #: state index of each angle (3,), or None without a model; derived
    angle_idx: np.ndarray | None = field(init=False, repr=False, default=None)
    #: Euler-rate state of each angle (3,) for constant-velocity models, else None; derived
    rate_idx: np.ndarray | None = field(init=False, repr=False, default=None)

    def __post_init__(self):
        code = sequence_code(self.sequence)
        if self.euler_rates_from not in ("measurement", "prediction"):
            raise ValueError(f"euler_rates_from must be 'measurement' or 'prediction'; got "
                             f"{self.euler_rates_from!r}")
        kp = self.kalman
        angle_idx = rate_idx = None
        if kp is not None:
            if not isinstance(kp, KalmanParams):
                raise ValueError(f"kalman must be a KalmanParams; got {type(kp).__name__}")
            if kp.k not in (3, 6):
                raise ValueError(
                    f"kalman must measure 3 angles or 3 angles + 3 rates; k = {kp.k}")
            angle_idx = np.array([int(np.flatnonzero(kp.H[i])[0]) for i in range(3)],
                                 dtype=np.int64)
            # Euler-rate state of each angle state (constant-velocity models): the state
            # the angle's row of Phi couples to
            idx = []
            for a in angle_idx:
                cand = [j for j in np.flatnonzero(kp.Phi[a]) if j != a]
                idx.append(int(cand[0]) if len(cand) == 1 else -1)
            if all(i >= 0 for i in idx):
                rate_idx = np.array(idx, dtype=np.int64)
        object.__setattr__(self, "code", code)
        object.__setattr__(self, "angle_idx", angle_idx)
        object.__setattr__(self, "rate_idx", rate_idx)
        object.__setattr__(self, "latency_compensation", bool(self.latency_compensation))


@dataclass(frozen=True)
class AttitudeFilterState:
    """Everything of an :class:`AttitudeFilter` that evolves (restorable).

    Attributes
    ----------
    kalman : KalmanState or None
        The filter's state (None before the first sample when it is initialised from it).
    attitude : ndarray, shape (3,)
        Current estimate (yaw, pitch, roll), rad: filtered, propagated, predicted.
    started : bool
        A sample has been received.
    history : tuple
        The remembered gyro: times (HISTORY,), rates (HISTORY, 3), ring-buffer
        ``[head, count]``.
    last_latency : float
        Age of the last sample when it arrived, s.
    """

    kalman: KalmanState | None
    attitude: np.ndarray
    started: bool
    history: tuple
    last_latency: float = 0.0


class AttitudeFilter:
    """One-sample attitude filter + propagator (I/O-free, deterministic, restorable).

    Parameters
    ----------
    params : AttitudeFilterParams
    kalman_state : KalmanState, optional
        Initial filter state; by default it is initialised from the first sample
        (angles and, with ``k = 6``, Euler rates from the gyro, with their measurement
        variances; unobserved states 1 rad² or (rad/s)²), which is not a filter step.
        Given, the first sample is a filter step from it (as in :func:`filter_attitude`).

    Notes
    -----
    Per INS sample, :meth:`update`; between samples, :meth:`propagate`; each gyro
    sample once into :meth:`remember_gyro` (for latency compensation). All angles rad,
    rates rad/s. :attr:`estimate` is the live (3,) array (overwritten by the next call);
    :attr:`attitude` a copy.

    Examples
    --------
    A filter without a model passes the angles through; a late sample is predicted to
    the command time with the remembered gyro (0.2 rad/s about body z for 0.05 s turns
    the heading by -0.01 rad, clockwise-positive azimuth):

    >>> import numpy as np
    >>> from steadyaim.estimation.attitude import AttitudeFilter, AttitudeFilterParams
    >>> f = AttitudeFilter(AttitudeFilterParams())
    >>> w = np.array([0.0, 0.0, 0.2])
    >>> f.remember_gyro(1.0, w)
    >>> [round(float(a), 6) for a in f.update(np.array([0.5, 0.0, 0.0]), w, latency=0.05,
    ...                                       t=1.05)]
    [0.49, 0.0, 0.0]
    """

    def __init__(self, params: AttitudeFilterParams, kalman_state: KalmanState | None = None):
        if not isinstance(params, AttitudeFilterParams):
            raise ValueError(f"params must be an AttitudeFilterParams; got "
                             f"{type(params).__name__}")
        self.params = params
        kp = params.kalman
        self._kp = kp
        self._code = params.code
        self._comp = params.latency_compensation
        self._pred_rates = params.euler_rates_from == "prediction"
        self._angle_idx = params.angle_idx
        self._rate_idx = params.rate_idx
        self._kf = None if kp is None or kalman_state is None else KalmanFilter(kp, kalman_state)
        self._att = np.zeros(3)
        self._z = np.zeros(kp.k if kp is not None else 3)
        self._gyro_at = np.zeros(3)
        self._hist_t = np.zeros(HISTORY)
        self._hist_w = np.zeros((HISTORY, 3))
        self._hist_meta = np.zeros(2, dtype=np.int64)
        self._started = False
        self.last_latency = 0.0

    # -- state --------------------------------------------------------------------------

    @property
    def state(self) -> AttitudeFilterState:
        """A snapshot copy of everything that evolves."""
        return AttitudeFilterState(None if self._kf is None else self._kf.state,
                                   self._att.copy(), self._started,
                                   (self._hist_t.copy(), self._hist_w.copy(),
                                    self._hist_meta.copy()), self.last_latency)

    def restore(self, state: AttitudeFilterState) -> None:
        """Continue from a :attr:`state` snapshot (copied)."""
        if not isinstance(state, AttitudeFilterState):
            raise ValueError(f"state must be an AttitudeFilterState; got "
                             f"{type(state).__name__}")
        if state.kalman is not None:
            if self._kp is None:
                raise ValueError("state has a Kalman state but this filter has no model")
            if self._kf is None:
                self._kf = KalmanFilter(self._kp, state.kalman)
            else:
                self._kf.restore(state.kalman)
        else:
            self._kf = None
        self._att[:] = state.attitude
        self._started = bool(state.started)
        self._hist_t[:] = state.history[0]
        self._hist_w[:] = state.history[1]
        self._hist_meta[:] = state.history[2]
        self.last_latency = float(state.last_latency)

    @property
    def started(self) -> bool:
        """A sample has been received."""
        return self._started

    @property
    def estimate(self) -> np.ndarray:
        """The live (3,) estimate (yaw, pitch, roll), rad: do not modify; overwritten by
        the next call (:attr:`attitude` is a copy)."""
        return self._att

    @property
    def attitude(self) -> np.ndarray:
        """Current estimate (yaw, pitch, roll), rad (a copy)."""
        return self._att.copy()

    @property
    def kalman(self) -> KalmanFilter | None:
        """The Kalman filter in use (None without a model or before the first sample)."""
        return self._kf

    def angle_covariance(self) -> np.ndarray:
        """(3, 3) covariance of the filtered angles (the angle block of ``P``; zeros
        without a filter), rad²."""
        if self._kf is None:
            return np.zeros((3, 3))
        return np.asarray(self._kf.state.P)[np.ix_(self._angle_idx, self._angle_idx)].copy()

    def angle_rates(self) -> np.ndarray | None:
        """(3,) Euler-rate states of a constant-velocity filter, rad/s (else None)."""
        if self._kf is None or self._rate_idx is None:
            return None
        return np.asarray(self._kf.x)[self._rate_idx]

    # -- the doors ----------------------------------------------------------------------

    def remember_gyro(self, t: float, gyro: np.ndarray) -> None:
        """Remember the body rate ``gyro`` (3,) rad/s valid at ``t`` s for latency
        compensation; a sample not newer than the last one remembered (a gyro held
        between its samples) is not remembered again. No-op without compensation."""
        if not self._comp:
            return
        if self._hist_meta[1] == 0 or t > self._hist_t[self._hist_meta[0]]:
            _history_push(self._hist_t, self._hist_w, self._hist_meta, t,
                          gyro[0], gyro[1], gyro[2])

    def _init_filter(self):
        p = self._kp
        Hp = np.linalg.pinv(p.H)
        z = np.nan_to_num(self._z, nan=0.0)
        x0 = Hp @ z
        P0 = Hp @ p.R @ Hp.T
        observed = np.abs(p.H[np.isfinite(self._z)]).sum(axis=0) > 0
        P0[~observed, :] = 0.0
        P0[:, ~observed] = 0.0
        P0[np.diag_indices_from(P0)] += np.where(observed, 0.0, 1.0)
        self._kf = KalmanFilter(p, KalmanState(x0, P0))

    def update(self, angles: np.ndarray, gyro: np.ndarray | None = None, *,
               latency: float = 0.0, t: float = math.nan, dt=None) -> np.ndarray:
        """Fuse one INS sample; returns the live :attr:`estimate` at the command time.

        Parameters
        ----------
        angles : ndarray, shape (3,)
            (yaw, pitch, roll) in the params' sequence, rad, valid ``latency`` s before
            the command time ``t``. NaN components are dropouts (predicted only).
        gyro : ndarray, shape (3,), optional
            Body rate at the command time, rad/s (the ``k = 6`` rate measurement; with a
            late sample the remembered rate valid at the sample's time is fused instead).
        latency : float
            Age of the sample, s (>= 0), predicted over with compensation (see
            ``AttitudeFilterParams.latency_compensation``; the gyro needs this call's ``gyro``).
        t : float
            Command time, s (the clock of :meth:`remember_gyro`); needed when
            ``latency > 0`` and a gyro is remembered.
        dt : float, optional
            Time-stamped models only (``params.kalman.timed``): the interval since the
            previous sample, s; None steps by the model's own Φ, Q.
        """
        m = angles
        comp = latency > 0.0 and self._comp
        has_gyro = gyro is not None
        w_z = gyro
        if comp and has_gyro:  # the filter fuses angles and rates valid at the same time
            _history_at(self._hist_t, self._hist_w, self._hist_meta, t - latency,
                        self._gyro_at)
            w_z = self._gyro_at
        att = self._att
        kf = self._kf
        if self._kp is None:
            att[:] = m
        else:
            rates_from = m
            if kf is not None and self._pred_rates:
                # the filter's prediction for this sample (known before it arrives): the
                # INS angle error then does not leak into the rate channel
                rates_from = (self._kp.Phi @ kf.x)[self._angle_idx]
            _fill_z(self._z, m, w_z if has_gyro else self._gyro_at, has_gyro, rates_from)
            if kf is None:
                self._init_filter()
                kf = self._kf
                x = kf.x
            else:
                x = kf.step(self._z, dt)
            att[:] = x[self._angle_idx]
        self.last_latency = latency
        if comp:
            if has_gyro and self._code == 0:
                _predict_history(att, self._hist_t, self._hist_w, self._hist_meta,
                                 t - latency, t)
            elif kf is not None and self._rate_idx is not None:
                att += kf.x[self._rate_idx] * latency
        self._started = True
        return att

    def propagate(self, gyro: np.ndarray, dt: float) -> np.ndarray:
        """Advance the estimate by the body rate ``gyro`` (3,) rad/s over ``dt`` s between
        samples (``"zxy"`` kinematics; held for ``"paper"``); returns :attr:`estimate`."""
        if self._code == 0:
            _propagate(self._att, gyro, dt)
        return self._att


#: filter_angles keywords :func:`filter_attitude` sets itself.
_OWN = frozenset({"model", "dt", "t", "degrees", "wrap", "unwrap", "out", "rates", "smooth"})


def filter_attitude(attitude, *, model: str = "paper", t=None, dt=None, gyro=None,
                    gyro_r=None, sequence: str = "zxy", smooth: bool = False, out=None,
                    **params) -> np.ndarray:
    """Filter a whole attitude series (the batch form of :class:`AttitudeFilter`).

    :func:`steadyaim.estimation.kalman.filter_angles` on the three angles (the same
    compiled Kalman step as :meth:`AttitudeFilter.update`), each estimate wrapped into
    (-π, π].

    Parameters
    ----------
    attitude : array_like, shape (N, 3)
        (yaw, pitch, roll) in ``sequence``, rad. NaN marks a dropout.
    model, t, dt, smooth, out
        As in ``filter_angles`` (``model`` one of its ``MODELS``; ``t`` (N,) s, ``dt`` s).
    gyro : array_like, shape (N, 3), optional
        Body rates (x right, y forward, z up), rad/s, on the attitude rows, fused as
        ``"zxy"`` Euler rates (:func:`euler_rates_zxy` of the measured angles) with
        variance ``gyro_r`` (rad/s)²; cv model and ``"zxy"`` angles only.
    **params
        The model's parameters in radians (``q``, ``r``, ``p0``, ``gate``,
        ``accel_psd``, ``p0_rate``, ``adapt``, ...), as in ``filter_angles``.

    Returns
    -------
    ndarray, shape (N, 3)
        Filtered (yaw, pitch, roll), rad, each in (-π, π].

    Examples
    --------
    A yaw turning through ±180° is filtered without a 360° jump:

    >>> import numpy as np
    >>> from steadyaim.estimation.attitude import filter_attitude
    >>> yaw = np.angle(np.exp(1j * np.linspace(3.0, 3.3, 31)))  # wraps at row 15
    >>> att = np.c_[yaw, np.zeros(31), np.zeros(31)]
    >>> est = filter_attitude(att, model="cv", dt=0.1)
    >>> bool(np.abs(np.angle(np.exp(1j * (est[:, 0] - yaw)))).max() < 0.01)
    True
    """
    own = set(params) & _OWN
    if own:
        raise ValueError(f"{', '.join(sorted(own))}: set by filter_attitude itself")
    Z = np.asarray(attitude, dtype=np.float64)
    if Z.ndim != 2 or Z.shape[1] != 3:
        raise ValueError(f"attitude must have shape (N, 3); got {Z.shape}")
    sequence_code(sequence)
    kw = dict(params)
    if gyro is not None:
        if sequence_code(sequence) != 0:
            raise ValueError(f"gyro rates are fused as zxy Euler rates; sequence is "
                             f"{sequence!r}")
        if model != "cv":
            raise ValueError("gyro rates need the constant-velocity model (model='cv')")
        W = np.asarray(gyro, dtype=np.float64)
        if W.shape != Z.shape:
            raise ValueError(f"gyro must have the shape of attitude {Z.shape}; got {W.shape}")
        kw["rates"] = euler_rates_zxy(Z, W)
        kw["gyro_r"] = gyro_r
    elif gyro_r is not None:
        raise ValueError("gyro_r needs gyro (the rates it is the variance of)")
    return filter_angles(Z, model=model, t=t, dt=dt, wrap=True, smooth=smooth, out=out, **kw)
