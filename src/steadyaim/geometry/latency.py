r"""Latency compensation: predict a time-stamped attitude to the command time.

A sample valid at ``t_s`` used at ``t_c`` turns with the body rate ω over
``h = t_c − t_s``: ``C(t_s + h) = exp(−[ω h×]) C(t_s)`` (Rodrigues, exact for a constant
rate), then the ``"zxy"`` angles (yaw kept continuous with the input). :func:`predict_one`
is the compiled kernel of the stepper and of :func:`predict_attitude`; without a gyro a cv
filter's Euler rates give ``θ + θ̇ h`` (:func:`predict_euler_rates`). See
docs/simulation.md, "Latency compensation".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["predict_one", "predict_attitude", "predict_euler_rates"]


@njit(cache=True, inline="always")
def _apply_zxy(yaw, pitch, roll, x, y, z):
    """``Ly(roll) Lx(pitch) Lz(yaw) v`` as plane rotations (as the aiming kernels)."""
    ca = math.cos(yaw)
    sa = math.sin(yaw)
    x, y = ca * x - sa * y, sa * x + ca * y
    cb = math.cos(pitch)
    sb = math.sin(pitch)
    y, z = cb * y + sb * z, -sb * y + cb * z
    cg = math.cos(roll)
    sg = math.sin(roll)
    x, z = cg * x - sg * z, sg * x + cg * z
    return x, y, z


@njit(cache=True)
def predict_one(yaw, pitch, roll, wx, wy, wz, h):
    """(yaw, pitch, roll) of ``"zxy"`` after turning with body rate ω for ``h`` s.

    Returns the input unchanged (bit for bit) when ``h == 0`` or ω = 0.
    """
    px = wx * h
    py = wy * h
    pz = wz * h
    th = math.sqrt(px * px + py * py + pz * pz)
    if th == 0.0:
        return yaw, pitch, roll
    ux = px / th
    uy = py / th
    uz = pz / th
    s = math.sin(th)
    c1 = 1.0 - math.cos(th)
    # R = exp(-[phi x]) = I - s [u x] + c1 [u x]^2
    r00 = 1.0 + c1 * (ux * ux - 1.0)
    r01 = s * uz + c1 * ux * uy
    r02 = -s * uy + c1 * ux * uz
    r10 = -s * uz + c1 * ux * uy
    r11 = 1.0 + c1 * (uy * uy - 1.0)
    r12 = s * ux + c1 * uy * uz
    r20 = s * uy + c1 * ux * uz
    r21 = -s * ux + c1 * uy * uz
    r22 = 1.0 + c1 * (uz * uz - 1.0)
    # columns of C = Ly Lx Lz: C e_x, C e_y, C e_z
    c00, c10, c20 = _apply_zxy(yaw, pitch, roll, 1.0, 0.0, 0.0)
    c01, c11, c21 = _apply_zxy(yaw, pitch, roll, 0.0, 1.0, 0.0)
    c02, c12, c22 = _apply_zxy(yaw, pitch, roll, 0.0, 0.0, 1.0)
    # rows of R C that the zxy angles need: row 1 (yaw, pitch), (0, 2) and (2, 2) (roll)
    m10 = r10 * c00 + r11 * c10 + r12 * c20
    m11 = r10 * c01 + r11 * c11 + r12 * c21
    m12 = r10 * c02 + r11 * c12 + r12 * c22
    m02 = r00 * c02 + r01 * c12 + r02 * c22
    m22 = r20 * c02 + r21 * c12 + r22 * c22
    if m12 > 1.0:
        m12 = 1.0
    elif m12 < -1.0:
        m12 = -1.0
    p = math.asin(m12)
    y = math.atan2(m10, m11)
    d = y - yaw
    d = d - 2.0 * math.pi * math.floor((d + math.pi) / (2.0 * math.pi))
    r = math.atan2(-m02, m22)
    dr = r - roll
    dr = dr - 2.0 * math.pi * math.floor((dr + math.pi) / (2.0 * math.pi))
    return yaw + d, p, roll + dr


@njit(cache=True)
def _predict_batch(att, w, h, out):
    for i in range(att.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = predict_one(att[i, 0], att[i, 1], att[i, 2], w[i, 0],
                                                      w[i, 1], w[i, 2], h[i])


def predict_attitude(attitude, rates_body, horizon) -> np.ndarray:
    """Predict ``"zxy"`` (yaw, pitch, roll) ahead by ``horizon`` with constant body rates.

    Parameters
    ----------
    attitude : array_like, shape (..., 3)
        (yaw, pitch, roll) at the sample's validity time, rad.
    rates_body : array_like, shape (..., 3)
        Body rates (x right, y forward, z up), rad/s, e.g. the latest gyro sample.
    horizon : array_like, shape (...)
        Command time minus validity time, s (the latency; may be 0).

    Returns
    -------
    ndarray, shape (..., 3)
        rad; yaw continuous with the input's.

    Examples
    --------
    Level, a rate about the body's up axis turns the nose left: the heading (clockwise
    from North) falls by rate × horizon; a rate about the right axis raises the nose:

    >>> import steadyaim as sa
    >>> sa.predict_attitude([0.3, 0.0, 0.0], [0.0, 0.0, 0.1], 1.0).round(12) + 0.0
    array([0.2, 0. , 0. ])
    >>> sa.predict_attitude([0.3, 0.0, 0.0], [0.1, 0.0, 0.0], 1.0).round(12) + 0.0
    array([0.3, 0.1, 0. ])
    """
    a = np.asarray(attitude, dtype=float)
    w = np.asarray(rates_body, dtype=float)
    h = np.asarray(horizon, dtype=float)
    shape = np.broadcast_shapes(a.shape[:-1], w.shape[:-1], h.shape)
    if a.shape[-1:] != (3,) or w.shape[-1:] != (3,):
        raise ValueError("attitude and rates_body must have a last axis of 3")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(w)) and np.all(np.isfinite(h))):
        raise ValueError("attitude, rates_body and horizon must be finite")
    A = np.ascontiguousarray(np.broadcast_to(a, shape + (3,)).reshape(-1, 3))
    W = np.ascontiguousarray(np.broadcast_to(w, shape + (3,)).reshape(-1, 3))
    H = np.ascontiguousarray(np.broadcast_to(h, shape).reshape(-1))
    out = np.empty_like(A)
    _predict_batch(A, W, H, out)
    return out.reshape(shape + (3,))


def predict_euler_rates(attitude, euler_rates, horizon) -> np.ndarray:
    """First-order prediction ``θ + θ̇ h`` from Euler-angle rates (a filter's rate state)."""
    a = np.asarray(attitude, dtype=float)
    r = np.asarray(euler_rates, dtype=float)
    h = np.asarray(horizon, dtype=float)
    return a + r * h[..., None]
