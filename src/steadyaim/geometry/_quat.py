"""Compiled (numba) inline forms of the rotation core for kernels: wxyz, Hamilton product.

The same conventions as :mod:`steadyaim.geometry.rotations` (``qmul`` is
:func:`~steadyaim.geometry.rotations.quat_multiply`, ``qexp`` is
:func:`~steadyaim.geometry.rotations.quat_from_rotvec`, ``qrot(q, v)`` is
``matrix_from_quat(q) @ v``); ``tests/test_rotations.py`` checks each against scipy.
Scalars in, tuples out, inlined into the caller (the AHRS kernels).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """a ⊗ b, wxyz."""
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


@njit(cache=True, inline="always")
def qexp(x, y, z):
    """Unit quaternion of the rotation vector (x, y, z) (radians)."""
    a = math.sqrt(x * x + y * y + z * z)
    if a < 1e-9:
        # second-order series, exact to double precision for such small angles
        return (1.0 - a * a / 8.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), s * x, s * y, s * z)


@njit(cache=True, inline="always")
def qnormalize(q0, q1, q2, q3):
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return (q0 / n, q1 / n, q2 / n, q3 / n)


@njit(cache=True, inline="always")
def qrot(q0, q1, q2, q3, x, y, z):
    """q v q* : coordinates of v (given in the rotated frame) in the reference frame."""
    # t = 2 (qv × v);  v' = v + w t + qv × t
    tx = 2.0 * (q2 * z - q3 * y)
    ty = 2.0 * (q3 * x - q1 * z)
    tz = 2.0 * (q1 * y - q2 * x)
    return (
        x + q0 * tx + (q2 * tz - q3 * ty),
        y + q0 * ty + (q3 * tx - q1 * tz),
        z + q0 * tz + (q1 * ty - q2 * tx),
    )
