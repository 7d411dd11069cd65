"""INS measurement model of the ``[ins]`` table (the paper's Table 1): ``attitude_ins =
attitude_true + e_slow + e_white`` per angle (yaw, pitch, roll), ``e_slow`` the
attitude-angle error (Gauss–Markov, τ = 0 white, ``inf`` constant), ``e_white`` white;
gyros: true rate + white noise. See docs/simulation.md#ins-and-installation-error.
"""

from __future__ import annotations

import math

import numpy as np

from steadyaim.sim.sensors import gauss_markov_series

__all__ = ["gauss_markov", "ins_attitude", "gyro_rates"]


def gauss_markov(n: int, dt: float, sigma: float, tau: float, rng: np.random.Generator, k: int = 3):
    """:func:`~steadyaim.sim.sensors.gauss_markov_series` (n, k) of one ``sigma`` and ``tau``,
    drawn as the ``[ins]`` flights always drew it: k normals for σ = 0 or τ = inf, n·k for
    τ = 0, else a start value and n innovations (the first unused)."""
    if sigma == 0.0:
        rng.standard_normal(k)
        return np.zeros((n, k))
    if tau == 0.0:
        xi = rng.standard_normal((n, k))
    else:
        e0 = rng.standard_normal((1, k))
        xi = (np.broadcast_to(e0, (n, k)) if math.isinf(tau)
              else np.vstack([e0, rng.standard_normal((n, k))[1:]]))
    return gauss_markov_series(xi, dt, (sigma,) * k, (tau,) * k)


def ins_attitude(attitude_true, dt: float, *, noise_std, error_std: float, error_tau: float, rng):
    """Measured (yaw, pitch, roll), rad, shape ``(N, 3)``; see the module docstring.

    Returns
    -------
    attitude_ins : ndarray, shape (N, 3)
    error : ndarray, shape (N, 3)
        The slow attitude-angle error alone (``e_slow``), for diagnostics.
    """
    a = np.asarray(attitude_true, dtype=float)
    n = a.shape[0]
    slow = gauss_markov(n, dt, error_std, error_tau, rng)
    white = rng.standard_normal((n, 3)) * np.asarray(noise_std, dtype=float)
    return a + slow + white, slow


def gyro_rates(rates_true, *, noise_std: float, rng) -> np.ndarray:
    """Measured body rates, rad/s, shape ``(N, 3)``."""
    r = np.asarray(rates_true, dtype=float)
    return r + noise_std * rng.standard_normal(r.shape)
