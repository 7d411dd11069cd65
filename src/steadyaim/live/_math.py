"""Small scalar helpers of the live service: quaternions of MAVLink <-> steadyaim matrices.

MAVLink attitudes are ``q_ned_from_frd`` in ``wxyz`` order (ATTITUDE_QUATERNION, the
gimbal messages). steadyaim's matrices are ``C_body_from_geo`` with ENU and body
x right, y forward, z up (:mod:`steadyaim.conventions`). With the permutation
``P = C_ENU_FROM_NED = C_RFU_FROM_FRD`` (symmetric, its own inverse),
``C_body_from_geo = P C_frd_from_ned P`` and ``C_frd_from_ned = R(q)ᵀ``, ``R(q)`` the
matrix that takes FRD components to NED components.

These are one-sample helpers without validation (the batch, checked versions are in
:mod:`steadyaim.geometry.rotations`; ``tests/test_live_math.py`` checks these against them).
"""

from __future__ import annotations

import math

import numpy as np

from ..conventions import C_ENU_FROM_NED

__all__ = ["c_body_from_geo_of_q", "q_of_c_body_from_geo", "los_enu", "boresight_enu_of_q",
           "yaw_of_c_body_from_geo"]

_P = np.asarray(C_ENU_FROM_NED, dtype=float)


def _r_of_q(w, x, y, z) -> np.ndarray:
    """Active rotation matrix (FRD -> NED components) of a unit quaternion (wxyz)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 1e-9 or not math.isfinite(n):
        raise ValueError("quaternion has zero norm or is not finite")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def c_body_from_geo_of_q(q) -> np.ndarray:
    """``C_body_from_geo`` (ENU / RFU) of a MAVLink ``q_ned_from_frd`` (wxyz).

    ``P R(q)ᵀ P`` written out: ``C[i][j] = s_i s_j R[π(j)][π(i)]`` with ``π = (1, 0, 2)``
    and ``s = (1, 1, -1)`` (one allocation; this runs for every attitude message).
    """
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 1e-9 or not math.isfinite(n):
        raise ValueError("quaternion has zero norm or is not finite")
    w, x, y, z = w / n, x / n, y / n, z / n
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    return np.array([[r11, r01, -r21], [r10, r00, -r20], [-r12, -r02, r22]])


def q_of_c_body_from_geo(C) -> tuple[float, float, float, float]:
    """MAVLink ``q_ned_from_frd`` (wxyz, w >= 0) of ``C_body_from_geo`` (ENU / RFU)."""
    # R = C_ned_from_frd = (P C P)^T: R[i][j] = s_i s_j C[π(j)][π(i)]
    c = C.tolist()
    m00, m01, m02 = c[1][1], c[0][1], -c[2][1]
    m10, m11, m12 = c[1][0], c[0][0], -c[2][0]
    m20, m21, m22 = -c[1][2], -c[0][2], c[2][2]
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w = 0.25 * s
        x = (m21 - m12) / s
        y = (m02 - m20) / s
        z = (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        w = (m21 - m12) / s
        x = 0.25 * s
        y = (m01 + m10) / s
        z = (m02 + m20) / s
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        w = (m02 - m20) / s
        x = (m01 + m10) / s
        y = 0.25 * s
        z = (m12 + m21) / s
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        w = (m10 - m01) / s
        x = (m02 + m20) / s
        y = (m12 + m21) / s
        z = 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def los_enu(azimuth: float, pitch: float) -> np.ndarray:
    """Eq. 15: unit line of sight in ENU (azimuth clockwise from North, pitch up), rad."""
    cb = math.cos(pitch)
    return np.array([math.sin(azimuth) * cb, math.cos(azimuth) * cb, math.sin(pitch)])


def boresight_enu_of_q(q) -> np.ndarray:
    """Forward (x) axis of a camera ``q_ned_from_frd`` (wxyz), in ENU."""
    R = _r_of_q(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    n, e, d = R[0, 0], R[1, 0], R[2, 0]
    return np.array([e, n, -d])


def yaw_of_c_body_from_geo(C) -> float:
    """Heading (clockwise from North) of the body's forward axis, rad (zxy yaw)."""
    return math.atan2(C[1, 0], C[1, 1])
