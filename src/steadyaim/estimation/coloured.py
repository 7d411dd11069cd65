r"""What a Kalman filter leaves of measurement errors it does not model exactly.

In steady state (gain ``K``, ``A = (I − K H) Φ``) a measurement error reaches the state
linearly, so its covariance contribution is exact: white noise of covariance ``N`` by the
discrete Lyapunov equation ``X = A X Aᵀ + K N Kᵀ`` (:func:`excess_covariance` adds
``X(N) − X(R)`` to the filter's ``P``), a first-order Gauss–Markov error by the augmented
system ``[[A, φK], [0, φI]]`` (``(I − A)⁻¹ K c`` for a constant). See
docs/simulation.md; ``tests/test_uncertainty.py`` checks it against a Monte-Carlo run.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["closed_loop_matrices", "white_response", "gauss_markov_response",
           "excess_covariance"]


def closed_loop_matrices(params) -> tuple[np.ndarray, np.ndarray]:
    """``(A, K)`` of the steady-state filter: ``A = (I − K H) Φ``."""
    from steadyaim.estimation.kalman import steady_state

    K = np.asarray(steady_state(params).K)
    A = (np.eye(params.n) - K @ np.asarray(params.H)) @ np.asarray(params.Phi)
    return A, K


def white_response(A, K, N) -> np.ndarray:
    """(n, n) state-error covariance from white measurement noise of covariance ``N``."""
    from scipy.linalg import solve_discrete_lyapunov

    X = solve_discrete_lyapunov(A, K @ np.asarray(N, dtype=float) @ K.T)
    return 0.5 * (X + X.T)


def gauss_markov_response(A, K, G, phi: float) -> np.ndarray:
    """(n, n) state-error covariance from a Gauss–Markov measurement error (covariance
    ``G``, one-step correlation ``phi``; ``phi = 1``: a constant)."""
    G = np.asarray(G, dtype=float)
    n, k = K.shape
    if phi >= 1.0:
        M = np.linalg.solve(np.eye(n) - A, K)
        X = M @ G @ M.T
        return 0.5 * (X + X.T)
    if phi <= 0.0:
        return white_response(A, K, G)
    from scipy.linalg import solve_discrete_lyapunov

    F = np.block([[A, phi * K], [np.zeros((k, n)), phi * np.eye(k)]])
    Gam = np.vstack([K, np.eye(k)])
    Y = solve_discrete_lyapunov(F, (1.0 - phi * phi) * Gam @ G @ Gam.T)
    X = Y[:n, :n]
    return 0.5 * (X + X.T)


def excess_covariance(params, white_cov, gm_terms=()) -> np.ndarray:
    """(n, n) covariance to add to the filter's ``P`` for the true measurement errors.

    Parameters
    ----------
    params : KalmanParams
    white_cov : array_like, shape (k, k)
        True white measurement-noise covariance (the filter assumed ``params.R``).
    gm_terms : iterable of (G, tau, dt)
        Gauss–Markov measurement errors: stationary covariance ``G`` (k, k), correlation
        time ``tau`` (s, ``inf`` = constant) at filter step ``dt``. A ``tau = 0`` term is
        white (add it to ``white_cov`` instead).
    """
    A, K = closed_loop_matrices(params)
    X = white_response(A, K, np.asarray(white_cov, dtype=float) - np.asarray(params.R))
    for G, tau, dt in gm_terms:
        if not np.any(G):
            continue
        phi = 1.0 if math.isinf(tau) else math.exp(-dt / tau) if tau > 0 else 0.0
        X = X + gauss_markov_response(A, K, G, phi)
    return X

