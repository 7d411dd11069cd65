"""Compiled kernels (numba) for the aiming chain, eqs. 14-19.

One scalar kernel, :func:`aim_one`, does the arithmetic; the batch kernels loop
over it (serial and multi-threaded), so the real-time stepper and the batch
path compute the same numbers bit for bit; :func:`aim_pair` aims two attitudes along one
line of sight in one pass from the same inline pieces (:func:`los_trig`,
:func:`body_los_of`, :func:`turntable_of`), equal to two :func:`aim_batch` calls bit for
bit. Compiled code is cached on disk
(``cache=True``) so a CLI start does not recompile. The plain-Python twin of the
scalar kernels, for one answer without numba, is :mod:`steadyaim.geometry._scalar`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from steadyaim.conventions import WGS84_A, WGS84_E2
from steadyaim.geometry._scalar import SINGULAR_EPS


@njit(cache=True, inline="always")
def wrap_pi(a):
    """Compiled scalar twin of :func:`steadyaim.geometry.rotations.wrap_angle`: (-π, π]."""
    w = a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))  # [-π, π)
    if w == -math.pi:
        w = math.pi
    return w


@njit(cache=True, inline="always", error_model="numpy")
def los_trig(az0, el0, code):
    """The attitude-free trig of the line of sight (eq. 15): ``(cos el0, sin el0, cos az0,
    sin az0)``; the azimuth pair only for ``"paper"`` (``"zxy"`` turns by ``az0 - yaw``)."""
    ce0 = math.cos(el0)
    se0 = math.sin(el0)
    if code == 0:
        return ce0, se0, 0.0, 0.0
    return ce0, se0, math.cos(az0), math.sin(az0)


@njit(cache=True, inline="always", error_model="numpy")
def body_los_of(yaw, pitch, roll, az0, trig, code):
    """``I1 = L1 @ I0`` (eqs. 15-16) applied as three plane rotations, ``trig`` the
    :func:`los_trig` of the line of sight (shared by every attitude aimed along it).

    ``Lz(yaw) @ I0 = (cos el0 sin(az0 - yaw), cos el0 cos(az0 - yaw), sin el0)``,
    which needs one sin/cos pair fewer than building L1.
    """
    ce0, se0, ca0, sa0 = trig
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
    x = ce0 * sa0
    y = ce0 * ca0
    z = se0
    x, z = cg * x - sg * z, sg * x + cg * z
    y, z = cb * y + sb * z, -sb * y + cb * z
    ca = math.cos(yaw)
    sa = math.sin(yaw)
    x, y = ca * x - sa * y, sa * x + ca * y
    return x, y, z


@njit(cache=True, inline="always", error_model="numpy")
def body_los(yaw, pitch, roll, az0, el0, code):
    """``I1 = L1 @ I0`` (eqs. 15-16) of one attitude: :func:`body_los_of` of the line of
    sight's :func:`los_trig`."""
    return body_los_of(yaw, pitch, roll, az0, los_trig(az0, el0, code), code)


@njit(cache=True, inline="always", error_model="numpy")
def angles_of(x, y, z):
    """Eq. 19 with the quadrant fixed: ``atan2(x, y)``, ``asin(z)``; azimuth in (-π, π]."""
    h = math.sqrt(x * x + y * y)  # |I2| = 1: no overflow, and cheaper than hypot
    el = math.atan2(z, h)  # = asin(z) for a unit vector, and accurate near ±90°
    if h < SINGULAR_EPS:
        return 0.0, el, True
    az = math.atan2(x, y)
    if az == -math.pi:
        az = math.pi
    return az, el, False


@njit(cache=True, inline="always", error_model="numpy")
def turntable_of(x1, y1, z1, L3):
    """``I2 = L3 @ I1`` (eq. 18) and its angles (eq. 19): (azimuth, pitch, singular)."""
    x2 = L3[0, 0] * x1 + L3[0, 1] * y1 + L3[0, 2] * z1
    y2 = L3[1, 0] * x1 + L3[1, 1] * y1 + L3[1, 2] * z1
    z2 = L3[2, 0] * x1 + L3[2, 1] * y1 + L3[2, 2] * z1
    return angles_of(x2, y2, z2)


@njit(cache=True, error_model="numpy")
def aim_one(yaw, pitch, roll, az0, el0, L3, code):
    """One sample of the aiming chain: turntable (azimuth, pitch, singular)."""
    x1, y1, z1 = body_los(yaw, pitch, roll, az0, el0, code)
    return turntable_of(x1, y1, z1, L3)


@njit(cache=True, error_model="numpy")
def aim_batch_serial(yaw, pitch, roll, az0, el0, L3, code, out_az, out_el, out_sing):
    """Loop :func:`aim_one` over 1-D inputs; ``L3`` is (N, 3, 3), possibly a stride-0 view."""
    bad = 0
    for i in range(yaw.shape[0]):
        y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
        out_az[i], out_el[i], out_sing[i] = aim_one(y, p, r, a, e, L3[i], code)
        if not math.isfinite(y + p + r + a + e):
            bad += 1
    return bad


@njit(cache=True, parallel=True, error_model="numpy")
def aim_batch_parallel(yaw, pitch, roll, az0, el0, L3, code, out_az, out_el, out_sing):
    """:func:`aim_batch_serial` on all cores."""
    bad = 0
    for i in prange(yaw.shape[0]):
        y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
        out_az[i], out_el[i], out_sing[i] = aim_one(y, p, r, a, e, L3[i], code)
        if not math.isfinite(y + p + r + a + e):
            bad += 1
    return bad


#: Batches at least this long run on all cores.
PARALLEL_MIN = 20_000


def aim_batch(yaw, pitch, roll, az0, el0, L3, code):
    """Run the batch kernel on 1-D float64 arrays; ``L3`` is (3, 3) or (N, 3, 3).

    Returns ``(azimuth, pitch, singular, n_bad)``; ``n_bad`` counts samples with a
    non-finite input (their outputs are meaningless), so callers need not scan
    the inputs a second time.
    """
    n = yaw.shape[0]
    out_az = np.empty(n)
    out_el = np.empty(n)
    out_sing = np.empty(n, dtype=np.bool_)
    if L3.ndim == 2:  # one mount for every sample: a stride-0 view, no copy
        L3 = np.broadcast_to(L3, (n, 3, 3))
    fn = aim_batch_parallel if n >= PARALLEL_MIN else aim_batch_serial
    n_bad = fn(yaw, pitch, roll, az0, el0, L3, code, out_az, out_el, out_sing)
    return out_az, out_el, out_sing, n_bad


# Two attitudes along one line of sight (replay: the raw and the filtered attitude): the
# same inline pieces as aim_one, the line of sight's trig, the row's mount and the pass
# over memory shared, so each result equals aim_one's bit for bit.


@njit(cache=True, inline="always", error_model="numpy")
def _aim_pair_row(i, yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az,
                  out_el, out_sing, out_az2, out_el2, out_sing2):
    """Row ``i`` of :func:`aim_pair_serial`; True if an input of the row is not finite."""
    a, e = az0[i], el0[i]
    y, p, r = yaw[i], pitch[i], roll[i]
    y2, p2, r2 = yaw2[i], pitch2[i], roll2[i]
    M = L3[i]
    trig = los_trig(a, e, code)
    x1, y1, z1 = body_los_of(y, p, r, a, trig, code)
    out_az[i], out_el[i], out_sing[i] = turntable_of(x1, y1, z1, M)
    x1, y1, z1 = body_los_of(y2, p2, r2, a, trig, code)
    out_az2[i], out_el2[i], out_sing2[i] = turntable_of(x1, y1, z1, M)
    return not math.isfinite(y + p + r + a + e + y2 + p2 + r2)


@njit(cache=True, error_model="numpy")
def aim_pair_serial(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az, out_el,
                    out_sing, out_az2, out_el2, out_sing2):
    """:func:`aim_batch_serial` of two attitudes along the same lines of sight in one pass;
    returns the number of rows with a non-finite input."""
    bad = 0
    for i in range(yaw.shape[0]):
        if _aim_pair_row(i, yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az,
                         out_el, out_sing, out_az2, out_el2, out_sing2):
            bad += 1
    return bad


@njit(cache=True, parallel=True, error_model="numpy")
def aim_pair_parallel(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az,
                      out_el, out_sing, out_az2, out_el2, out_sing2):
    """:func:`aim_pair_serial` on all cores."""
    bad = 0
    for i in prange(yaw.shape[0]):
        if _aim_pair_row(i, yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az,
                         out_el, out_sing, out_az2, out_el2, out_sing2):
            bad += 1
    return bad


def aim_pair(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code):
    """:func:`aim_batch` of two attitudes along the same lines of sight (1-D float64 arrays of
    one length, any stride): ``((azimuth, pitch, singular), (azimuth2, pitch2, singular2),
    n_bad)``, ``n_bad`` the rows with a non-finite input (of either attitude)."""
    n = yaw.shape[0]
    out = [np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n), np.empty(n),
           np.empty(n, dtype=np.bool_)]
    if L3.ndim == 2:  # one mount for every sample: a stride-0 view, no copy
        L3 = np.broadcast_to(L3, (n, 3, 3))
    fn = aim_pair_parallel if n >= PARALLEL_MIN else aim_pair_serial
    n_bad = fn(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, *out)
    return tuple(out[:3]), tuple(out[3:]), n_bad


@njit(cache=True, error_model="numpy")
def los_error_batch(az, el, L3, C_body_from_geo, los, out):  # pragma: no cover - compiled
    """:func:`steadyaim.geometry.aiming.los_error` into ``out``; ``los`` is (N, 3), or (1, 3)
    for one line of sight for every sample."""
    one = los.shape[0] == 1
    for i in range(az.shape[0]):
        ce = math.cos(el[i])
        t0, t1, t2 = math.sin(az[i]) * ce, math.cos(az[i]) * ce, math.sin(el[i])
        b0 = t0 * L3[0, 0] + t1 * L3[1, 0] + t2 * L3[2, 0]
        b1 = t0 * L3[0, 1] + t1 * L3[1, 1] + t2 * L3[2, 1]
        b2 = t0 * L3[0, 2] + t1 * L3[1, 2] + t2 * L3[2, 2]
        C = C_body_from_geo[i]
        g0 = b0 * C[0, 0] + b1 * C[1, 0] + b2 * C[2, 0]
        g1 = b0 * C[0, 1] + b1 * C[1, 1] + b2 * C[2, 1]
        g2 = b0 * C[0, 2] + b1 * C[1, 2] + b2 * C[2, 2]
        j = 0 if one else i
        l0, l1, l2 = los[j, 0], los[j, 1], los[j, 2]
        c0 = g1 * l2 - g2 * l1
        c1 = g2 * l0 - g0 * l2
        c2 = g0 * l1 - g1 * l0
        out[i] = math.atan2(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2), g0 * l0 + g1 * l1 + g2 * l2)


# The line-of-sight kernels of steadyaim.geometry.aiming.geodetic_los (WGS-84).


@njit(cache=True, inline="always")
def _los_one(lat, lon, h, x1, y1, z1):
    """ENU line of sight at the platform (rad, rad, m) to an ECEF point: (azimuth, pitch, range)."""
    sp, cp = math.sin(lat), math.cos(lat)
    slo, clo = math.sin(lon), math.cos(lon)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * sp * sp)
    dx = x1 - (n + h) * cp * clo
    dy = y1 - (n + h) * cp * slo
    dz = z1 - (n * (1.0 - WGS84_E2) + h) * sp
    e = -slo * dx + clo * dy
    t = clo * dx + slo * dy
    nn = -sp * t + cp * dz
    u = cp * t + sp * dz
    hz = math.sqrt(e * e + nn * nn)
    return math.atan2(e, nn), math.atan2(u, hz), math.sqrt(hz * hz + u * u)


@njit(cache=True)
def los_serial(lat, lon, h, x1, y1, z1, out_az, out_el, out_rng):
    for i in range(lat.shape[0]):
        out_az[i], out_el[i], out_rng[i] = _los_one(lat[i], lon[i], h[i], x1[i], y1[i], z1[i])


@njit(cache=True, parallel=True)
def los_parallel(lat, lon, h, x1, y1, z1, out_az, out_el, out_rng):
    for i in prange(lat.shape[0]):
        out_az[i], out_el[i], out_rng[i] = _los_one(lat[i], lon[i], h[i], x1[i], y1[i], z1[i])
