"""The rotation core: the paper's matrices (eqs. 1-4, 13-14) and every conversion.

All matrices are passive (``v_body = C_body_from_geo @ v_geo``); a quaternion
``q_a_from_b`` means the same as ``C_a_from_b`` (Hamilton product). Names follow one rule,
``<result kind>_from_<argument kind>`` with the frames in the argument names, and every
function validates its input and broadcasts, unless ``check=False`` (no validation; one
sample computed with scalar ``math``, the live service's fast path): docs/conventions.md,
"Names of the rotation functions". Compiled (numba) forms: :mod:`steadyaim.geometry._quat`.

References
----------
.. [1] "Development of Steady Aiming System Based on Kalman Filter and
   Coordinate Transformation", IEEE Access (the paper this package implements).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from steadyaim._validate import (
    as_float_array,
    as_vectors,
    check_mount_angles,
    check_rotation_matrix,
    reduce_degrees,
)
from steadyaim.conventions import check_quat_order, sequence_code

if TYPE_CHECKING:  # scipy's import costs ~0.3 s: the functions that use it import it
    from scipy.spatial.transform import Rotation

__all__ = [
    "angle_between",
    "attitude_from_matrix",
    "attitude_from_quat",
    "attitude_matrix",
    "euler_from_matrix",
    "Lx",
    "Ly",
    "Lz",
    "matrix_from_attitude",
    "matrix_from_quat",
    "matrix_from_rotation",
    "matrix_from_rotvec",
    "mount_matrix",
    "mounting_matrix",
    "quat_from_attitude",
    "quat_from_matrix",
    "quat_from_rotvec",
    "quat_multiply",
    "rotation_from_matrix",
    "rotvec_from_matrix",
    "rotvec_from_quat",
    "wrap_angle",
]

#: Rows of the elementary matrices of eqs. 2-4 from (cos, sin, one, zero).
_ELEMENTARY = {
    "z": lambda c, s, o, z: ((c, -s, z), (s, c, z), (z, z, o)),
    "x": lambda c, s, o, z: ((o, z, z), (z, c, s), (z, -s, c)),
    "y": lambda c, s, o, z: ((c, z, -s), (z, o, z), (s, z, c)),
}


def _elementary(axis: str, name: str, angle, degrees: bool, check: bool) -> np.ndarray:
    rows = _ELEMENTARY[axis]
    if not check and isinstance(angle, float):  # one sample: plain math, one allocation
        if degrees:  # reduced exactly first, like every degree input (reduce_degrees)
            a = math.radians(reduce_degrees(angle) if abs(angle) > 360.0 else angle)
        else:
            a = angle
        return np.array(rows(math.cos(a), math.sin(a), 1.0, 0.0))
    a = as_float_array(name, angle) if check else np.asarray(angle, dtype=np.float64)
    if degrees:
        a = np.deg2rad(reduce_degrees(a))
    c, s = np.cos(a), np.sin(a)
    m = rows(c, s, np.ones_like(a), np.zeros_like(a))
    return np.stack([np.stack(r, -1) for r in m], -2)


def Lz(alpha, *, degrees: bool = False, check: bool = True) -> np.ndarray:
    r"""Eq. 2: passive rotation by ``alpha`` about z (heading, clockwise from North).

    .. math:: L(\alpha) = \begin{bmatrix}\cos\alpha & -\sin\alpha & 0\\
              \sin\alpha & \cos\alpha & 0\\ 0 & 0 & 1\end{bmatrix}

    ``alpha`` (shape ``(...)``) is in radians, or degrees with ``degrees=True``;
    the result has shape ``(..., 3, 3)``. ``check=False``: no validation, and a
    Python float is computed with scalar math (the one-sample fast path).

    Examples
    --------
    Heading East (90°): North is on the body's left, along -x (x right, y forward):

    >>> import steadyaim as sa
    >>> (sa.Lz(90.0, degrees=True) @ [0.0, 1.0, 0.0]).round(12) + 0.0
    array([-1.,  0.,  0.])

    References
    ----------
    .. [1] IEEE Access paper (module docstring), eq. 2.
    """
    return _elementary("z", "alpha", alpha, degrees, check)


def Lx(beta, *, degrees: bool = False, check: bool = True) -> np.ndarray:
    r"""Eq. 3: passive rotation by ``beta`` about x (pitch, nose up positive).

    .. math:: L(\beta) = \begin{bmatrix}1 & 0 & 0\\ 0 & \cos\beta & \sin\beta\\
              0 & -\sin\beta & \cos\beta\end{bmatrix}

    Arguments and result as :func:`Lz`.

    Examples
    --------
    Nose straight up (pitch 90°): geographic Up lies along the body's forward axis y:

    >>> import steadyaim as sa
    >>> (sa.Lx(90.0, degrees=True) @ [0.0, 0.0, 1.0]).round(12) + 0.0
    array([0., 1., 0.])

    References
    ----------
    .. [1] IEEE Access paper, eq. 3.
    """
    return _elementary("x", "beta", beta, degrees, check)


def Ly(gamma, *, degrees: bool = False, check: bool = True) -> np.ndarray:
    r"""Eq. 4: passive rotation by ``gamma`` about y (roll, right wing down positive).

    .. math:: L(\gamma) = \begin{bmatrix}\cos\gamma & 0 & -\sin\gamma\\ 0 & 1 & 0\\
              \sin\gamma & 0 & \cos\gamma\end{bmatrix}

    Arguments and result as :func:`Lz`.

    Examples
    --------
    Right wing down by 90°: geographic Up lies along the body's left, -x:

    >>> import steadyaim as sa
    >>> (sa.Ly(90.0, degrees=True) @ [0.0, 0.0, 1.0]).round(12) + 0.0
    array([-1.,  0.,  0.])

    References
    ----------
    .. [1] IEEE Access paper, eq. 4.
    """
    return _elementary("y", "gamma", gamma, degrees, check)


def attitude_matrix(
    yaw, pitch, roll, *, sequence: str = "zxy", degrees: bool = False,
    check: bool = True
) -> np.ndarray:
    """Attitude matrix ``C_body_from_geo`` (the paper's L1) from yaw, pitch and roll.

    Parameters
    ----------
    yaw, pitch, roll : array_like, broadcastable
        Heading clockwise from North, pitch nose-up positive, roll right-wing-down
        positive.
    sequence : {"zxy", "ned-zyx", "paper"}
        ``"zxy"``: ``Ly(roll) @ Lx(pitch) @ Lz(yaw)`` — heading, then pitch, then
        roll; identical to the aerospace ZYX (NED/FRD) attitude for the same
        angles, so ``"ned-zyx"`` is an alias. ``"paper"``: eq. 14 as printed,
        ``Lz(yaw) @ Lx(pitch) @ Ly(roll)``.
    degrees : bool
        Angles in degrees instead of radians.
    check : bool
        ``False``: no validation; three floats take the scalar fast path.

    Returns
    -------
    C_body_from_geo : ndarray, shape (..., 3, 3)

    Examples
    --------
    The ``"zxy"`` sequence is eq. 1 with the first rotation on the right:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> C = sa.attitude_matrix(30.0, 10.0, -5.0, degrees=True)
    >>> bool(np.allclose(C, sa.Ly(-5.0, degrees=True) @ sa.Lx(10.0, degrees=True)
    ...                  @ sa.Lz(30.0, degrees=True)))
    True

    References
    ----------
    .. [1] IEEE Access paper (module docstring), eqs. 1 and 13-14.
    """
    code = sequence_code(sequence)
    A = _elementary("z", "yaw", yaw, degrees, check)  # errors name yaw, not Lz's alpha
    B = _elementary("x", "pitch", pitch, degrees, check)
    G = _elementary("y", "roll", roll, degrees, check)
    return G @ B @ A if code == 0 else A @ B @ G


def euler_from_matrix(
    C_body_from_geo, *, sequence: str = "zxy", degrees: bool = False, check: bool = True
):
    """Inverse of :func:`attitude_matrix`: (yaw, pitch, roll) of ``C_body_from_geo``.

    yaw and roll are in ``(-π, π]``, pitch in ``[-π/2, π/2]``. At pitch ±90° (gimbal
    lock) yaw and roll are not separable; the result is still a valid triple that
    rebuilds the matrix (everything in yaw, roll = 0). ``check=False``: no
    validation, and one ``(3, 3)`` matrix returns three Python floats computed with
    scalar math (the fast path); otherwise three arrays of shape ``(...)``.

    Examples
    --------
    >>> import steadyaim as sa
    >>> C = sa.attitude_matrix(30.0, 10.0, -5.0, degrees=True)
    >>> [round(float(a), 9) for a in sa.euler_from_matrix(C, degrees=True)]
    [30.0, 10.0, -5.0]
    """
    code = sequence_code(sequence)
    if check:
        C = check_rotation_matrix("C_body_from_geo", C_body_from_geo)
    else:
        C = C_body_from_geo
        if C.shape == (3, 3):
            return _euler_one(*C.tolist(), code, degrees)
    # zxy: row 1 = nose in geo = (cβ sα, cβ cα, sβ); column 2 = up in body = (-sγ cβ, sβ, cγ cβ)
    # paper: row 2 = (cβ sγ, -sβ, cβ cγ); column 1 = (-sα cβ, cα cβ, -sβ)
    if code == 0:
        sp, ys, yc, rs, rc = C[..., 1, 2], C[..., 1, 0], C[..., 1, 1], -C[..., 0, 2], C[..., 2, 2]
        ls, lc, cp = -C[..., 0, 1], C[..., 0, 0], np.hypot(ys, yc)
    else:
        sp, ys, yc, rs, rc = -C[..., 2, 1], -C[..., 0, 1], C[..., 1, 1], C[..., 2, 0], C[..., 2, 2]
        ls, lc, cp = C[..., 1, 0], C[..., 0, 0], np.hypot(rs, rc)
    pitch = np.arctan2(sp, cp)  # not arcsin(sp): that is off by up to 1.5e-8 rad at ±90°
    yaw, roll = np.arctan2(ys, yc), np.arctan2(rs, rc)
    lock = cp < 1e-9  # cos(pitch) = 0: only yaw ± roll is defined
    if np.any(lock):
        yaw = np.where(lock, np.arctan2(ls, lc), yaw)
        roll = np.where(lock, 0.0, roll)
    yaw, roll = wrap_angle(yaw), wrap_angle(roll)
    if degrees:
        return np.rad2deg(yaw), np.rad2deg(pitch), np.rad2deg(roll)
    return yaw, pitch, roll


def _euler_one(r0, r1, r2, code: int, degrees: bool) -> tuple[float, float, float]:
    """:func:`euler_from_matrix` of one matrix given as three row lists (the fast path)."""
    if code == 0:
        sp, ys, yc, rs, rc, ls, lc = r1[2], r1[0], r1[1], -r0[2], r2[2], -r0[1], r0[0]
        cp = math.hypot(ys, yc)
    else:
        sp, ys, yc, rs, rc, ls, lc = -r2[1], -r0[1], r1[1], r2[0], r2[2], r1[0], r0[0]
        cp = math.hypot(rs, rc)
    pitch = math.atan2(sp, cp)
    if cp < 1e-9:
        yaw, roll = math.atan2(ls, lc), 0.0
    else:
        yaw, roll = math.atan2(ys, yc), math.atan2(rs, rc)
    yaw = math.pi if yaw == -math.pi else yaw
    roll = math.pi if roll == -math.pi else roll
    if degrees:
        return math.degrees(yaw), math.degrees(pitch), math.degrees(roll)
    return yaw, pitch, roll


def wrap_angle(a, *, degrees: bool = False) -> np.ndarray:
    """Angles wrapped into (-π, π] (or (-180°, 180°] with ``degrees=True``)."""
    half = 180.0 if degrees else np.pi
    a = np.asarray(a, dtype=np.float64)
    w = a - 2 * half * np.floor((a + half) / (2 * half))
    return np.where(w == -half, half, w)


def mount_matrix(mount, *, sequence: str = "zxy", degrees: bool = False) -> np.ndarray:
    """The installation-error matrix ``C_turntable_from_body`` (the paper's L3).

    ``mount`` (..., 3) is (yaw, pitch, roll) of the turntable relative to the body in
    ``sequence`` (small misalignment angles; pitch within ±90°, as for ``--mount``, and
    degrees reduced exactly), or (..., 3, 3) a rotation matrix.

    Examples
    --------
    A pure yaw misalignment is the eq. 2 matrix of that angle:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> bool(np.allclose(sa.mount_matrix((0.01, 0.0, 0.0)), sa.Lz(0.01)))
    True

    References
    ----------
    .. [1] IEEE Access paper (module docstring), eq. 7 (``eta_2 = L3 eta_1``).
    """
    arr = as_float_array("mount", mount)
    if arr.ndim >= 2 and arr.shape[-2:] == (3, 3):
        return check_rotation_matrix("mount", arr)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"mount must be (yaw, pitch, roll) or a 3x3 matrix; got shape {arr.shape}")
    arr = check_mount_angles("mount", arr, degrees=degrees)
    return attitude_matrix(
        arr[..., 0], arr[..., 1], arr[..., 2], sequence=sequence, degrees=degrees
    )


def mounting_matrix(
    C_body_from_geo, C_turntable_from_geo, *, orthonormalize: bool = False
) -> np.ndarray:
    """Eq. 10: ``L3 = L2 @ L1^-1 = C_turntable_from_geo @ C_body_from_geo.T``.

    ``C_body_from_geo`` (..., 3, 3) is the paper's L1 (body attitude from the INS),
    ``C_turntable_from_geo`` (..., 3, 3) its L2 (turntable-base attitude measured
    independently); ``orthonormalize`` projects them onto SO(3) by SVD instead of
    rejecting non-rotations. Returns ``C_turntable_from_body`` (..., 3, 3).

    Examples
    --------
    A turntable turned 0.05 rad further in heading than the body:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> L1 = sa.attitude_matrix(0.3, 0.1, 0.2)
    >>> bool(np.allclose(sa.mounting_matrix(L1, sa.Lz(0.05) @ L1), sa.Lz(0.05)))
    True

    References
    ----------
    .. [1] IEEE Access paper (module docstring), eqs. 9-10.
    """
    L1 = check_rotation_matrix("C_body_from_geo", C_body_from_geo, orthonormalize=orthonormalize)
    L2 = check_rotation_matrix(
        "C_turntable_from_geo", C_turntable_from_geo, orthonormalize=orthonormalize
    )
    return L2 @ np.swapaxes(L1, -1, -2)


def _quat_array(name: str, q) -> np.ndarray:
    q = as_float_array(name, q)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ValueError(f"{name} must have shape (..., 4); got {q.shape}")
    if np.any(np.linalg.norm(q, axis=-1) < 1e-12):
        raise ValueError(f"{name} has a zero-norm quaternion")
    return q


def _wxyz(q: np.ndarray, order: str) -> np.ndarray:
    return q if order == "wxyz" else q[..., [3, 0, 1, 2]]


def _ordered(q_wxyz: np.ndarray, order: str) -> np.ndarray:
    return q_wxyz if order == "wxyz" else q_wxyz[..., [1, 2, 3, 0]]


def _quat_in(name: str, q, order: str, check: bool):
    """``(R(q) row by row, None)`` for one unchecked quaternion, else ``(None, q array)``."""
    if check:
        check_quat_order(order)
        return None, _quat_array(name, q)
    if type(q) is np.ndarray:
        if q.shape != (4,):
            return None, q
        q = q.tolist()
    elif len(q) != 4 or isinstance(q[0], (list, tuple, np.ndarray)):
        return None, np.asarray(q, dtype=np.float64)
    a, b, c, d = q  # one quaternion: the scalar path
    return (_r_of_q(a, b, c, d) if order == "wxyz" else _r_of_q(d, a, b, c)), None


def _r_of_q(w: float, x: float, y: float, z: float):
    """``R(q)`` row by row (9 floats) of one quaternion (wxyz, normalised here): the fast path.

    Even unchecked it raises ``ValueError`` for a zero or non-finite norm (it has to
    divide by it, and the live service relies on the error for a bad message).
    """
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 1e-9 or not math.isfinite(n):
        raise ValueError("quaternion has zero norm or is not finite")
    w, x, y, z = w / n, x / n, y / n, z / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def _q_of_r(m00, m01, m02, m10, m11, m12, m20, m21, m22) -> tuple[float, float, float, float]:
    """wxyz quaternion (w >= 0, unit) of one rotation matrix given row by row (Shepperd)."""
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


def quat_from_matrix(C_a_from_b, *, order: str, check: bool = True):
    """Quaternion ``q_a_from_b`` of a passive matrix ``C_a_from_b`` (same meaning).

    ``order`` is required: ``"wxyz"`` (scalar first) or ``"xyzw"`` (scalar last).
    The sign is chosen with a non-negative scalar part. ``check=False``: no
    validation, and one ``(3, 3)`` matrix takes the scalar fast path and returns a
    tuple of four floats (what a MAVLink message takes).

    Examples
    --------
    A 90° turn about z is ``(cos 45°, 0, 0, sin 45°)`` scalar first:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> sa.quat_from_matrix(sa.Lz(np.pi / 2), order="wxyz").round(12) + 0.0
    array([0.70710678, 0.        , 0.        , 0.70710678])
    >>> sa.quat_from_matrix(np.eye(3), order="xyzw") + 0.0
    array([0., 0., 0., 1.])
    """
    if check:
        check_quat_order(order)
        C = check_rotation_matrix("C_a_from_b", C_a_from_b)
    else:
        C = C_a_from_b
        if C.shape == (3, 3):
            (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = C.tolist()
            w, x, y, z = _q_of_r(m00, m01, m02, m10, m11, m12, m20, m21, m22)
            return (w, x, y, z) if order == "wxyz" else (x, y, z, w)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(C.reshape(-1, 3, 3)).as_quat()  # xyzw
    q = np.where(q[:, 3:4] < 0, -q, q).reshape(C.shape[:-2] + (4,))
    return q if order == "xyzw" else q[..., [3, 0, 1, 2]]


def matrix_from_quat(q_a_from_b, *, order: str, check: bool = True) -> np.ndarray:
    """Passive matrix ``C_a_from_b`` of a quaternion ``q_a_from_b`` (normalised first).

    ``check=False``: no validation; one quaternion (a sequence of 4 numbers) takes
    the scalar fast path.

    Examples
    --------
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> q = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # wxyz
    >>> bool(np.allclose(sa.matrix_from_quat(q, order="wxyz"), sa.Lz(np.pi / 2)))
    True
    """
    r, q = _quat_in("q_a_from_b", q_a_from_b, order, check)
    if r is not None:
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
        return np.array([[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]])
    from scipy.spatial.transform import Rotation

    xyzw = q if order == "xyzw" else q[..., [1, 2, 3, 0]]
    return Rotation.from_quat(xyzw.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


#: ``C_body_from_geo = P C_ned_from_frdᵀ P`` with ``P = C_ENU_FROM_NED = C_RFU_FROM_FRD``
#: (symmetric, its own inverse): ``C[i, j] = s_i s_j M[π(j), π(i)]``.
_PI = [1, 0, 2]
_SS = np.outer([1.0, 1.0, -1.0], [1.0, 1.0, -1.0])


def _ned_enu_flip(M: np.ndarray) -> np.ndarray:
    """``P Mᵀ P``: the involution between ``C_ned_from_frd`` and ``C_body_from_geo``."""
    return np.swapaxes(M[..., _PI, :][..., :, _PI], -1, -2) * _SS


def attitude_from_matrix(C_ned_from_frd, *, check: bool = True) -> np.ndarray:
    """``C_body_from_geo`` (ENU / RFU) of an autopilot's ``C_ned_from_frd`` (NED / FRD).

    ``C_ned_from_frd`` takes body FRD coordinates to NED ones (the matrix of the
    autopilot's attitude quaternion); the result is steadyaim's passive attitude
    (:mod:`steadyaim.conventions`), the same physical attitude.

    Examples
    --------
    Level, nose East: FRD forward = NED East, so in steadyaim the heading is 90°:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> from steadyaim.geometry.rotations import attitude_from_matrix
    >>> C_ned_from_frd = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    >>> bool(np.allclose(attitude_from_matrix(C_ned_from_frd), sa.Lz(np.pi / 2)))
    True
    """
    M = check_rotation_matrix("C_ned_from_frd", C_ned_from_frd) if check else C_ned_from_frd
    return _ned_enu_flip(M)


def matrix_from_attitude(C_body_from_geo, *, check: bool = True) -> np.ndarray:
    """Inverse of :func:`attitude_from_matrix`: ``C_ned_from_frd`` of ``C_body_from_geo``."""
    C = check_rotation_matrix("C_body_from_geo", C_body_from_geo) if check else C_body_from_geo
    return _ned_enu_flip(C)


def attitude_from_quat(q_ned_from_frd, *, order: str = "wxyz", check: bool = True) -> np.ndarray:
    """``C_body_from_geo`` (ENU / RFU) of an autopilot quaternion ``q_ned_from_frd``.

    PX4 ``vehicle_attitude.q``, ArduPilot ``XKQ`` and MAVLink
    ``ATTITUDE_QUATERNION`` / the gimbal messages are ``q_ned_from_frd`` in
    ``order="wxyz"``. ``check=False``: no validation; one quaternion takes the scalar
    fast path (one allocation; the live service runs it for every message).

    Examples
    --------
    FRD yawed 90° right of NED is a heading of 90° (East):

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> C = sa.attitude_from_quat([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    >>> round(float(sa.euler_from_matrix(C, degrees=True)[0]), 9)
    90.0
    """
    r, q = _quat_in("q_ned_from_frd", q_ned_from_frd, order, check)
    if r is not None:  # _ned_enu_flip written out: one allocation
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
        return np.array([[r11, r01, -r21], [r10, r00, -r20], [-r12, -r02, r22]])
    return _ned_enu_flip(matrix_from_quat(q, order=order, check=False))


def quat_from_attitude(C_body_from_geo, *, order: str = "wxyz", check: bool = True):
    """Inverse of :func:`attitude_from_quat`: ``q_ned_from_frd`` (w >= 0) of ``C_body_from_geo``.

    An array ``(..., 4)``; with ``check=False`` one matrix gives a tuple of four floats
    (the scalar fast path, as :func:`quat_from_matrix`).

    Examples
    --------
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> C_body_from_geo = sa.attitude_matrix(0.3, -0.2, 0.1)
    >>> q_ned_from_frd = sa.quat_from_attitude(C_body_from_geo)
    >>> bool(np.allclose(sa.attitude_from_quat(q_ned_from_frd), C_body_from_geo))
    True
    """
    if check:
        check_quat_order(order)
        C = check_rotation_matrix("C_body_from_geo", C_body_from_geo)
    else:
        C = C_body_from_geo
        if C.shape == (3, 3):  # _ned_enu_flip written out on the nested lists
            (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = C.tolist()
            w, x, y, z = _q_of_r(c11, c01, -c21, c10, c00, -c20, -c12, -c02, c22)
            return (w, x, y, z) if order == "wxyz" else (x, y, z, w)
    return quat_from_matrix(_ned_enu_flip(C), order=order, check=False)


def quat_multiply(p, q, *, order: str = "wxyz") -> np.ndarray:
    """Hamilton product ``p ⊗ q`` (broadcasting): ``q_a_from_c = q_a_from_b ⊗ q_b_from_c``.

    Examples
    --------
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> from steadyaim.geometry.rotations import quat_multiply
    >>> p = sa.quat_from_matrix(sa.Lz(0.3), order="wxyz")
    >>> q = sa.quat_from_matrix(sa.Lx(0.2), order="wxyz")
    >>> bool(np.allclose(sa.matrix_from_quat(quat_multiply(p, q), order="wxyz"),
    ...                  sa.Lz(0.3) @ sa.Lx(0.2)))
    True
    """
    check_quat_order(order)
    a = _wxyz(np.asarray(p, dtype=np.float64), order)
    b = _wxyz(np.asarray(q, dtype=np.float64), order)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    out = np.stack([aw * bw - ax * bx - ay * by - az * bz,
                    aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx,
                    aw * bz + ax * by - ay * bx + az * bw], axis=-1)
    return _ordered(out, order)


def quat_from_rotvec(rotvec, *, order: str = "wxyz") -> np.ndarray:
    """Unit quaternion ``exp(rotvec / 2)`` of rotation vectors (axis × angle, rad), (..., 3).

    ``matrix_from_quat(quat_from_rotvec(r))`` is :func:`matrix_from_rotvec` ``(r)``.
    """
    check_quat_order(order)
    r = np.asarray(rotvec, dtype=np.float64)
    a = np.linalg.norm(r, axis=-1)
    big = a > 1e-12
    k = np.where(big, np.sin(a / 2) / np.where(big, a, 1.0), 0.5)
    return _ordered(np.concatenate([np.cos(a / 2)[..., None], r * k[..., None]], axis=-1), order)


def rotvec_from_quat(q, *, order: str = "wxyz") -> np.ndarray:
    """Rotation vector (rad, angle in ``[0, π]``) of quaternions; inverse of
    :func:`quat_from_rotvec` (``q`` and ``-q`` give the same vector)."""
    check_quat_order(order)
    q = _wxyz(np.asarray(q, dtype=np.float64), order)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(s, q[..., 0])
    big = s > 1e-12
    k = np.where(big, ang / np.where(big, s, 1.0), 2.0)
    return v * k[..., None]


def matrix_from_rotvec(rotvec, *, check: bool = True) -> np.ndarray:
    """``exp([rotvec ×])`` of rotation vectors (..., 3): the matrix of :func:`quat_from_rotvec`.

    A frame turned by ``rotvec`` (in its own axes) has ``C_new_from_old`` equal to the
    transpose.

    Examples
    --------
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> from steadyaim.geometry.rotations import matrix_from_rotvec
    >>> bool(np.allclose(matrix_from_rotvec([0.0, 0.0, 0.3]), sa.Lz(0.3)))  # eq. 2 = active Rz
    True
    """
    from scipy.spatial.transform import Rotation

    r = as_vectors("rotvec", rotvec) if check else np.asarray(rotvec, dtype=np.float64)
    return Rotation.from_rotvec(r.reshape(-1, 3)).as_matrix().reshape(r.shape + (3,))


def rotvec_from_matrix(C_a_from_b, *, check: bool = True) -> np.ndarray:
    """Inverse of :func:`matrix_from_rotvec` (angle in ``[0, π]``)."""
    from scipy.spatial.transform import Rotation

    C = check_rotation_matrix("C_a_from_b", C_a_from_b) if check else np.asarray(C_a_from_b)
    return Rotation.from_matrix(C.reshape(-1, 3, 3)).as_rotvec().reshape(C.shape[:-1])


def rotation_from_matrix(C_a_from_b) -> Rotation:
    """scipy ``Rotation`` whose ``apply(v_b)`` gives ``v_a`` (shape ``(N,)`` or single)."""
    from scipy.spatial.transform import Rotation

    C = check_rotation_matrix("C_a_from_b", C_a_from_b)
    return Rotation.from_matrix(C)


def matrix_from_rotation(rotation: Rotation) -> np.ndarray:
    """``C_a_from_b`` of a scipy ``Rotation`` that maps ``b`` coordinates to ``a``."""
    from scipy.spatial.transform import Rotation

    if not isinstance(rotation, Rotation):
        raise ValueError(f"rotation must be a scipy Rotation; got {type(rotation).__name__}")
    return rotation.as_matrix()


def angle_between(u, v) -> np.ndarray:
    """Angle in radians between ``u`` and ``v``, shape ``(..., 3)`` (robust near 0 and π)."""
    u = as_vectors("u", u)
    v = as_vectors("v", v)
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    dot = np.einsum("...i,...i->...", u, v)
    return np.arctan2(cross, dot)
