"""Compiled kernels (numba) for the aiming chain, eqs. 14-19.

One row function (``_aim_row``) does the arithmetic, :func:`aim_one` for one sample and
the batch kernels over rows (serial and multi-threaded), so the real-time stepper and the
batch path compute the same numbers bit for bit. Its sin/cos and atan2 are
:func:`sincos` and :func:`atan2` (fdlibm's polynomials, branch-free: the batch loop
vectorizes; within 2 ulp of libm); a row with an angle beyond :data:`TRIG_MAX` takes
libm's sin/cos; :func:`aim_pair` aims two attitudes along one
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


# sin/cos and atan2 for the aiming rows: fdlibm's polynomials (``__kernel_sin``,
# ``__kernel_cos``, ``atan``) behind a branch-free reduction, so that LLVM vectorizes a
# loop of rows (AVX2: four at a time); within 2 ulp of libm (tests/test_aiming.py). sin/cos
# take |x| <= TRIG_MAX (the Cody-Waite reduction by π/2 in three 33-bit parts is exact for
# those quadrants); a row with a larger (or non-finite) angle is done with libm's sin/cos.

#: Largest |angle| (rad) of the polynomial sin/cos; beyond, a row takes libm's.
TRIG_MAX = 1.0e5
_PIO2_1 = 1.57079632673412561417e00  # π/2 = _PIO2_1 + _PIO2_2 + _PIO2_3, 33 bits each
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_TWO_OVER_PI = 6.36619772367581382433e-01
_S1, _S2, _S3, _S4, _S5, _S6 = (
    -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
    2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C1, _C2, _C3, _C4, _C5, _C6 = (
    4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
    -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
_T0, _T1, _T2, _T3, _T4, _T5, _T6, _T7, _T8, _T9, _T10 = (
    3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
    -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
    6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
    -3.65315727442169155270e-02, 1.62858201153657823623e-02)
_PI4_HI, _PI4_LO = 7.85398163397448278999e-01, 3.06161699786838301793e-17
_PI2_HI, _PI2_LO = 1.57079632679489655800e00, 6.12323399573676603587e-17
_PI_HI, _PI_LO = 3.14159265358979311600e00, 1.22464679914735320717e-16
_TAN_PI_8 = 0.41421356237309503


@njit(cache=True, inline="always", error_model="numpy")
def sincos(x, exact):
    """``(sin x, cos x)``: libm's if ``exact``, else the polynomials (|x| <= TRIG_MAX)."""
    if exact:
        return math.sin(x), math.cos(x)
    q = math.floor(x * _TWO_OVER_PI + 0.5)  # the quadrant, as a float (no int: vectorizes)
    r = ((x - q * _PIO2_1) - q * _PIO2_2) - q * _PIO2_3  # in [-π/4, π/4]
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    if r == 0.0:
        s = r  # sin(-0) = -0
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    j = q - 4.0 * math.floor(q * 0.25)  # quadrant mod 4
    odd = (j == 1.0) | (j == 3.0)
    sn = c if odd else s
    cs = s if odd else c
    if j >= 2.0:
        sn = -sn
    if (j == 1.0) | (j == 2.0):
        cs = -cs
    return sn, cs


@njit(cache=True, inline="always", error_model="numpy")
def atan2(y, x):
    """``atan2(y, x)`` branch-free (within 2 ulp of libm; NaN in, NaN out; finite inputs)."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    mx = ay if swap else ax
    mn = ax if swap else ay
    t = mn / mx if mx != 0.0 else 0.0  # in [0, 1]
    hi = t > _TAN_PI_8
    u = (t - 1.0) / (t + 1.0) if hi else t  # |u| <= tan(π/8)
    z = u * u
    w = z * z
    s1 = z * (_T0 + w * (_T2 + w * (_T4 + w * (_T6 + w * (_T8 + w * _T10)))))
    s2 = w * (_T1 + w * (_T3 + w * (_T5 + w * (_T7 + w * _T9))))
    p = u * (s1 + s2)
    a = _PI4_HI - ((p - _PI4_LO) - u) if hi else u - p
    if swap:
        a = (_PI2_HI - a) + _PI2_LO
    if x < 0.0 or (ay == 0.0 and math.copysign(1.0, x) < 0.0):  # atan2(±0, -0) = ±π
        a = (_PI_HI - a) + _PI_LO
    return math.copysign(a, y)


@njit(cache=True, inline="always")
def exact_trig(yaw, pitch, roll, az0, el0):
    """True if a row's angles need libm's sin/cos: one beyond ±TRIG_MAX, or not finite."""
    return not ((abs(yaw) <= TRIG_MAX) & (abs(pitch) <= TRIG_MAX) & (abs(roll) <= TRIG_MAX)
                & (abs(az0) <= TRIG_MAX) & (abs(el0) <= TRIG_MAX))


@njit(cache=True, inline="always", error_model="numpy")
def los_trig(az0, el0, code, exact):
    """The attitude-free trig of the line of sight (eq. 15): ``(cos el0, sin el0, cos az0,
    sin az0)``; the azimuth pair only for ``"paper"`` (``"zxy"`` turns by ``az0 - yaw``)."""
    se0, ce0 = sincos(el0, exact)
    if code == 0:
        return ce0, se0, 0.0, 0.0
    sa0, ca0 = sincos(az0, exact)
    return ce0, se0, ca0, sa0


@njit(cache=True, inline="always", error_model="numpy")
def body_los_of(yaw, pitch, roll, az0, trig, code, exact):
    """``I1 = L1 @ I0`` (eqs. 15-16) applied as three plane rotations, ``trig`` the
    :func:`los_trig` of the line of sight (shared by every attitude aimed along it).

    ``Lz(yaw) @ I0 = (cos el0 sin(az0 - yaw), cos el0 cos(az0 - yaw), sin el0)``,
    which needs one sin/cos pair fewer than building L1.
    """
    ce0, se0, ca0, sa0 = trig
    sb, cb = sincos(pitch, exact)
    sg, cg = sincos(roll, exact)
    if code == 0:  # Ly(g) Lx(b) Lz(a) I0
        sd, cd = sincos(az0 - yaw, exact)
        x = ce0 * sd
        y = ce0 * cd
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
    sa, ca = sincos(yaw, exact)
    x, y = ca * x - sa * y, sa * x + ca * y
    return x, y, z


@njit(cache=True, inline="always", error_model="numpy")
def angles_of(x, y, z):
    """Eq. 19 with the quadrant fixed: ``atan2(x, y)``, ``asin(z)``; azimuth in (-π, π]."""
    h = math.sqrt(x * x + y * y)  # |I2| = 1: no overflow, and cheaper than hypot
    el = atan2(z, h)  # = asin(z) for a unit vector, and accurate near ±90°
    az = atan2(x, y)
    if az == -math.pi:
        az = math.pi
    sing = h < SINGULAR_EPS
    if sing:
        az = 0.0
    return az, el, sing


@njit(cache=True, inline="always", error_model="numpy")
def turntable_of(x1, y1, z1, L3):
    """``I2 = L3 @ I1`` (eq. 18) and its angles (eq. 19): (azimuth, pitch, singular);
    ``L3`` a (3, 3) array or three 3-tuples."""
    a, b, c = L3[0], L3[1], L3[2]
    x2 = a[0] * x1 + a[1] * y1 + a[2] * z1
    y2 = b[0] * x1 + b[1] * y1 + b[2] * z1
    z2 = c[0] * x1 + c[1] * y1 + c[2] * z1
    return angles_of(x2, y2, z2)


@njit(cache=True, inline="always", error_model="numpy")
def _aim_row(yaw, pitch, roll, az0, el0, L3, code, exact):
    x1, y1, z1 = body_los_of(yaw, pitch, roll, az0, los_trig(az0, el0, code, exact), code, exact)
    return turntable_of(x1, y1, z1, L3)


@njit(cache=True, error_model="numpy")
def aim_one(yaw, pitch, roll, az0, el0, L3, code):
    """One sample of the aiming chain: turntable (azimuth, pitch, singular)."""
    return _aim_row(yaw, pitch, roll, az0, el0, L3, code,
                    exact_trig(yaw, pitch, roll, az0, el0))


@njit(cache=True, inline="always")
def _mount(L3):
    """The one mount of a (1, 3, 3) ``L3`` as three 3-tuples (held in registers)."""
    m = L3[0]
    return ((m[0, 0], m[0, 1], m[0, 2]), (m[1, 0], m[1, 1], m[1, 2]),
            (m[2, 0], m[2, 1], m[2, 2]))


@njit(cache=True, error_model="numpy")
def _aim_rows(lo, hi, yaw, pitch, roll, az0, el0, L3, code, out_az, out_el, out_sing):
    """Rows ``lo:hi`` of :func:`aim_batch_serial`: ``(rows with a non-finite input, rows
    for libm's sin/cos)``; the first pass vectorizes (polynomial trig), the second redoes
    the rows of :func:`exact_trig`."""
    bad = 0
    exact = 0
    if L3.shape[0] == 1:
        M = _mount(L3)
        for i in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no wrap-around check
            y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
            out_az[i], out_el[i], out_sing[i] = _aim_row(y, p, r, a, e, M, code, False)
            bad += not math.isfinite(y + p + r + a + e)
            exact += exact_trig(y, p, r, a, e)
    else:
        for i in range(np.uint64(lo), np.uint64(hi)):
            y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
            out_az[i], out_el[i], out_sing[i] = _aim_row(y, p, r, a, e, L3[i], code, False)
            bad += not math.isfinite(y + p + r + a + e)
            exact += exact_trig(y, p, r, a, e)
    if exact:
        for i in range(lo, hi):
            y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
            if exact_trig(y, p, r, a, e):
                M = L3[0 if L3.shape[0] == 1 else i]
                out_az[i], out_el[i], out_sing[i] = _aim_row(y, p, r, a, e, M, code, True)
    return bad


#: Rows per task of the parallel kernels.
_CHUNK = 4096


@njit(cache=True, error_model="numpy")
def aim_batch_serial(yaw, pitch, roll, az0, el0, L3, code, out_az, out_el, out_sing):
    """:func:`aim_one` over 1-D inputs; ``L3`` is (1, 3, 3) (one mount) or (N, 3, 3).
    Returns the number of rows with a non-finite input."""
    return _aim_rows(0, yaw.shape[0], yaw, pitch, roll, az0, el0, L3, code, out_az, out_el,
                     out_sing)


@njit(cache=True, parallel=True, error_model="numpy")
def aim_batch_parallel(yaw, pitch, roll, az0, el0, L3, code, out_az, out_el, out_sing):
    """:func:`aim_batch_serial` on all cores (in chunks of rows)."""
    n = yaw.shape[0]
    bad = 0
    for c in prange((n + _CHUNK - 1) // _CHUNK):
        bad += _aim_rows(c * _CHUNK, min(n, (c + 1) * _CHUNK), yaw, pitch, roll, az0, el0, L3,
                         code, out_az, out_el, out_sing)
    return bad


#: Batches at least this long run on all cores.
PARALLEL_MIN = 20_000


def _mounts(L3, n):
    """``L3`` as the kernels take it: (1, 3, 3) for one mount, else (n, 3, 3) (and (1, 3, 3)
    for no rows: the kernels read the first mount)."""
    return L3[None] if L3.ndim == 2 else L3 if n else np.eye(3)[None]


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
    fn = aim_batch_parallel if n >= PARALLEL_MIN else aim_batch_serial
    n_bad = fn(yaw, pitch, roll, az0, el0, _mounts(L3, n), code, out_az, out_el, out_sing)
    return out_az, out_el, out_sing, n_bad


# Two attitudes along one line of sight (replay: the raw and the filtered attitude): the
# same inline pieces as aim_one, the line of sight's trig, the row's mount and the pass
# over memory shared, so each result equals aim_one's bit for bit.


@njit(cache=True, inline="always", error_model="numpy")
def _pair_row(y, p, r, y2, p2, r2, a, e, M, code, exact):
    trig = los_trig(a, e, code, exact)
    x1, y1, z1 = body_los_of(y, p, r, a, trig, code, exact)
    one = turntable_of(x1, y1, z1, M)
    x1, y1, z1 = body_los_of(y2, p2, r2, a, trig, code, exact)
    return one, turntable_of(x1, y1, z1, M)


@njit(cache=True, error_model="numpy")
def _pair_rows(lo, hi, yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az,
               out_el, out_sing, out_az2, out_el2, out_sing2):
    """Rows ``lo:hi`` of :func:`aim_pair_serial` (as :func:`_aim_rows`, an exact row one
    where either attitude needs libm's sin/cos)."""
    bad = 0
    exact = 0
    one = L3.shape[0] == 1
    if one:
        M = _mount(L3)
        for i in range(np.uint64(lo), np.uint64(hi)):  # as in _aim_rows
            y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
            y2, p2, r2 = yaw2[i], pitch2[i], roll2[i]
            (out_az[i], out_el[i], out_sing[i]), (out_az2[i], out_el2[i], out_sing2[i]) = (
                _pair_row(y, p, r, y2, p2, r2, a, e, M, code, False))
            bad += not math.isfinite(y + p + r + a + e + y2 + p2 + r2)
            exact += exact_trig(y, p, r, a, e) | exact_trig(y2, p2, r2, a, e)
    else:
        for i in range(np.uint64(lo), np.uint64(hi)):
            y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
            y2, p2, r2 = yaw2[i], pitch2[i], roll2[i]
            (out_az[i], out_el[i], out_sing[i]), (out_az2[i], out_el2[i], out_sing2[i]) = (
                _pair_row(y, p, r, y2, p2, r2, a, e, L3[i], code, False))
            bad += not math.isfinite(y + p + r + a + e + y2 + p2 + r2)
            exact += exact_trig(y, p, r, a, e) | exact_trig(y2, p2, r2, a, e)
    if exact:
        for i in range(lo, hi):
            y, p, r, a, e = yaw[i], pitch[i], roll[i], az0[i], el0[i]
            y2, p2, r2 = yaw2[i], pitch2[i], roll2[i]
            M3 = L3[0 if one else i]
            if exact_trig(y, p, r, a, e):
                out_az[i], out_el[i], out_sing[i] = _aim_row(y, p, r, a, e, M3, code, True)
            if exact_trig(y2, p2, r2, a, e):
                out_az2[i], out_el2[i], out_sing2[i] = _aim_row(y2, p2, r2, a, e, M3, code,
                                                                True)
    return bad


@njit(cache=True, error_model="numpy")
def aim_pair_serial(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az, out_el,
                    out_sing, out_az2, out_el2, out_sing2):
    """:func:`aim_batch_serial` of two attitudes along the same lines of sight in one pass;
    returns the number of rows with a non-finite input."""
    return _pair_rows(0, yaw.shape[0], yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3,
                      code, out_az, out_el, out_sing, out_az2, out_el2, out_sing2)


@njit(cache=True, parallel=True, error_model="numpy")
def aim_pair_parallel(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code, out_az,
                      out_el, out_sing, out_az2, out_el2, out_sing2):
    """:func:`aim_pair_serial` on all cores (in chunks of rows)."""
    n = yaw.shape[0]
    bad = 0
    for c in prange((n + _CHUNK - 1) // _CHUNK):
        bad += _pair_rows(c * _CHUNK, min(n, (c + 1) * _CHUNK), yaw, pitch, roll, yaw2, pitch2,
                          roll2, az0, el0, L3, code, out_az, out_el, out_sing, out_az2,
                          out_el2, out_sing2)
    return bad


def aim_pair(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, L3, code):
    """:func:`aim_batch` of two attitudes along the same lines of sight (1-D float64 arrays of
    one length, any stride): ``((azimuth, pitch, singular), (azimuth2, pitch2, singular2),
    n_bad)``, ``n_bad`` the rows with a non-finite input (of either attitude)."""
    n = yaw.shape[0]
    out = [np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n), np.empty(n),
           np.empty(n, dtype=np.bool_)]
    fn = aim_pair_parallel if n >= PARALLEL_MIN else aim_pair_serial
    n_bad = fn(yaw, pitch, roll, yaw2, pitch2, roll2, az0, el0, _mounts(L3, n), code, *out)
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
