"""Batch helper over arrays of angles: :func:`filter_angles` (uniform or time-stamped)."""

from __future__ import annotations

import math
from collections import namedtuple
from functools import lru_cache

import numpy as np

from steadyaim._validate import as_float_array, check_time_stamps
from steadyaim.estimation.kalman import _kernels as kk
from steadyaim.estimation.kalman.filter import KalmanFilter, branch_reference, check_values
from steadyaim.estimation.kalman.params import _posfloat
from steadyaim.estimation.kalman.presets import (
    _DEG2,
    CV_ACCEL_PSD_DEG,
    CV_P0_RATE_DEG,
    PAPER_TABLE1,
    adaptive_params,
    cv_params,
    paper_params,
)
from steadyaim.estimation.kalman.smoothing import rts_smooth
from steadyaim.estimation.kalman.state import KalmanState

__all__ = ["filter_angles", "MODELS", "AngleDiagnostics", "time_steps"]

#: Models accepted by :func:`filter_angles`.
MODELS = ("paper", "cv", "adaptive")

_KEYS = {
    "paper": {"q", "r", "p0", "gate"},
    "cv": {"accel_psd", "r", "p0", "p0_rate", "gate", "rates", "gyro_r"},
    "adaptive": {"q", "r", "p0", "gate", "adapt", "window", "alpha", "adapt_max"},
}


#: Per-row diagnostics of :func:`_filter_angles`: ``nis`` (N,), ``rejected`` (N, k) bool
#: (components rejected by the gate), ``scale`` (N,) (adaptive factor).
AngleDiagnostics = namedtuple("AngleDiagnostics", ["nis", "rejected", "scale"])


def time_steps(t, N: int, dt0: float | None = None, *, check_only: bool = False
               ) -> tuple[np.ndarray, float | None]:
    """``(intervals (N,), dt0)`` of time stamps ``t``: the interval before each row, the
    first ``dt0`` (default the median positive interval: the initial state is one
    nominal sample before ``t[0]``). ``ValueError`` naming ``t`` unless it is finite,
    (N,) and non-decreasing; ``check_only``: only the checks (returns ``(empty, dt0)``)."""
    T = as_float_array("t", t, finite=False)
    if T.shape != (N,):
        as_float_array("t", T)  # a NaN is named first, as everywhere
        raise ValueError(f"t must have shape ({N},) (one time stamp per row); got {T.shape}")
    d = np.empty(0 if check_only else N)
    if not kk.intervals(np.ascontiguousarray(T), d):  # the errors, in their documented order
        as_float_array("t", T)
        with np.errstate(over="ignore"):
            dd = np.diff(T)
        if np.any(dd < 0):
            i = int(np.flatnonzero(dd < 0)[0]) + 1
            raise ValueError(f"t must not decrease (row {i}: {T[i]} after {T[i - 1]})")
        raise ValueError("t spans more than a float can hold")
    check_time_stamps("t", T)  # |t| <= 1e10 s: cv's Q(dt) grows as dt³ (docs/errors.md)
    if check_only:
        return d, dt0
    if dt0 is None:
        pos = d[1:][d[1:] > 0]
        if len(pos) == 0:
            raise ValueError("t: need at least two distinct time stamps (or pass dt)")
        dt0 = float(np.median(pos))
    if N:
        d[0] = dt0
    return d, dt0


def _cached(fn, *args):
    """``fn(*args)`` through its cache (unhashable arguments: uncached, so they raise the
    preset's own ValueError)."""
    try:
        return fn(*args)
    except TypeError:
        return fn.__wrapped__(*args)


# presets are immutable: the same arguments give the same parameter object (and so its
# coefficients and compiled layouts are derived once per process, not once per call)
@lru_cache(maxsize=64)
def _paper(k, q, r, gate):
    return paper_params(k, q=q, r=r, gate=gate)


@lru_cache(maxsize=64)
def _adaptive(k, q, r, adapt, window, alpha, adapt_max, gate):
    return adaptive_params(k, q=q, r=r, adapt=adapt, window=window, alpha=alpha,
                           adapt_max=adapt_max, gate=gate)


@lru_cache(maxsize=64)
def _cv(dt, accel, r, k, gyro_r, gate):
    return cv_params(dt, accel_psd=accel, r=r, k=k, gyro_r=gyro_r, gate=gate)


def filter_angles(z, *, model: str = "paper", dt=None, t=None, x0=None, degrees: bool = False,
                  return_std: bool = False, smooth: bool = False, unwrap: bool = False,
                  wrap: bool = False, out=None, **params):
    """Filter an (N, k) array of angles with one of the :data:`MODELS`.

    Parameters
    ----------
    z : (N, k) or (N,) array
        Measured angles (radians; degrees with ``degrees=True``). NaN = dropout.
    model : {"paper", "cv", "adaptive"}
        ``"paper"``: :func:`paper_params` (Φ = H = I random walk with Table 1:
        Q = 1e-4 deg², R = 0.09 deg², P0 = 1 deg² per step); ``"cv"``:
        :func:`cv_params`; ``"adaptive"``: :func:`adaptive_params` (the paper's
        model with innovation-adaptive Q).
    dt : float, optional
        Sample time, s, of uniformly sampled ``z``; ``"cv"`` needs ``dt`` or ``t``, never
        both (``ValueError``).
    t : (N,) array, optional
        Time stamps, s (non-decreasing, within ±1e10 s). The cv model steps by each
        interval (x0, P0 one interval, the median, before ``t[0]``); the paper and
        adaptive models are per step: ``t`` is checked, each row is one step. See
        docs/kalman.md#time-stamped-input-irregular-sampling.
    x0 : (k,) array, optional
        Initial angle estimate; default the first finite value of each column.
    degrees : bool
        ``z``, ``x0``, the outputs **and the noise parameters** are in degrees
        (deg², deg²/s³, (deg/s)²) instead of radians.
    return_std : bool
        Also return the 1σ of each estimate, from P.
    smooth : bool
        Return the RTS-smoothed estimates (offline) instead of the filtered ones.
    unwrap : bool
        False (default): each estimate on the 2π branch closest to its measurement.
        True: the continuous filter state.
    wrap : bool
        Each estimate wrapped into (-π, π] (±180° with ``degrees``). Not with ``unwrap``.
    out : ndarray, optional
        C-contiguous float64 array of the estimates' shape to write them into (and
        return); it may be ``z`` itself, not another view overlapping ``z``. On an
        error its content is undefined.
    **params
        Model parameters (same unit system as ``z``):
        paper: ``q``, ``r``, ``p0``, ``gate``;
        cv: ``accel_psd`` (default 1e3 deg²/s³), ``r`` (0.09 deg²), ``p0``
        (= r), ``p0_rate`` (30² (deg/s)²), ``gate``, ``rates`` (N, k) gyro
        rates with ``gyro_r`` their variance;
        adaptive: ``q``, ``r``, ``p0``, ``gate``, ``adapt`` ("Q"/"R"),
        ``window``, ``alpha``, ``adapt_max``.

    Returns
    -------
    estimates : (N, k) array (or (N,) for 1-D ``z``)
    std : same shape, only with ``return_std=True``

    Examples
    --------
    >>> import numpy as np, steadyaim as sa
    >>> z = np.array([[10.0, 5.0], [10.2, 5.1], [9.9, 4.8]])          # degrees
    >>> est, std = sa.filter_angles(z, degrees=True, return_std=True)
    >>> est.shape, bool(np.all(std < 1.0))
    ((3, 2), True)
    >>> t = np.array([0.0, 0.1, 0.35])                                  # s, irregular
    >>> sa.filter_angles(z, model="cv", t=t, degrees=True).shape
    (3, 2)

    One sample of the paper's filter from x0 = 0 with Table 1's P0 = 1, Q = 1e-4,
    R = 0.09 deg² moves the estimate by the gain (P0 + Q) / (P0 + Q + R):

    >>> import steadyaim as sa
    >>> est = sa.filter_angles([[1.0]], model="paper", x0=[0.0], degrees=True)
    >>> print(f"{est[0, 0]:.10f} {(1 + 1e-4) / (1 + 1e-4 + 0.09):.10f}")
    0.9174387671 0.9174387671

    The constant-velocity model follows a ramp without lag:

    >>> import numpy as np
    >>> z = 0.5 * np.arange(300)[:, None] * 0.01  # 0.5 rad/s
    >>> bool(abs(sa.filter_angles(z, model="cv", dt=0.01)[-1, 0] - z[-1, 0]) < 1e-6)
    True

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, eqs. 24-30 and Table 1.
    .. [2] R. S. Bucy and P. D. Joseph, "Filtering for Stochastic Processes with
       Applications to Guidance", Interscience, 1968 (the Joseph-form covariance update).
    .. [3] G. J. Bierman, "Factorization Methods for Discrete Sequential Estimation",
       Academic Press, 1977 (processing a vector measurement one component at a time).
    """
    est, std, _ = _filter_angles(z, model=model, dt=dt, t=t, x0=x0, degrees=degrees,
                                 smooth=smooth, unwrap=unwrap, wrap=wrap, out=out,
                                 want_std=return_std, **params)
    return (est, std) if return_std else est


def _filter_angles(z, *, model, dt=None, t=None, x0=None, degrees=False, smooth=False,
                   unwrap=False, diagnostics=False, wrap=False, out=None, want_std=True,
                   **params):
    """:func:`filter_angles` returning ``(estimates, std, info)`` (``std`` None unless
    ``want_std`` or ``smooth``); ``info`` the :class:`KalmanResult` with ``smooth``, else
    an :class:`AngleDiagnostics` with ``diagnostics=True``, else None."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}; got {model!r}")
    if unwrap and wrap:
        raise ValueError("unwrap and wrap exclude each other (the continuous state, or "
                         "wrapped into (-π, π])")
    unknown = set(params) - _KEYS[model]
    if unknown:
        raise ValueError(f"unknown parameter(s) for model {model!r}: {', '.join(sorted(unknown))}"
                         f" (accepted: {', '.join(sorted(_KEYS[model]))})")
    if t is not None and dt is not None:  # which one holds? never guess (issue 28)
        raise ValueError("pass t (time stamps, s) or dt (uniform sample time, s), not both; "
                         "with t the interval before t[0] is the median of t's intervals")
    Z = as_float_array("z", z, finite=False)
    one_d = Z.ndim == 1
    if one_d:
        Z = Z[:, None]
    if Z.ndim != 2 or Z.shape[1] == 0:
        raise ValueError(f"z must have shape (N, k); got {Z.shape}")
    N, k = Z.shape
    u = 180.0 / math.pi if degrees else 1.0  # output unit per radian
    u2 = u * u
    dts = None
    if x0 is None:
        x0r = kk.first_finite(np.ascontiguousarray(Z), u)
        bad = np.flatnonzero(np.isnan(x0r))
        if len(bad):
            check_values(Z[:, bad[0]], "z")
            raise ValueError(f"z column {bad[0]} has no finite value; pass x0")
    else:
        x0r = as_float_array("x0", x0).reshape(-1) / u
        if x0r.shape != (k,):
            raise ValueError(f"x0 must have shape ({k},); got {np.shape(x0)}")

    def var(name, default_rad2, per=u2, allow_zero=False):
        v = params.get(name)
        return default_rad2 if v is None else _posfloat(name, v, allow_zero=allow_zero) / per

    gate = params.get("gate")
    r_def = PAPER_TABLE1["R_deg2"] * _DEG2
    Zin = Z
    if model in ("paper", "adaptive"):
        q = var("q", PAPER_TABLE1["Q_deg2"] * _DEG2, allow_zero=True)
        r = var("r", r_def)
        p0 = var("p0", PAPER_TABLE1["P0_deg2"] * _DEG2, allow_zero=True)
        if model == "paper":
            kp = _cached(_paper, k, q, r, gate)
        else:
            kp = _cached(_adaptive, k, q, r, params.get("adapt", "Q"), params.get("window", 10),
                         params.get("alpha", 1e-3), params.get("adapt_max", 1e6), gate)
        st = KalmanState._trusted(x0r, p0 * np.eye(k))  # x0r finite, p0 >= 0 checked
        angle_cols = np.arange(k)
        if t is not None:  # checked, but per-step models take one step per row
            time_steps(t, N, 1.0, check_only=True)
    else:
        if dt is None and t is None:
            raise ValueError("dt (sample time, s) or t (time stamps, s) is required for "
                             "model 'cv'")
        if dt is not None:
            dt = _posfloat("dt", dt)
        if t is not None:
            dts, dt = time_steps(t, N, dt)
        accel = var("accel_psd", CV_ACCEL_PSD_DEG * _DEG2, allow_zero=True)
        r = var("r", r_def)
        p0 = var("p0", r)
        p0_rate = var("p0_rate", CV_P0_RATE_DEG * _DEG2)
        rates = params.get("rates")
        gyro_r = params.get("gyro_r")
        if (rates is None) != (gyro_r is None):
            raise ValueError("rates and gyro_r go together (gyro rates and their variance)")
        if rates is not None:
            W = as_float_array("rates", rates, finite=False)
            if one_d and W.ndim == 1:
                W = W[:, None]
            if W.shape != Z.shape:
                raise ValueError(f"rates must have the shape of z {Z.shape}; got {W.shape}")
            check_values(W, "rates")
            Zin = np.concatenate([Z, W], axis=1)
            gyro_r = _posfloat("gyro_r", gyro_r) / u2
        kp = _cached(_cv, dt, accel, r, k, gyro_r, gate)
        xs0 = np.zeros(2 * k)
        xs0[0::2] = x0r
        st = KalmanState._trusted(xs0, np.diag(np.tile([p0, p0_rate], k)))  # checked
        angle_cols = 2 * np.arange(k)
    kf = KalmanFilter(kp, st)
    Zin = np.ascontiguousarray(Zin)
    est = None if out is None else _out_array(out, (N,) if one_d else (N, k))
    info = None
    if smooth:
        check_values(Zin, "z")
        res = kf.run(Zin / u, dt=dts)
        xs, Ps = rts_smooth(kp, res)
        est = np.empty((N, k)) if est is None else est
        std = np.empty((N, k))
        keep, last = branch_reference(k, bool(unwrap), bool(wrap))
        kk.emit_angles(xs, np.ascontiguousarray(np.diagonal(Ps, axis1=1, axis2=2)), Zin, u,
                       keep, last, angle_cols, est, std)
        info = res
    else:
        est, std, nis, rej, scale = kf._run_angles(Zin, unit=u, cols=angle_cols, unwrap=unwrap,
                                                   dt=dts, diagnostics=diagnostics,
                                                   wrap=bool(wrap), want_std=want_std,
                                                   out=est)
        if diagnostics:
            info = AngleDiagnostics(nis, rej, scale)
    if one_d:
        est, std = est[:, 0], None if std is None else std[:, 0]
    return est, std, info


def _out_array(out, shape) -> np.ndarray:
    """``out`` as the kernels' (N, k) output; ``ValueError`` naming it unless it is a
    C-contiguous float64 array of ``shape``."""
    if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.flags.c_contiguous
            and out.flags.writeable):
        raise ValueError("out must be a writeable C-contiguous float64 array")
    if out.shape != shape:
        raise ValueError(f"out must have shape {shape}; got {out.shape}")
    return out.reshape(shape[0], -1) if len(shape) == 1 else out
