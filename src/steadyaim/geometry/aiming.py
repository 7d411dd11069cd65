"""Aiming: target line of sight (eq. 15) to turntable azimuth and pitch (eqs. 16-19).

The chain is ``I2 = L3 @ L1 @ I0`` (eq. 18) followed by eq. 19 with the quadrant
fixed: ``azimuth = atan2(x2, y2)``, ``pitch = asin(z2)``. The paper prints
``arctan(x2 / y2)``, which is wrong by 180° whenever ``y2 < 0`` (the two rear
quadrants) and divides by zero at ``y2 = 0``.
"""

from __future__ import annotations

import math
import sys
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from steadyaim._validate import (
    MAX_DISTANCE_M,
    MIN_RANGE_M,
    InputError,
    as_float_array,
    as_vectors,
    check_abs_bound,
    check_pitch,
    check_rotation_matrix,
    reduce_degrees,
)
from steadyaim.conventions import WGS84_A, WGS84_E2, sequence_code
from steadyaim.geometry import _scalar
from steadyaim.geometry.rotations import mount_matrix

#: The compiled kernels' module; imported on first use (numba costs a process ~0.5 s).
_KERNELS = "steadyaim.geometry._kernels"


def _kernels():
    """:mod:`steadyaim.geometry._kernels`, imported on first use."""
    import steadyaim.geometry._kernels as k

    return k

__all__ = [
    "los_vector",
    "turntable_angles",
    "TurntableAngles",
    "aim",
    "aim_pair",
    "AimResult",
    "Aimer",
    "target_direction_geodetic",
    "geodetic_los",
    "SINGULAR_AZIMUTH",
    "los_error",
]

#: Azimuth returned by the batch functions where it is undefined (line of sight
#: at the turntable's zenith or nadir); those samples are flagged ``singular``.
SINGULAR_AZIMUTH = 0.0


def los_vector(azimuth, pitch, *, degrees: bool = False, check: bool = True) -> np.ndarray:
    r"""Eq. 15: unit line-of-sight vector ``I0`` in ENU.

    .. math:: I_0 = [\sin\alpha_0\cos\beta_0,\ \cos\alpha_0\cos\beta_0,\ \sin\beta_0]^T

    ``azimuth`` (clockwise from North) and ``pitch`` (up), broadcast, in radians or
    degrees with ``degrees``; the result has shape ``(..., 3)``. ``check=False``: no
    validation, and two Python floats take the scalar fast path (the live service's).

    Examples
    --------
    East is +x and straight up is +z in ENU:

    >>> import steadyaim as sa
    >>> sa.los_vector(90.0, 0.0, degrees=True).round(12) + 0.0
    array([1., 0., 0.])
    >>> sa.los_vector(0.0, 90.0, degrees=True).round(12) + 0.0
    array([0., 0., 1.])

    References
    ----------
    .. [1] IEEE Access paper (:mod:`steadyaim.geometry.rotations`), eq. 15.
    """
    if not check and isinstance(azimuth, float) and isinstance(pitch, float):
        a, b = (math.radians(azimuth), math.radians(pitch)) if degrees else (azimuth, pitch)
        cb = math.cos(b)
        return np.array([math.sin(a) * cb, math.cos(a) * cb, math.sin(b)])
    a = as_float_array("azimuth", azimuth) if check else np.asarray(azimuth, dtype=np.float64)
    b = as_float_array("pitch", pitch) if check else np.asarray(pitch, dtype=np.float64)
    if degrees:
        a, b = np.deg2rad(a), np.deg2rad(b)
    cb = np.cos(b)
    return np.stack(np.broadcast_arrays(np.sin(a) * cb, np.cos(a) * cb, np.sin(b)), axis=-1)


class TurntableAngles(NamedTuple):
    """Azimuth and pitch of a direction, plus where the azimuth is undefined."""

    azimuth: np.ndarray
    pitch: np.ndarray
    singular: np.ndarray


def turntable_angles(v, *, degrees: bool = False) -> TurntableAngles:
    """Eq. 19 with ``atan2``: azimuth (clockwise from +y) and pitch of vectors ``v``.

    ``v`` (..., 3) is a direction in the turntable frame (``I2``), any non-zero length.
    Returns ``azimuth`` in ``(-π, π]``, ``pitch`` in ``[-π/2, π/2]`` (degrees with
    ``degrees``) and ``singular`` where ``v`` is along ±z: there the azimuth is
    :data:`SINGULAR_AZIMUTH` (never NaN).

    Examples
    --------
    >>> import steadyaim as sa
    >>> ta = sa.turntable_angles([1.0, 1.0, 0.0], degrees=True)  # halfway between y and x
    >>> print(f"{ta.azimuth:.6f} {ta.pitch:.6f} {bool(ta.singular)}")
    45.000000 0.000000 False

    References
    ----------
    .. [1] IEEE Access paper (:mod:`steadyaim.geometry.rotations`), eqs. 18-19.
    """
    v = as_vectors("v", v)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    h = np.hypot(x, y)
    singular = h < _scalar.SINGULAR_EPS * np.maximum(np.linalg.norm(v, axis=-1), 1e-300)
    if np.any(np.linalg.norm(v, axis=-1) == 0):
        raise ValueError("v has a zero-length vector")
    az = np.where(singular, SINGULAR_AZIMUTH, np.arctan2(x, y))
    az = np.where(az == -np.pi, np.pi, az)
    el = np.arctan2(z, h)
    if degrees:
        az, el = np.rad2deg(az), np.rad2deg(el)
    return TurntableAngles(az, el, singular)


class AimResult(tuple):
    """``(azimuth, pitch)`` of :func:`aim`, with the ``singular`` flags as an attribute."""

    singular: np.ndarray | bool

    def __new__(cls, azimuth, pitch, singular):
        self = tuple.__new__(cls, (azimuth, pitch))
        self.singular = singular
        return self

    @property
    def azimuth(self):
        return self[0]

    @property
    def pitch(self):
        return self[1]


@lru_cache(maxsize=64)
def _cached_mount(mount: tuple, sequence: str, degrees: bool) -> np.ndarray:
    """C_turntable_from_body of a hashable angle tuple (raises ValueError for bad angles)."""
    L3 = np.ascontiguousarray(mount_matrix(mount, sequence=sequence, degrees=degrees))
    if L3.ndim != 2:
        raise ValueError(f"mount must be (yaw, pitch, roll); got {mount!r}")
    L3.setflags(write=False)
    return L3


def _resolve_mount(mount, sequence: str, degrees: bool, orthonormalize: bool) -> np.ndarray:
    """``C_turntable_from_body`` of any accepted ``mount`` form (see :func:`aim`)."""
    if type(mount) is tuple:  # the common case: hashable angles, cached matrix
        try:
            return _cached_mount(mount, sequence, degrees)
        except (TypeError, ValueError):
            pass  # unhashable, or not a valid mount: the general path says why
    arr = as_float_array("mount", mount)
    if arr.ndim >= 2 and arr.shape[-2:] == (3, 3):
        return np.ascontiguousarray(
            check_rotation_matrix("mount", arr, orthonormalize=orthonormalize)
        )
    return np.ascontiguousarray(mount_matrix(arr, sequence=sequence, degrees=degrees))


_SCALAR = frozenset((int, float, np.float64))
_D2R = math.pi / 180.0
_R2D = 180.0 / math.pi
#: Degree angles beyond this are reduced exactly (fmod) before the conversion to
#: radians; below it the conversion's rounding error is under 1e-10 rad.
_BIG_DEG = 1.0e6
_ARG_NAMES = ("yaw", "pitch", "roll", "target_azimuth", "target_pitch")


def _flat(a: np.ndarray, shape: tuple) -> np.ndarray:
    """``a`` broadcast to ``shape`` as a contiguous 1-D array (no copy when already so)."""
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a).reshape(-1)


def _step_args(args) -> tuple[float, float, float, float, float]:
    """The five :meth:`Aimer.step` arguments as floats; ``ValueError`` naming a bad one."""
    out = []
    for name, a in zip(_ARG_NAMES, args):
        try:
            out.append(float(a))
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number; got {a!r}") from None
    return out[0], out[1], out[2], out[3], out[4]


#: |pitch| limit by ``degrees``: ±90° or ±π/2 (with 1e-12 rad for rounding).
_PITCH_LIM = {False: math.pi / 2 + 1e-12, True: 90.0}


def _check_finite_scalars(args) -> None:
    for name, a in zip(_ARG_NAMES, args):
        if not math.isfinite(a):
            raise ValueError(f"{name} must be finite (no NaN or inf)")


def aim(
    yaw,
    pitch,
    roll,
    target_azimuth,
    target_pitch,
    *,
    mount=(0.0, 0.0, 0.0),
    sequence: str = "zxy",
    degrees: bool = False,
    orthonormalize: bool = False,
) -> AimResult:
    """Turntable azimuth and pitch that point at a target (eqs. 14-19).

    Computes ``I2 = L3 @ L1(yaw, pitch, roll) @ I0(target_azimuth, target_pitch)``
    and its angles with ``atan2``.

    Parameters
    ----------
    yaw, pitch, roll : array_like, broadcastable
        Body attitude from the INS (heading clockwise from North, nose up,
        right wing down).
    target_azimuth, target_pitch : array_like, broadcastable
        Target direction in ENU (azimuth clockwise from North, pitch up).
        ``pitch`` and ``target_pitch`` must lie within ±90° (±π/2), else
        ``ValueError``; with ``degrees=True`` huge yaw, roll and azimuth values
        are reduced exactly (``fmod`` on the degree value) before conversion, so
        ``yaw=1e20`` means what ``1e20 % 360`` does.
    mount : array_like, shape (3,), (..., 3) or (..., 3, 3)
        Installation error ``L3 = C_turntable_from_body``: (yaw, pitch, roll) of
        the turntable relative to the body in ``sequence``, or a matrix.
    sequence : {"zxy", "ned-zyx", "paper"}
        Euler sequence of the attitude and of angle-form ``mount``.
    degrees : bool
        Angles in (and out) in degrees.
    orthonormalize : bool
        Project a matrix ``mount`` onto SO(3) instead of rejecting it.

    Returns
    -------
    AimResult
        ``(azimuth, pitch)`` (arrays, or floats when every input is a scalar),
        azimuth in ``(-π, π]``. ``result.singular`` flags samples where the line
        of sight is along the turntable's z axis; their azimuth is
        :data:`SINGULAR_AZIMUTH`.

    Examples
    --------
    Level, heading North and no mount error: the turntable angles are the
    target's own azimuth and pitch (``I2 = I0``):

    >>> import steadyaim as sa
    >>> az, el = sa.aim(0.0, 0.0, 0.0, 30.0, 10.0, degrees=True)
    >>> print(f"{az:.6f} {el:.6f}")
    30.000000 10.000000

    Heading East, a target at azimuth 120° is 30° to the right of the nose:

    >>> az, el = sa.aim(90.0, 0.0, 0.0, 120.0, 10.0, degrees=True)
    >>> print(f"{az:.6f} {el:.6f}")
    30.000000 10.000000

    References
    ----------
    .. [1] IEEE Access paper (:mod:`steadyaim.geometry.rotations`), eqs. 14-19.
    """
    code = sequence_code(sequence)
    L3 = _resolve_mount(mount, sequence, degrees, orthonormalize)
    args = (yaw, pitch, roll, target_azimuth, target_pitch)
    if (
        L3.ndim == 2
        and type(yaw) in _SCALAR
        and type(pitch) in _SCALAR
        and type(roll) in _SCALAR
        and type(target_azimuth) in _SCALAR
        and type(target_pitch) in _SCALAR
    ):
        # one-sample fast path (no arrays); a sum of finite numbers is finite. Until the
        # compiled kernels are loaded (by anything) their plain-Python twin answers, so one
        # answer (`steadyaim aim`) needs no numba; once loaded, the kernel is faster
        # (they agree to 1e-12: tests/test_aiming.py)
        k = sys.modules.get(_KERNELS)
        if k is None:
            one, L3 = _scalar.aim_one, L3.tolist()
        else:
            one = k.aim_one
        if not math.isfinite(yaw + pitch + roll + target_azimuth + target_pitch):
            _check_finite_scalars(args)
        if abs(pitch) > _PITCH_LIM[degrees] or abs(target_pitch) > _PITCH_LIM[degrees]:
            check_pitch("pitch", pitch, degrees=degrees)
            check_pitch("target_pitch", target_pitch, degrees=degrees)
        if degrees:
            if abs(yaw) + abs(roll) + abs(target_azimuth) > _BIG_DEG:
                yaw, roll = reduce_degrees(float(yaw)), reduce_degrees(float(roll))
                target_azimuth = reduce_degrees(float(target_azimuth))
            az, el, sing = one(
                yaw * _D2R,
                pitch * _D2R,
                roll * _D2R,
                target_azimuth * _D2R,
                target_pitch * _D2R,
                L3,
                code,
            )
            return AimResult(az * _R2D, el * _R2D, sing)
        az, el, sing = one(yaw, pitch, roll, target_azimuth, target_pitch, L3, code)
        return AimResult(az, el, sing)

    arrs, flat, shape, L3 = _batch_inputs(_ARG_NAMES, args, L3, degrees)
    az, el, sing, n_bad = _kernels().aim_batch(*flat, L3, code)
    if n_bad:
        _name_non_finite(_ARG_NAMES, arrs)
    return _result(az, el, sing, shape, degrees)


def _batch_inputs(names, args, L3, degrees: bool, *, strided: bool = False):
    """The array path of :func:`aim` and :func:`aim_pair`: ``(arrays, flat, shape, L3)`` —
    the arguments as float64 arrays, checked (the pitches of :data:`_PITCHES` within ±90°),
    broadcast to one ``shape`` (with the mount's) and flat in radians for the kernels, the
    mount (3, 3) or (N, 3, 3). ``strided``: a 1-D argument of the shape is passed on as it
    is (the pair kernels take any stride), else made contiguous."""
    arrs = [as_float_array(n, a, finite=False) for n, a in zip(names, args)]
    mshape = L3.shape[:-2]
    try:
        shape = np.broadcast_shapes(*(a.shape for a in arrs), mshape)
    except ValueError:
        shapes = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrs))
        raise ValueError(f"shapes do not broadcast: {shapes}, mount {mshape}") from None
    for name, a in zip(names, arrs):
        if name in _PITCHES:
            check_pitch(name, a, degrees=degrees)
    flat = [a if strided and a.shape == shape and a.ndim == 1 else _flat(a, shape)
            for a in arrs]
    if degrees:
        for k, name in enumerate(names):  # yaw, roll, azimuth: huge degrees reduced exactly
            if name not in _PITCHES and flat[k].size and np.abs(flat[k]).max() > _BIG_DEG:
                flat[k] = reduce_degrees(flat[k])
        flat = [np.deg2rad(a) for a in flat]
    if L3.ndim > 2:
        L3 = np.ascontiguousarray(np.broadcast_to(L3, shape + (3, 3))).reshape(-1, 3, 3)
    return arrs, flat, shape, L3


def _name_non_finite(names, arrs) -> None:
    """The kernel counted non-finite inputs: ``ValueError`` naming the first argument with one."""
    for name, a in zip(names, arrs):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite (no NaN or inf)")


def _result(az, el, sing, shape, degrees: bool) -> AimResult:
    if degrees:
        az, el = np.rad2deg(az), np.rad2deg(el)
    return AimResult(az.reshape(shape), el.reshape(shape), sing.reshape(shape))


_PAIR_NAMES = ("yaw", "pitch", "roll", "yaw2", "pitch2", "roll2", "target_azimuth",
               "target_pitch")
#: The arguments that are pitches (within ±90°; not reduced as degrees).
_PITCHES = frozenset({"pitch", "pitch2", "target_pitch"})


def aim_pair(
    attitude,
    attitude2,
    target_azimuth,
    target_pitch,
    *,
    mount=(0.0, 0.0, 0.0),
    sequence: str = "zxy",
    degrees: bool = False,
    orthonormalize: bool = False,
) -> tuple[AimResult, AimResult]:
    """:func:`aim` of two attitudes along the same lines of sight, in one compiled pass.

    What the log replay needs for the raw and the filtered attitude: the line of sight's
    trig, the mount and the pass over memory are shared, each result equals
    ``aim(*attitude, target_azimuth, target_pitch, ...)`` bit for bit (the same inline
    kernel pieces, :func:`steadyaim.geometry._kernels.aim_pair`).

    Parameters
    ----------
    attitude, attitude2 : (yaw, pitch, roll), each array_like, broadcastable
        Two body attitudes (as :func:`aim`'s ``yaw, pitch, roll``; errors name the second
        one's ``yaw2``, ``pitch2``, ``roll2``). 1-D columns of any stride are not copied.
    target_azimuth, target_pitch, mount, sequence, degrees, orthonormalize
        As in :func:`aim`.

    Returns
    -------
    (AimResult, AimResult)
        The turntable angles of ``attitude`` and of ``attitude2``.

    Examples
    --------
    >>> import steadyaim as sa
    >>> from steadyaim.geometry.aiming import aim_pair
    >>> a, b = aim_pair(([0.0], [0.0], [0.0]), ([90.0], [0.0], [0.0]), [120.0], [10.0],
    ...                 degrees=True)
    >>> print(f"{a[0][0]:.6f} {b[0][0]:.6f}")
    120.000000 30.000000
    """
    code = sequence_code(sequence)
    L3 = _resolve_mount(mount, sequence, degrees, orthonormalize)
    args = (*_three("attitude", attitude), *_three("attitude2", attitude2), target_azimuth,
            target_pitch)
    arrs, flat, shape, L3 = _batch_inputs(_PAIR_NAMES, args, L3, degrees, strided=True)
    one, two, n_bad = _kernels().aim_pair(*flat, L3, code)
    if n_bad:
        _name_non_finite(_PAIR_NAMES, arrs)
    return _result(*one, shape, degrees), _result(*two, shape, degrees)


def _three(name, attitude) -> tuple:
    """``(yaw, pitch, roll)`` of an attitude argument; ``ValueError`` naming it otherwise."""
    try:
        y, p, r = attitude
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (yaw, pitch, roll); got {attitude!r}") from None
    return y, p, r


class Aimer:
    """Real-time, one-sample aiming stepper holding the mount and the last azimuth.

    It runs the same compiled kernel as :func:`aim`. Where the line of sight is
    at the turntable's zenith or nadir the previous azimuth is held instead of
    the batch functions' :data:`SINGULAR_AZIMUTH`. No I/O. ``mount`` and ``sequence`` as
    in :func:`aim`; ``degrees``: the units of ``mount`` and of every :meth:`step` argument
    and result.

    Examples
    --------
    One sample at a time gives what :func:`aim` gives for the batch:

    >>> import steadyaim as sa
    >>> az, el, singular = sa.Aimer(degrees=True).step(90.0, 0.0, 0.0, 120.0, 10.0)
    >>> print(f"{az:.6f} {el:.6f} {singular}")
    30.000000 10.000000 False
    """

    def __init__(self, mount=(0.0, 0.0, 0.0), *, sequence: str = "zxy", degrees: bool = False):
        self._code = sequence_code(sequence)
        L3 = _resolve_mount(mount, sequence, degrees, False)
        if L3.ndim != 2:
            raise ValueError("mount must be a single mount for a stepper")
        self.C_turntable_from_body = np.ascontiguousarray(L3)
        k = _kernels()
        self._aim_one, self._angles_of = k.aim_one, k.angles_of
        self.degrees = degrees
        self.sequence = sequence
        self.last_azimuth = 0.0

    def step(
        self, yaw: float, pitch: float, roll: float, target_azimuth: float, target_pitch: float
    ) -> tuple[float, float, bool]:
        """Return ``(azimuth, pitch, singular)`` for one sample.

        Arguments and results are radians (degrees with ``degrees=True``), with
        the meaning of :func:`aim`'s; ``azimuth`` in ``(-π, π]``, held at its
        last value where ``singular``. ``ValueError`` naming a non-numeric or
        non-finite argument.
        """
        try:
            args = (float(yaw), float(pitch), float(roll), float(target_azimuth),
                    float(target_pitch))
        except (TypeError, ValueError):
            args = _step_args((yaw, pitch, roll, target_azimuth, target_pitch))
        if not math.isfinite(args[0] + args[1] + args[2] + args[3] + args[4]):
            _check_finite_scalars(args)
        lim = _PITCH_LIM[self.degrees]
        if abs(args[1]) > lim or abs(args[4]) > lim:
            check_pitch("pitch", args[1], degrees=self.degrees)
            check_pitch("target_pitch", args[4], degrees=self.degrees)
        if self.degrees:
            if abs(args[0]) + abs(args[2]) + abs(args[3]) > _BIG_DEG:
                args = (reduce_degrees(args[0]), args[1], reduce_degrees(args[2]),
                        reduce_degrees(args[3]), args[4])
            args = (math.radians(args[0]), math.radians(args[1]), math.radians(args[2]),
                    math.radians(args[3]), math.radians(args[4]))
        az, el, sing = self._aim_one(*args, self.C_turntable_from_body, self._code)
        if sing:
            az = self.last_azimuth
        else:
            self.last_azimuth = az
        if self.degrees:
            return math.degrees(az), math.degrees(el), sing
        return az, el, sing

    def step_vector(self, C_body_from_geo: np.ndarray, I0: np.ndarray) -> tuple[float, float, bool]:
        """Like :meth:`step` for a body attitude ``C_body_from_geo`` (3, 3) (the paper's L1,
        not checked for orthonormality here) and a line of sight ``I0`` (3,) in ENU (eq. 15,
        any non-zero length); radians out."""
        v = self.C_turntable_from_body @ (np.asarray(C_body_from_geo) @ np.asarray(I0))
        if v.shape != (3,) or not math.isfinite(float(v[0]) + float(v[1]) + float(v[2])):
            as_float_array("C_body_from_geo", C_body_from_geo)
            as_vectors("I0", I0)
            raise ValueError(f"C_body_from_geo must be (3, 3) and I0 (3,); got "
                             f"{np.shape(C_body_from_geo)} and {np.shape(I0)}")
        az, el, sing = self._angles_of(float(v[0]), float(v[1]), float(v[2]))
        if sing:
            az = self.last_azimuth
        else:
            self.last_azimuth = az
        return az, el, sing

    def reset(self, last_azimuth: float = 0.0) -> None:
        """Set the held azimuth: radians, or degrees with ``degrees=True`` like :meth:`step`.

        (The attribute :attr:`last_azimuth` itself is always radians.)
        """
        a = float(as_float_array("last_azimuth", last_azimuth))
        self.last_azimuth = math.radians(a) if self.degrees else a


class TargetDirection(NamedTuple):
    """Result of :func:`target_direction_geodetic`: angles (rad or deg), range (m), ENU LOS (m)."""

    azimuth: np.ndarray
    pitch: np.ndarray
    range: np.ndarray
    los_enu: np.ndarray




def _ecef(lat, lon, h):
    """WGS-84 geodetic (rad, rad, m) -> ECEF (m), numpy."""
    sl, cl = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sl * sl)
    z = (n * (1.0 - WGS84_E2) + h) * sl
    return (n + h) * cl * np.cos(lon), (n + h) * cl * np.sin(lon), z


def geodetic_los(lat_deg, lon_deg, alt_m, target_lat_deg, target_lon_deg, target_alt_m):
    """Azimuth, pitch (rad) and range (m) from platform positions to targets (WGS-84, ENU).

    The same quantity as :func:`target_direction_geodetic` (pymap3d) in one compiled pass,
    about 10x faster on long logs; the tests check the two agree.

    Parameters
    ----------
    lat_deg, lon_deg, alt_m : array_like, shape (N,)
        Platform, degrees and metres (same altitude datum as the target).
    target_lat_deg, target_lon_deg, target_alt_m : array_like, broadcastable to (N,)

    Returns
    -------
    azimuth, pitch, range : ndarray, shape (N,)
        Azimuth clockwise from North in ``(-π, π]``, pitch above the local
        horizontal, slant range in metres.
    """
    plat = [np.asarray(a, dtype=np.float64) for a in (lat_deg, lon_deg, alt_m)]
    targ = [np.asarray(a, dtype=np.float64) for a in (target_lat_deg, target_lon_deg, target_alt_m)]
    shape = np.broadcast_shapes(*(a.shape for a in plat + targ))
    # the target's ECEF once per distinct target (a fixed target: once)
    tx, ty, tz = _ecef(np.deg2rad(targ[0]), np.deg2rad(targ[1]), targ[2])
    tgt = [np.ascontiguousarray(np.broadcast_to(a, shape)).reshape(-1) for a in (tx, ty, tz)]
    la, lo, h = (np.ascontiguousarray(np.broadcast_to(a, shape)).reshape(-1) for a in plat)
    la, lo = np.deg2rad(la), np.deg2rad(lo)
    n = la.shape[0]
    az, el, rng = np.empty(n), np.empty(n), np.empty(n)
    if n:
        from steadyaim.geometry import _kernels as k

        kernel = k.los_parallel if n >= k.PARALLEL_MIN else k.los_serial
        kernel(la, lo, h, *tgt, az, el, rng)
    return az.reshape(shape), el.reshape(shape), rng.reshape(shape)


def target_direction_geodetic(
    lat,
    lon,
    alt,
    target_lat,
    target_lon,
    target_alt,
    *,
    lever_arm_body=None,
    C_body_from_geo=None,
    degrees: bool = False,
) -> TargetDirection:
    """Line of sight from a platform to a target given by geodetic coordinates (WGS-84).

    Parameters
    ----------
    lat, lon : array_like
        Platform geodetic latitude and longitude (radians, or degrees with ``degrees``).
    alt : array_like
        Platform height in metres (ellipsoidal or MSL; use the same datum as ``target_alt``).
    target_lat, target_lon, target_alt : array_like
        Target, same units.
    lever_arm_body : array_like, shape (3,), optional
        Camera position relative to the platform reference point, in body
        coordinates (x right, y forward, z up), metres. Needs ``C_body_from_geo``.
    C_body_from_geo : array_like, shape (..., 3, 3), optional
        Body attitude, to rotate the lever arm into ENU.

    Returns
    -------
    TargetDirection
        ``azimuth`` (clockwise from North), ``pitch`` (up), ``range`` in metres and
        the ENU line of sight ``los_enu`` (metres), all broadcast.

    Examples
    --------
    On the equator, a point 0.001° further east at the same height is due East,
    ``a·Δλ`` = 111.319 m away (WGS-84 a = 6378137 m), and below the local
    horizontal by half the angle the range subtends at the Earth's centre
    (``r / 2a`` rad = 0.0005°):

    >>> import steadyaim as sa
    >>> d = sa.target_direction_geodetic(0.0, 0.0, 0.0, 0.0, 0.001, 0.0, degrees=True)
    >>> print(f"{d.azimuth:.6f} {d.pitch:.4f} {d.range:.3f}")
    90.000000 -0.0005 111.319

    References
    ----------
    .. [1] NIMA TR8350.2, "Department of Defense World Geodetic System 1984", 3rd ed., 2000.
    """
    import pymap3d

    la, lo, h, tla, tlo, th = (
        as_float_array(n, v)
        for n, v in zip(
            ("lat", "lon", "alt", "target_lat", "target_lon", "target_alt"),
            (lat, lon, alt, target_lat, target_lon, target_alt),
        )
    )
    for name, x in (("lat", la), ("target_lat", tla)):
        lim = 90.0 if degrees else np.pi / 2
        if np.any(np.abs(x) > lim):
            raise ValueError(f"{name} must be within ±90°")
    for name, x in (("lon", lo), ("target_lon", tlo)):  # -180..180 or 0..360 (issue 11)
        f = 1.0 if degrees else np.pi / 180.0
        if np.any(x < -180.0 * f) or np.any(x >= 360.0 * f):
            raise ValueError(f"{name} out of range: must be within -180..180° or 0..360°")
    for name, x in (("alt", h), ("target_alt", th)):  # ECEF squares stay far from overflow
        check_abs_bound(name, x, MAX_DISTANCE_M, "m")
    e, n, u = pymap3d.geodetic2enu(tla, tlo, th, la, lo, h, deg=degrees)
    los = np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(np.float64)
    if lever_arm_body is not None:
        if C_body_from_geo is None:
            raise ValueError("lever_arm_body needs C_body_from_geo to rotate it into ENU")
        arm = as_vectors("lever_arm_body", lever_arm_body)
        check_abs_bound("lever_arm_body", arm, MAX_DISTANCE_M, "m")
        C = check_rotation_matrix("C_body_from_geo", C_body_from_geo)
        arm_enu = np.einsum("...ji,...j->...i", C, arm)  # C^T @ arm
        los = los - arm_enu
    rng = np.linalg.norm(los, axis=-1)
    if np.any(rng < MIN_RANGE_M):  # closer, the direction is rounding noise of the inputs
        raise InputError(f"target coincides with the camera position (range "
                         f"{float(rng.min()):.3g} m < {MIN_RANGE_M:g} m: no direction)")
    az = np.arctan2(los[..., 0], los[..., 1])
    el = np.arctan2(los[..., 2], np.hypot(los[..., 0], los[..., 1]))
    if degrees:
        az, el = np.rad2deg(az), np.rad2deg(el)
    return TargetDirection(az, el, rng, los)


def los_error(azimuth, pitch, C_turntable_from_body, C_body_from_geo, los) -> np.ndarray:
    r"""Pointing error: the angle between the boresight of joint angles and a line of sight.

    The boresight :math:`b = C_{body\leftarrow geo}^T L_3^T I(\alpha, \beta)` against
    ``los`` as ``atan2(|b × los|, b · los)``, in one compiled pass
    (:func:`steadyaim.geometry._kernels.los_error_batch`).

    Parameters
    ----------
    azimuth, pitch : array_like, shape (N,)
        Joint angles, rad.
    C_turntable_from_body : array_like, shape (3, 3)
        The mount the turntable physically sits on (L3).
    C_body_from_geo : array_like, shape (N, 3, 3)
        Attitude per sample (L1).
    los : array_like, shape (3,) or (N, 3)
        Unit line of sight in ENU.

    Returns
    -------
    ndarray, shape (N,)
        rad, in [0, π].

    Examples
    --------
    A level body and a square mount: joint angles are geographic angles.

    >>> import numpy as np, steadyaim as sa
    >>> from steadyaim.geometry.aiming import los_error
    >>> C = np.broadcast_to(np.eye(3), (2, 3, 3))
    >>> los = sa.los_vector(30.0, 10.0, degrees=True)
    >>> np.degrees(los_error(np.radians([30.0, 31.0]), np.radians([10.0, 10.0]), np.eye(3), C,
    ...                      los)).round(4) + 0.0
    array([0.    , 0.9848])

    References
    ----------
    .. [1] IEEE Access paper (:mod:`steadyaim.geometry.rotations`), eqs. 15-19.
    """
    az = np.ascontiguousarray(azimuth, dtype=float)
    el = np.ascontiguousarray(pitch, dtype=float)
    if az.ndim != 1 or el.shape != az.shape:
        raise ValueError(f"azimuth and pitch must be (N,) arrays of one length; got "
                         f"{az.shape} and {el.shape}")
    n = az.shape[0]
    L3 = np.ascontiguousarray(C_turntable_from_body, dtype=float)
    C = np.ascontiguousarray(C_body_from_geo, dtype=float)
    if L3.shape != (3, 3) or C.shape != (n, 3, 3):
        raise ValueError(f"C_turntable_from_body must be (3, 3) and C_body_from_geo ({n}, 3, 3);"
                         f" got {L3.shape} and {C.shape}")
    lv = np.asarray(los, dtype=float)
    if lv.shape not in ((3,), (n, 3)):
        raise ValueError(f"los must be (3,) or ({n}, 3); got {lv.shape}")
    lv = np.ascontiguousarray(lv.reshape(-1, 3))  # (1, 3): one line of sight for all
    out = np.empty(n)
    _kernels().los_error_batch(az, el, L3, C, lv, out)
    return out
