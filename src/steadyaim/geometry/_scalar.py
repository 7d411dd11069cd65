"""The aiming chain (eqs. 15-19) for one sample in plain Python ``math``: no numba.

The scalar twin of :mod:`steadyaim.geometry._kernels` (``body_los``, ``angles_of``,
``aim_one``), the same operations in the same order, so a process that answers one
question (``steadyaim aim ...``) neither imports numba nor loads its compiled kernels
(about half a second of start-up). ``tests/test_aiming.py`` holds the twins equal
to 1e-12 rad on random inputs, pitch ±90° and yaw ±180° included, and both to scipy.
"""

from __future__ import annotations

import math

#: Below this hypot(x2, y2) the line of sight is at the turntable's zenith or
#: nadir and its azimuth is undefined (the compiled kernels use this one too).
SINGULAR_EPS = 1e-12


def body_los(yaw, pitch, roll, az0, el0, code):
    """``I1 = L1 @ I0`` (eqs. 15-16) as three plane rotations; ``code`` 0 (zxy) or 1 (paper)."""
    ce0 = math.cos(el0)
    se0 = math.sin(el0)
    cb = math.cos(pitch)
    sb = math.sin(pitch)
    cg = math.cos(roll)
    sg = math.sin(roll)
    if code == 0:  # Ly(g) Lx(b) Lz(a) I0
        d = az0 - yaw
        x = ce0 * math.sin(d)
        y = ce0 * math.cos(d)
        z = se0
        y, z = cb * y + sb * z, -sb * y + cb * z
        x, z = cg * x - sg * z, sg * x + cg * z
        return x, y, z
    # paper: Lz(a) Lx(b) Ly(g) I0
    ca0 = math.cos(az0)
    sa0 = math.sin(az0)
    x = ce0 * sa0
    y = ce0 * ca0
    z = se0
    x, z = cg * x - sg * z, sg * x + cg * z
    y, z = cb * y + sb * z, -sb * y + cb * z
    ca = math.cos(yaw)
    sa = math.sin(yaw)
    x, y = ca * x - sa * y, sa * x + ca * y
    return x, y, z


def angles_of(x, y, z):
    """Eq. 19 with the quadrant fixed: ``(azimuth, pitch, singular)``, azimuth in (-π, π]."""
    h = math.sqrt(x * x + y * y)
    el = math.atan2(z, h)
    if h < SINGULAR_EPS:
        return 0.0, el, True
    az = math.atan2(x, y)
    if az == -math.pi:
        az = math.pi
    return az, el, False


def aim_one(yaw, pitch, roll, az0, el0, L3, code):
    """One sample of the aiming chain: turntable ``(azimuth, pitch, singular)``, radians.

    ``L3`` is ``C_turntable_from_body`` as nested rows (``L3[i][j]``): a tuple of tuples
    is the fast form, a (3, 3) array works too.
    """
    x1, y1, z1 = body_los(yaw, pitch, roll, az0, el0, code)
    r0, r1, r2 = L3
    x2 = r0[0] * x1 + r0[1] * y1 + r0[2] * z1
    y2 = r1[0] * x1 + r1[1] * y1 + r1[2] * z1
    z2 = r2[0] * x1 + r2[1] * y1 + r2[2] * z1
    return angles_of(x2, y2, z2)
