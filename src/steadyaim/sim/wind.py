"""Wind: Dryden continuous turbulence (MIL-F-8785C / MIL-HDBK-1797) and "1 − cosine" gusts.

Velocities in m/s, the gust velocity being that of the air relative to the ground, along
the body axes of :mod:`steadyaim.conventions` (x right, y forward, z up). The low-altitude
intensities and scale lengths (:func:`dryden_low_altitude`), the spectra
(:func:`dryden_psd`), the shaping filters driven by white noise of intensity π and their
exact discretisation (Van Loan, stationary start), the discrete gust and the rotational
gusts: docs/simulation.md#wind and #wind-model-the-standards-axes-and-rotational-gusts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from scipy.linalg import expm, solve_continuous_lyapunov

from steadyaim.conventions import FT  # metres per foot, re-exported
from steadyaim.sim._iir import lfilter1, tf2ss_strictly_proper
from steadyaim.sim.sensors import gauss_markov_series

__all__ = [
    "FT",
    "KNOT",
    "W20_LIGHT",
    "W20_MODERATE",
    "W20_SEVERE",
    "DrydenParams",
    "dryden_low_altitude",
    "dryden_psd",
    "dryden_transfer_functions",
    "dryden_turbulence",
    "one_minus_cosine_gust",
]

KNOT = 1852.0 / 3600.0  #: m/s per knot
#: W20 (wind speed at 20 ft) of MIL-HDBK-1797's light / moderate / severe turbulence, m/s.
W20_LIGHT = 15.0 * KNOT
W20_MODERATE = 30.0 * KNOT
W20_SEVERE = 45.0 * KNOT

#: Intensity of the driving white noise (autocovariance ``π δ(τ)``) so that ``|H|² = Φ``.
_NOISE_INTENSITY = math.pi


@dataclass(frozen=True)
class DrydenParams:
    """Dryden turbulence intensities and scale lengths (SI).

    Attributes
    ----------
    sigma : tuple of 3 float
        RMS gust velocity along body (x right, y forward, z up), m/s:
        ``(sigma_v, sigma_u, sigma_w)``.
    length : tuple of 3 float
        Scale lengths along the same axes, m: ``(L_v, L_u, L_w)``.
    airspeed : float
        True airspeed ``V``, m/s.
    """

    sigma: tuple[float, float, float]
    length: tuple[float, float, float]
    airspeed: float


def dryden_low_altitude(altitude: float, airspeed: float, w20: float) -> DrydenParams:
    """MIL-HDBK-1797 low-altitude Dryden intensities and scale lengths.

    Parameters
    ----------
    altitude : float
        Height above ground, m; the formulas hold for 10 ft < h < 1000 ft (3 m –
        305 m) and ``altitude`` outside that range raises ``ValueError``.
    airspeed : float
        True airspeed, m/s (> 0).
    w20 : float
        Wind speed at 20 ft, m/s (>= 0); see :data:`W20_LIGHT` and friends.

    Returns
    -------
    DrydenParams
        ``sigma = (sigma_v, sigma_u, sigma_w)`` and ``length = (L_v, L_u, L_w)``
        along body x (lateral), y (longitudinal), z (vertical).
    """
    h_ft = altitude / FT
    if not (10.0 <= h_ft <= 1000.0):
        raise ValueError(f"altitude must be within 3.05 .. 304.8 m (10-1000 ft); got {altitude} m")
    if not airspeed > 0:
        raise ValueError(f"airspeed must be > 0; got {airspeed}")
    if not w20 >= 0:
        raise ValueError(f"w20 must be >= 0; got {w20}")
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / k**0.4
    L_w = h_ft * FT
    L_uv = h_ft / k**1.2 * FT
    return DrydenParams((sigma_uv, sigma_uv, sigma_w), (L_uv, L_uv, L_w), float(airspeed))


def dryden_psd(omega, sigma: float, length: float, airspeed: float, *, kind: str) -> np.ndarray:
    """One-sided Dryden PSD ``Φ(ω)`` in (m/s)² per rad/s (see the module docstring).

    Parameters
    ----------
    omega : array_like
        Temporal angular frequency, rad/s (>= 0).
    kind : {"u", "v", "w"}
        ``"u"`` longitudinal (first-order form); ``"v"`` / ``"w"`` lateral and
        vertical (second-order form).
    """
    w = np.asarray(omega, dtype=float)
    a = (length * w / airspeed) ** 2
    if kind == "u":
        return sigma**2 * 2 * length / (math.pi * airspeed) / (1 + a)
    if kind in ("v", "w"):
        return sigma**2 * length / (math.pi * airspeed) * (1 + 3 * a) / (1 + a) ** 2
    raise ValueError(f"kind must be 'u', 'v' or 'w'; got {kind!r}")


def dryden_transfer_functions(params: DrydenParams) -> list[tuple[np.ndarray, np.ndarray]]:
    """Numerator/denominator (descending powers of ``s``) of the shaping filters along x, y, z."""
    V = params.airspeed
    out = []
    for axis, (sigma, L) in enumerate(zip(params.sigma, params.length)):
        T = L / V
        if axis == 1:  # longitudinal u: first order
            num = np.array([sigma * math.sqrt(2 * L / (math.pi * V))])
            den = np.array([T, 1.0])
        else:  # lateral v (x) and vertical w (z): second order
            g = sigma * math.sqrt(L / (math.pi * V))
            num = g * np.array([math.sqrt(3) * T, 1.0])
            den = np.array([T * T, 2 * T, 1.0])
        out.append((num, den))
    return out


@dataclass(frozen=True)
class _Discrete:
    Phi: np.ndarray  # (n, n) state transition exp(A dt)
    chol_Qd: np.ndarray  # (n, n) Cholesky factor of the process-noise covariance
    chol_P: np.ndarray  # (n, n) Cholesky factor of the stationary state covariance
    C: np.ndarray  # (n,) output row


@lru_cache(maxsize=64)
def _discretise_cached(num: tuple, den: tuple, dt: float) -> _Discrete:
    return _discretise(np.array(num), np.array(den), dt)


def _discretise(num, den, dt: float) -> _Discrete:
    """Exact zero-mean-noise discretisation (Van Loan) of a strictly proper SISO filter."""
    A, B, C, D = tf2ss_strictly_proper(num, den)
    if np.any(np.abs(D) > 0):  # pragma: no cover - the Dryden filters are strictly proper
        raise ValueError("shaping filter must be strictly proper")
    n = A.shape[0]
    BQB = (B @ B.T) * _NOISE_INTENSITY
    # Van Loan: expm([[-A, BQB], [0, A^T]] dt) = [[., Phi^-1 Qd], [0, Phi^T]]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = BQB
    M[n:, n:] = A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    P = solve_continuous_lyapunov(A, -BQB)
    P = 0.5 * (P + P.T)
    jitter = 1e-15 * max(1.0, float(np.trace(P)))
    return _Discrete(
        Phi,
        np.linalg.cholesky(Qd + jitter * np.eye(n)),
        np.linalg.cholesky(P + jitter * np.eye(n)),
        C.reshape(-1).astype(float),
    )


@njit(cache=True, error_model="numpy")
def _run_filter(Phi, L_Qd, C, x0, xi):  # pragma: no cover - compiled
    n = Phi.shape[0]
    N = xi.shape[0]
    out = np.empty(N)
    x = x0.copy()
    tmp = np.empty(n)
    for k in range(N):
        acc = 0.0
        for i in range(n):
            acc += C[i] * x[i]
        out[k] = acc
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += Phi[i, j] * x[j] + L_Qd[i, j] * xi[k, j]
            tmp[i] = s
        for i in range(n):
            x[i] = tmp[i]
    return out


def dryden_turbulence(
    params: DrydenParams, n: int, dt: float, rng: np.random.Generator
) -> np.ndarray:
    """Sampled Dryden turbulence along body x, y, z.

    Parameters
    ----------
    params : DrydenParams
    n : int
        Number of samples.
    dt : float
        Sample interval, s.
    rng : numpy.random.Generator
        Source of the white noise (the only randomness; same state, same output).

    Returns
    -------
    ndarray, shape (n, 3)
        Gust velocity, m/s, stationary from the first sample.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0; got {n}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0; got {dt}")
    out = np.zeros((n, 3))
    for axis, (num, den) in enumerate(dryden_transfer_functions(params)):
        k = len(den) - 1
        if params.sigma[axis] == 0.0:
            rng.standard_normal((n + 1, k))  # keep the stream aligned
            continue
        d = _discretise_cached(tuple(num), tuple(den), float(dt))
        z = rng.standard_normal((n + 1, k))
        x0 = d.chol_P @ z[0]
        out[:, axis] = _run_filter(d.Phi, d.chol_Qd, d.C, x0, np.ascontiguousarray(z[1:]))
    return out


def one_minus_cosine_gust(
    t, *, onset: float, length: float, airspeed: float, amplitude
) -> np.ndarray:
    """MIL-F-8785C discrete gust: "1 − cosine" rise over ``length`` metres, then held.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time, s.
    onset : float
        Time the UAV enters the gust, s.
    length : float
        Gust length ``d_m`` (distance over which it builds up), m (> 0).
    airspeed : float
        m/s (> 0); the rise time is ``length / airspeed``.
    amplitude : array_like, shape (3,)
        ``V_m`` along body x, y, z, m/s.

    Returns
    -------
    ndarray, shape (N, 3)
    """
    if not length > 0:
        raise ValueError(f"length must be > 0; got {length}")
    if not airspeed > 0:
        raise ValueError(f"airspeed must be > 0; got {airspeed}")
    t = np.asarray(t, dtype=float)
    x = np.clip(airspeed * (t - onset), 0.0, length)
    shape = 0.5 * (1.0 - np.cos(np.pi * x / length))
    return shape[:, None] * np.asarray(amplitude, dtype=float)[None, :]


def bilinear_first_order(b1: float, b0: float, a1: float, a0: float, fs: float):
    """Bilinear (Tustin) transform of ``(b1 s + b0) / (a1 s + a0)`` at sample rate ``fs``.

    ``s = 2 fs (z - 1)/(z + 1)`` in closed form: what :func:`scipy.signal.bilinear` gives for
    a first-order filter (the same ``(b, a)`` in powers of z⁻¹, ``a[0] = 1``) without its
    general polynomial machinery, which cost more than the filtering here.
    """
    k = 2.0 * fs
    d0 = k * a1 + a0
    return (np.array([(k * b1 + b0) / d0, (b0 - k * b1) / d0]),
            np.array([1.0, (a0 - k * a1) / d0]))


def dryden_rotational(params: DrydenParams, span: float, v_g, w_g, dt: float,
                      rng: np.random.Generator) -> np.ndarray:
    """MIL-F-8785C rotational turbulence (p_g, q_g, r_g), rad/s, shape (n, 3).

    * ``p_g`` (about the longitudinal axis): ``Φ_p = σ_w²/(V L_w) · 0.8 (π L_w/4b)^{1/3}
      / (1 + (4bω/πV)²)`` — a first-order Gauss–Markov process with τ = 4b/(πV) and variance
      ``Φ_p(0) π/(2τ)``, exactly discretised;
    * ``q_g = (s/V)/(1 + (4b/πV) s) · w_g`` and ``r_g = −(s/V)/(1 + (3b/πV) s) · v_g`` from the
      sampled vertical and lateral linear components (bilinear transform).

    ``L_w``, ``σ_w`` and ``V`` from ``params`` (8785C lengths), ``span`` = b, m.
    """
    V = params.airspeed
    sw = params.sigma[2]
    Lw = params.length[2]
    n = len(v_g)
    tau = 4 * span / (math.pi * V)
    phi0 = sw**2 / (V * Lw) * 0.8 * (math.pi * Lw / (4 * span)) ** (1.0 / 3.0)
    sp = math.sqrt(phi0 * math.pi / (2 * tau))
    p = gauss_markov_series(rng.standard_normal((n, 1)), dt, (sp,), (tau,))[:, 0]
    bq, aq = bilinear_first_order(1.0 / V, 0.0, 4 * span / (math.pi * V), 1.0, 1.0 / dt)
    br, ar = bilinear_first_order(-1.0 / V, 0.0, 3 * span / (math.pi * V), 1.0, 1.0 / dt)
    q = lfilter1(bq, aq, np.asarray(w_g, dtype=float))
    r = lfilter1(br, ar, np.asarray(v_g, dtype=float))
    return np.stack([p, q, r], axis=-1)
