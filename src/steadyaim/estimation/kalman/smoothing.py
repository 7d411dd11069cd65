"""Offline tools: the steady state (DARE) and the Rauch-Tung-Striebel smoother."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steadyaim.estimation.kalman import _kernels as kk
from steadyaim.estimation.kalman.filter import KalmanResult
from steadyaim.estimation.kalman.params import KalmanParams, _readonly, cv_blocks

__all__ = ["SteadyState", "steady_state", "rts_smooth"]


@dataclass(frozen=True, eq=False)
class SteadyState:
    """Steady state of a constant model (discrete algebraic Riccati equation).

    Attributes
    ----------
    K : (n, k) array
        Steady-state gain (eq. 28).
    P_prior : (n, n) array
        Steady one-step prediction covariance ``P_{k/k-1}`` (eq. 27).
    P : (n, n) array
        Steady posterior covariance ``P_k`` (eq. 30).
    """

    K: np.ndarray
    P_prior: np.ndarray
    P: np.ndarray


def steady_state(params: KalmanParams) -> SteadyState:
    """Steady-state gain and covariances of a constant model (scipy DARE).

    :func:`scipy.linalg.solve_discrete_are` (``a = Φᵀ``, ``b = Hᵀ``) for ``P⁻``, then
    eqs. 28 and 30 (Joseph form); the nominal model (no adaptation or gating).
    ``ValueError`` when no stabilising solution exists (docs/kalman.md#offline-tools).

    Examples
    --------
    For the paper's scalar random walk the Riccati equation has the closed form
    ``P = (-Q + sqrt(Q² + 4 Q R)) / 2`` (Table 1, deg²):

    >>> import math
    >>> import steadyaim as sa
    >>> ss = sa.steady_state(sa.paper_params(k=1, degrees_unit=False))
    >>> Q, R = 1e-4, 0.09
    >>> print(f"{ss.P[0, 0]:.12f} {(-Q + math.sqrt(Q * Q + 4 * Q * R)) / 2:.12f}")
    0.002950416638 0.002950416638

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, eqs. 26-30.
    """
    from scipy.linalg import solve_discrete_are

    if not isinstance(params, KalmanParams):
        raise ValueError(f"params must be a KalmanParams; got {type(params).__name__}")
    # Posed in scaled coordinates: each measurement of unit variance, each state of unit
    # process noise (a similarity transform: K and P map back exactly). In SI units the
    # variances of a model span 1e-12 rad² (an angle measured almost perfectly) to 1e-5
    # (rad/s)², and scipy's QZ reordering of that pencil fails ("too far from generalized
    # Schur form") although the solution is well defined (issue 28: budget --pipeline
    # open_loop with the attitude noise switched off).
    Phi, H, Qd, R = (np.asarray(a, dtype=np.float64) for a in (params.Phi, params.H, params.Qd,
                                                              params.R))
    rd, qd = np.diag(R), np.diag(Qd)
    s = np.where(rd > 0, 1.0 / np.sqrt(np.where(rd > 0, rd, 1.0)), 1.0)  # measurements
    d = np.where(qd > 0, np.sqrt(np.where(qd > 0, qd, 1.0)), 1.0)  # states: x = d * x'
    try:
        X = solve_discrete_are((Phi * d[None, :] / d[:, None]).T,
                               (H * d[None, :] * s[:, None]).T,
                               Qd / np.outer(d, d), R * np.outer(s, s))
    except (np.linalg.LinAlgError, ValueError) as e:
        raise ValueError(f"params: no stabilising Riccati solution ({e})") from None
    Pp = X * np.outer(d, d)
    Pp = 0.5 * (Pp + Pp.T)
    S = params.H @ Pp @ params.H.T + params.R
    K = np.linalg.solve(S, params.H @ Pp).T
    A = np.eye(params.n) - K @ params.H
    P = A @ Pp @ A.T + K @ params.R @ K.T
    return SteadyState(_readonly(K), _readonly(Pp), _readonly(0.5 * (P + P.T)))


def rts_smooth(params: KalmanParams, result: KalmanResult) -> tuple[np.ndarray, np.ndarray]:
    """Rauch-Tung-Striebel smoother over a filtered batch.

    Parameters
    ----------
    params : KalmanParams
        The model that produced ``result``.
    result : KalmanResult
        From :meth:`KalmanFilter.run`; with adaptive Q the inflated prior of each step
        (``result.scale``) is used, with a time-stamped run Φ(dt), Q(dt) of each row.

    Returns
    -------
    xs : (N, n) array
        Smoothed states.
    Ps : (N, n, n) array
        Smoothed covariances.

    Examples
    --------
    The smoother ends where the filter ends (the last sample has no future):

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> p = sa.paper_params(k=1)
    >>> r = sa.KalmanFilter(p, sa.paper_state([0.0])).run(
    ...     np.random.default_rng(0).normal(0.0, 0.01, (50, 1)))
    >>> x_s, P_s = sa.rts_smooth(p, r)
    >>> bool(np.allclose(x_s[-1], r.x[-1]) and np.allclose(P_s[-1], r.P[-1]))
    True

    References
    ----------
    .. [2] H. E. Rauch, F. Tung and C. T. Striebel, "Maximum likelihood estimates of
       linear dynamic systems", AIAA Journal 3(8), 1445-1450, 1965.
    """
    if not isinstance(result, KalmanResult):
        raise ValueError(f"result must be a KalmanResult; got {type(result).__name__}")
    X = np.ascontiguousarray(result.x)
    if X.shape[1] != params.n:
        raise ValueError(f"result has {X.shape[1]} states but params has {params.n}")
    N = X.shape[0]
    if N == 0:
        return X.copy(), np.zeros((0, params.n, params.n))
    P = np.ascontiguousarray(result.P)
    qs = result.scale if params.adapt == "Q" else np.ones(N)
    Xs = np.empty_like(X)
    Ps = np.empty_like(P)
    if result.dt is None:
        Phi, Qd = params.Phi[None], params.Qd[None]
    else:  # time-stamped run: the transition into each row at its own dt
        Phi, Qd = cv_blocks(result.dt, np.asarray(params.accel_psd))
    st = kk.rts_backward(np.ascontiguousarray(Phi), np.ascontiguousarray(Qd), X, P,
                         np.ascontiguousarray(qs, dtype=np.float64), Xs, Ps)
    if st != 0:
        raise ValueError("rts_smooth: a prior covariance is singular (Q = 0 with P → 0?)")
    return Xs, Ps

