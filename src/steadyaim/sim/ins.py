"""INS measurement model: attitude angles and gyro rates with the errors of Table 1.

``attitude_ins = attitude_true + e_slow + e_white`` per angle (yaw, pitch, roll):

* ``e_white`` — white noise, σ = "standard deviation of attitude angle"
  (Table 1: 0.01° per axis), independent per sample;
* ``e_slow`` — the "attitude-angle error" (Table 1: σ = 0.3°, the error the
  paper's measurement variance ``R = 0.09 deg² = (0.3°)²`` describes), a
  first-order Gauss-Markov process per axis with correlation time τ,
  discretised exactly (``e[k+1] = φ e[k] + σ sqrt(1 − φ²) ξ``,
  ``φ = exp(−dt/τ)``) and started from its stationary distribution. ``τ = 0``
  makes it white (independent per sample, the paper filter's own assumption and
  the default of the shipped scenarios); ``τ = inf`` a constant per flight (an
  alignment error).

Gyros: ``gyro_body = rates_body_true + white noise`` (σ per sample, rad/s).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["gauss_markov", "ins_attitude", "gyro_rates"]


def gauss_markov(n: int, dt: float, sigma: float, tau: float, rng: np.random.Generator, k: int = 3):
    """Stationary first-order Gauss-Markov sequences, shape ``(n, k)``, std ``sigma``.

    ``tau = 0`` gives white noise, ``tau = inf`` a constant per column (drawn once).
    """
    if sigma == 0.0:
        rng.standard_normal(k)
        return np.zeros((n, k))
    if tau == 0.0:
        return sigma * rng.standard_normal((n, k))
    e0 = sigma * rng.standard_normal(k)
    if math.isinf(tau):
        return np.broadcast_to(e0, (n, k)).copy()
    phi = math.exp(-dt / tau)
    xi = rng.standard_normal((n, k)) * sigma * math.sqrt(1.0 - phi * phi)
    xi[0] = e0
    # e[k] = phi e[k-1] + xi[k]: a first-order IIR filter along time
    from steadyaim.sim._iir import lfilter1

    return lfilter1([1.0], [1.0, -phi], xi)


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
