"""Presets: the paper's filter (Table 1), the constant-velocity model, the adaptive variant."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from steadyaim._validate import as_float_array
from steadyaim.estimation.kalman.params import (
    KalmanParams,
    _per_axis,
    _posfloat,
    _posint,
    cv_blocks,
)
from steadyaim.estimation.kalman.state import KalmanState

__all__ = ["PAPER_TABLE1", "paper_params", "paper_state", "cv_params", "adaptive_params",
           "CV_ACCEL_PSD_DEG", "CV_P0_RATE_DEG"]

#: Table 1 of the paper, in the paper's units (degrees and degrees²).
PAPER_TABLE1: dict[str, Any] = {
    "P0_deg2": 1.0,
    "Q_deg2": 1e-4,
    "R_deg2": 0.09,
    "attitude_std_deg": (0.01, 0.01, 0.01),
    "measurement_std_deg": 0.3,
    "true_deg": (120.0, 60.0, 80.0),
    "initial_estimate_deg": (120.2, 60.1, 80.0),
    "duration_s": 60.0,
}

#: Default angular-acceleration spectral density of the cv model, deg²/s³.
CV_ACCEL_PSD_DEG = 1e3
#: Default initial rate variance of the cv model, (deg/s)².
CV_P0_RATE_DEG = 30.0**2

_DEG2 = (math.pi / 180.0) ** 2


def paper_params(
    k: int = 3, *, degrees_unit: bool = True, gate: float | None = None, q=None, r=None
) -> KalmanParams:
    """The paper's filter (eqs. 24-30 with Table 1): k angle states, Φ = H = Γ = I.

    Per step, as in the paper (Table 1's Q has no sample time: no time-stamped input).
    See docs/kalman.md#the-papers-preset-table-1--units.

    Parameters
    ----------
    k : int
        Number of angle states (the paper: 3, ``X = [α β γ]ᵀ``, eq. 21).
    degrees_unit : bool
        True (default): Table 1's ``Q = 1e-4`` and ``R = 0.09`` are deg², converted to
        rad² (a filter in **radians**). False: used as they stand (a filter in degrees,
        which does **not** wrap: the kernels wrap at ±π).
    gate : float, optional
        NIS gate, see :class:`KalmanParams`.
    q, r : float, optional
        Process and measurement variance per step in the filter's unit (rad², or deg²
        with ``degrees_unit=False``) instead of Table 1's.

    Returns
    -------
    KalmanParams
        All states angles; P0 and x0 are state: see :func:`paper_state`.

    Examples
    --------
    Table 1's Q = 1e-4 deg² and R = 0.09 deg², in rad²:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> p = sa.paper_params(k=1)
    >>> bool(np.isclose(p.Q[0, 0], 1e-4 * (np.pi / 180) ** 2)), bool(
    ...     np.isclose(p.R[0, 0], 0.09 * (np.pi / 180) ** 2))
    (True, True)

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, eqs. 24-25 and Table 1.
    """
    k = _posint("k", k)
    u = _DEG2 if degrees_unit else 1.0
    q = PAPER_TABLE1["Q_deg2"] * u if q is None else _posfloat("q", q, allow_zero=True)
    r = PAPER_TABLE1["R_deg2"] * u if r is None else _posfloat("r", r)
    # a wrap at ±π of an innovation in degrees would turn +5° into 5 - 2π = -1.28°
    return KalmanParams(Phi=np.eye(k), H=np.eye(k), Q=q * np.eye(k), R=r * np.eye(k),
                        angle_mask=np.full(k, bool(degrees_unit)), gate=gate)


def paper_state(x0, *, degrees: bool = False, degrees_unit: bool = True) -> KalmanState:
    """Initial state of the paper's filter: ``x0`` from the caller, ``P0 = 1 deg²·I`` (Table 1).

    Parameters
    ----------
    x0 : (k,) array
        Initial angle estimate, rad (degrees with ``degrees=True``; the paper: (120.2°,
        60.1°, 80°)).
    degrees : bool
        ``x0`` is in degrees (converted to radians).
    degrees_unit : bool
        As in :func:`paper_params`: P0 in rad² (default) or 1 in the filter's own unit.

    Examples
    --------
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> s = sa.paper_state([120.2, 60.1], degrees=True)  # Table 1's initial estimate
    >>> np.degrees(s.x).round(9).tolist()
    [120.2, 60.1]
    >>> (s.P * (180 / np.pi) ** 2).round(12).tolist()  # Table 1's P0 = 1 deg², in rad²
    [[1.0, 0.0], [0.0, 1.0]]

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, Table 1.
    """
    x0 = as_float_array("x0", x0)
    if x0.ndim != 1:
        raise ValueError(f"x0 must have shape (k,); got {x0.shape}")
    if degrees:
        x0 = np.radians(x0)
    u = _DEG2 if degrees_unit else 1.0
    return KalmanState(x0, PAPER_TABLE1["P0_deg2"] * u * np.eye(x0.shape[0]))


def cv_params(dt, *, accel_psd, r, k: int = 3, gyro_r=None, gate: float | None = None
              ) -> KalmanParams:
    """Per-axis constant-velocity model: states ``[θ0, ω0, θ1, ω1, ...]``.

    Per axis Φ = [[1, dt], [0, 1]], Q = q [[dt³/3, dt²/2], [dt²/2, dt]] (white-noise
    acceleration); see docs/kalman.md#filters-that-track-sudden-changes.

    Parameters
    ----------
    dt : float
        Sample time, s.
    accel_psd : float or (k,) array
        Spectral density q of the angular-acceleration white noise, rad²/s³
        (per axis or one for all). Larger tracks sudden changes faster.
    r : float or (k,) array
        Angle measurement variance, rad².
    k : int
        Number of axes.
    gyro_r : float or (k,) array, optional
        Rate measurement variance, (rad/s)². If given, the measurement is
        ``[θ0..θ(k-1), ω0..ω(k-1)]`` (2k components): angles then gyro rates.
    gate : float, optional
        NIS gate, see :class:`KalmanParams`.

    Returns
    -------
    KalmanParams
        n = 2k states (angles wrapped), Γ = I, k (or 2k) components; *timed*:
        ``KalmanFilter.run(Z, dt=...)`` and ``step(z, dt=...)`` take each interval.

    Examples
    --------
    Each axis is (angle, rate) with the transition ``[[1, dt], [0, 1]]``:

    >>> import steadyaim as sa
    >>> p = sa.cv_params(0.01, accel_psd=1e-3, r=1e-4, k=1)
    >>> p.Phi.tolist(), p.H.tolist()
    ([[1.0, 0.01], [0.0, 1.0]], [[1.0, 0.0]])

    References
    ----------
    .. [2] Y. Bar-Shalom, X. R. Li and T. Kirubarajan, "Estimation with Applications to
       Tracking and Navigation", Wiley, 2001, Sec. 6.2 (continuous white-noise
       acceleration model).
    """
    k = _posint("k", k)
    dt = _posfloat("dt", dt)
    qa = _per_axis("accel_psd", accel_psd, k, allow_zero=True)
    ra = _per_axis("r", r, k)
    n = 2 * k
    Phi, Q = cv_blocks(dt, qa)
    if gyro_r is None:  # the angles, then (with gyro_r) the rates
        H, R = np.eye(n)[0::2], np.diag(ra)
    else:
        H = np.eye(n)[np.r_[0:n:2, 1:n:2]]
        R = np.diag(np.concatenate([ra, _per_axis("gyro_r", gyro_r, k)]))
    return KalmanParams(Phi=Phi, H=H, Q=Q, R=R, angle_mask=np.arange(n) % 2 == 0, gate=gate,
                        dt=dt, accel_psd=qa)


def adaptive_params(k: int = 3, *, q=None, r=None, adapt: str = "Q", window: int = 10,
                    alpha: float = 1e-3, adapt_max: float = 1e6, gate: float | None = None
                    ) -> KalmanParams:
    """The paper's Φ = H = I model with innovation-adaptive Q (or R).

    A window chi-square test on the nominal NIS inflates ΓQΓᵀ (or R) by covariance
    matching; the factor applied is ``KalmanResult.scale``. See
    docs/kalman.md#filters-that-track-sudden-changes.

    Parameters
    ----------
    k : int
        Number of angle states.
    q, r : float, optional
        Process and measurement variance per step, rad² (default Table 1's
        1e-4 deg² and 0.09 deg², converted).
    adapt : {"Q", "R"}
        What to inflate.
    window, alpha, adapt_max
        See :class:`KalmanParams` (``adapt_window``, ``adapt_alpha``, ``adapt_max``).

    Examples
    --------
    The paper's model, with Q scaled from the innovations:

    >>> import steadyaim as sa
    >>> a, p = sa.adaptive_params(k=1), sa.paper_params(k=1)
    >>> a.adapt, bool((a.Q == p.Q).all() and (a.R == p.R).all())
    ('Q', True)

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access
    .. [2] R. K. Mehra, "On the identification of variances and adaptive Kalman
       filtering", IEEE Transactions on Automatic Control 15(2), 175-184, 1970.
    """
    base = paper_params(k, q=q, r=r, gate=gate)
    if adapt not in ("Q", "R"):
        raise ValueError(f"adapt must be 'Q' or 'R'; got {adapt!r}")
    return base.replace(adapt=adapt, adapt_window=window, adapt_alpha=alpha, adapt_max=adapt_max)
