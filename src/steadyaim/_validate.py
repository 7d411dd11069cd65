"""Input checks shared by the public API and the CLI: every error names the input.

Arrays and rotation matrices (``as_float_array``, ``check_rotation_matrix``), and
the input layer of issue 11 (docs/errors.md): regular bounded files (the check,
:func:`regular_file`; reading them is :mod:`steadyaim.io.files`), finite numbers in
range, exactly reduced angles, geodetic points.
"""

from __future__ import annotations

import math as _math
import os as _os
import stat as _stat
from pathlib import Path as _Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported by the checks that use it: the CLI's parsing needs none
    import numpy as np


def as_float_array(name: str, value, *, finite: bool = True) -> np.ndarray:
    """``value`` as float64; ``ValueError`` naming ``name`` if it is not numeric or finite."""
    import numpy as np

    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric; got {value!r}") from None
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def as_vectors(name: str, value, *, finite: bool = True) -> np.ndarray:
    """A float64 array of shape ``(..., 3)``."""

    arr = as_float_array(name, value, finite=finite)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3); got {arr.shape}")
    return arr


def check_rotation_matrix(
    name: str, value, *, orthonormalize: bool = False, atol: float = 1e-6
) -> np.ndarray:
    """A float64 array of shape ``(..., 3, 3)`` holding proper rotations.

    With ``orthonormalize=True`` each matrix is projected onto SO(3) by SVD (the
    nearest rotation in the Frobenius norm); a matrix with determinant <= 0 (a
    reflection, e.g. a frame of the other handedness, or a singular matrix) has
    no meaningful nearest rotation and still raises. Otherwise a matrix further
    than ``atol`` from orthonormal, or with determinant -1, raises ``ValueError``.
    """
    import numpy as np

    arr = as_float_array(name, value)
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3); got {arr.shape}")
    if orthonormalize:
        if np.any(np.linalg.det(arr) <= 0):
            raise ValueError(
                f"{name} has determinant <= 0 (a reflection or a singular matrix); "
                "orthonormalize only repairs a nearly orthonormal rotation"
            )
        return project_to_rotation(arr)
    err = np.abs(np.einsum("...ji,...jk->...ik", arr, arr) - np.eye(3)).max(initial=0.0)
    if err > atol:
        raise ValueError(
            f"{name} is not a rotation matrix (|C^T C - I| = {err:.2e} > {atol:g}); "
            "pass orthonormalize=True to project it onto SO(3)"
        )
    if np.any(np.linalg.det(arr) < 0):
        raise ValueError(f"{name} has determinant -1 (a reflection, not a rotation)")
    return arr


def check_fields(obj, positive=(), nonnegative=()) -> None:
    """ValueError naming the first attribute of ``obj`` in ``positive`` that is not finite
    and > 0, or in ``nonnegative`` not finite and >= 0 (a parameter dataclass's checks)."""
    for names, op in ((positive, ">"), (nonnegative, ">=")):
        for name in names:
            v = getattr(obj, name)
            if not (_math.isfinite(v) and (v > 0 if op == ">" else v >= 0)):
                raise ValueError(f"{name} must be finite and {op} 0; got {v}")


def project_to_rotation(C: np.ndarray) -> np.ndarray:
    """Nearest proper rotation (Frobenius norm) to each ``(..., 3, 3)`` matrix, by SVD."""
    import numpy as np

    U, _, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(C.shape[:-2] + (3,))
    D[..., 2] = d
    return (U * D[..., None, :]) @ Vt


# --------------------------------------------------------------------------- the input layer
#
# The rules for what enters steadyaim from outside, written once: every library
# reader (calibration CSV, mount and scenario TOML, the filter's CSV) and every
# CLI command goes through these. Each error is an :class:`InputError` (a
# ``ValueError``) whose message names the input; the CLI prints it as one line
# and exits with code 2 (docs/errors.md).

#: Largest text input (CSV) read into memory, bytes; a larger file is refused before
#: reading. For scale: tests/data/dji holds 1585 rows of 237 columns in 1843223 bytes
#: (`wc -c`), 1.16 kB a row, so an hour at 10 Hz (36000 rows) is about 42 MB.
MAX_TEXT_BYTES = 256 * 2**20
#: Largest configuration file (scenario, mount TOML), bytes.
MAX_CONFIG_BYTES = 2**20


class InputError(ValueError):
    """Bad input from outside (a file, a table, a number): the message names the input."""


def regular_file(path, what: str = "input file", *, max_bytes: int | None = None) -> _Path:
    """``path`` as a :class:`~pathlib.Path` after checking it is a readable regular file.

    Directories, devices (``/dev/zero``), FIFOs and sockets are refused before
    anything is read (reading them never ends or is meaningless), and so is a file
    larger than ``max_bytes``. :class:`InputError` names ``what`` and the path.
    """
    if isinstance(path, bytes):
        path = _os.fsdecode(path)
    if not isinstance(path, (str, _os.PathLike)):
        raise InputError(f"{what} must be a file path; got {type(path).__name__}")
    if str(path).strip() == "":
        raise InputError(f"{what}: empty path")
    p = _Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f"{what} not found (no such file): {p}") from None
    except PermissionError:
        raise InputError(f"{what} {p}: permission denied") from None
    except (OSError, ValueError) as e:  # ENAMETOOLONG, ELOOP, NUL in the path, ...
        raise InputError(f"{what} {p}: cannot be read ({getattr(e, 'strerror', None) or e})"
                         ) from None
    if _stat.S_ISDIR(st.st_mode):
        raise InputError(f"{what} {p} is a directory, not a file")
    if not _stat.S_ISREG(st.st_mode):
        kind = ("a FIFO" if _stat.S_ISFIFO(st.st_mode) else "a socket" if _stat.S_ISSOCK(
            st.st_mode) else "a device" if (_stat.S_ISCHR(st.st_mode) or _stat.S_ISBLK(
                st.st_mode)) else "not a regular file")
        raise InputError(f"{what} {p} is {kind}, not a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputError(f"{what} {p} is {st.st_size} bytes; the limit for this input is "
                         f"{max_bytes} bytes")
    return p


def finite_number(value, name: str, *, lo: float | None = None, hi: float | None = None,
                  lo_open: bool = False, hi_open: bool = False) -> float:
    """``value`` as a finite float within ``[lo, hi]`` (open ends by flag); else InputError."""
    if isinstance(value, bool):
        raise InputError(f"{name} must be a number; got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number; got {value!r}") from None
    if not _math.isfinite(v):
        raise InputError(f"{name} must be finite; got {value!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise InputError(f"{name} must be {'>' if lo_open else '>='} {lo:g}; got {v:g}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise InputError(f"{name} must be {'<' if hi_open else '<='} {hi:g}; got {v:g}")
    return v


def reduce_degrees(value):
    """Angle(s) in degrees reduced EXACTLY into ``(-180, 180]``.

    ``fmod`` is exact for every finite float (so ``1e20`` gives ``-80`` exactly,
    where ``radians(1e20)`` would have lost the angle entirely), and a shift by 360
    of a value in ``[180, 360)`` is exact too (Sterbenz). NaN and inf pass through.
    Scalars in, float out; arrays in, array out.
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        v = _math.fmod(float(value), 360.0) if _math.isfinite(value) else float(value)
        if v > 180.0:
            v -= 360.0
        elif v <= -180.0:
            v += 360.0
        return v
    import numpy as np

    a = np.fmod(np.asarray(value, dtype=np.float64), 360.0)
    a = np.where(a > 180.0, a - 360.0, a)
    return np.where(a <= -180.0, a + 360.0, a)


def pitch_degrees(value, name: str) -> float:
    """A pitch (attitude pitch or target pitch), degrees, finite and within ±90°."""
    v = finite_number(value, name)
    if abs(v) > 90.0:
        raise InputError(f"{name} must be within ±90°; got {v:g}")
    return v


def check_pitch(name: str, value, *, degrees: bool) -> None:
    """ValueError naming ``name`` if a finite element of ``value`` lies beyond ±90° (±π/2).

    Radians are compared with a margin of 1e-12 rad (``deg2rad(90)`` rounds up).
    """
    import numpy as np

    lim = 90.0 if degrees else _math.pi / 2 + 1e-12
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        bad = abs(float(a)) > lim
    else:
        bad = bool(np.any(np.abs(a) > lim))  # NaN compares False: the caller's finiteness check
    if bad:
        got = float(a) if a.ndim == 0 else float(np.max(np.abs(a)))
        lim_txt = "±90°" if degrees else "±π/2 rad"
        raise InputError(f"{name} must be within {lim_txt}; got {got:g}")


def geodetic_point(lat, lon, alt, name: str = "position") -> tuple[float, float, float]:
    """``(lat_deg, lon_deg, alt_m)`` checked: latitude within ±90°, longitude within
    ``[-180, 360)`` (both the ±180 and the 0..360 convention), altitude within
    ±:data:`MAX_DISTANCE_M`."""
    la = finite_number(lat, f"{name} latitude")
    lo = finite_number(lon, f"{name} longitude")
    al = finite_number(alt, f"{name} altitude")
    if abs(al) > MAX_DISTANCE_M:
        raise InputError(f"{name} altitude out of range: {al:g} m (must be within "
                         f"±{MAX_DISTANCE_M:g} m)")
    if abs(la) > 90.0:
        raise InputError(f"{name} latitude out of range: {la:g} (must be within ±90°)")
    if not -180.0 <= lo < 360.0:
        raise InputError(f"{name} longitude out of range: {lo:g} (must be within -180..180 or "
                         "0..360°)")
    return la, lo, al


def check_geodetic_arrays(name: str, lat, lon, alt, *, degrees: bool = True,
                          finite: bool = True) -> None:
    """InputError if latitude/longitude (arrays) leave their ranges, or (``finite``) are NaN."""
    import numpy as np

    f = 1.0 if degrees else _math.pi / 180.0
    bounds: tuple[tuple[str, object, tuple[float, float] | None], ...] = (
        ("latitude", lat, (-90.0, 90.0)), ("longitude", lon, (-180.0, 360.0)),
        ("altitude", alt, None))
    for what, a, rng in bounds:
        arr = np.asarray(a, dtype=np.float64)
        if finite and not np.all(np.isfinite(arr)):
            raise InputError(f"{name} {what} must be finite (no NaN or inf)")
        if rng is not None:
            lo_, hi_ = rng
            fin = arr[np.isfinite(arr)]
            # longitude 360 itself is excluded from "0..360", but never worth an error in rad
            if np.any(fin < lo_ * f) or np.any(fin > hi_ * f):
                bad = fin[(fin < lo_ * f) | (fin > hi_ * f)][0]
                raise InputError(f"{name} {what} out of range: {bad:g}"
                                 f"{'' if degrees else ' rad'}")


def check_keys(table: dict, allowed, where: str) -> None:
    """InputError naming the first key of ``table`` not in ``allowed`` (a misspelling)."""
    extra = [k for k in table if k not in allowed]
    if extra:
        raise InputError(f"{where}: unknown key {extra[0]!r} (allowed: "
                         f"{', '.join(sorted(allowed))})")


# --------------------------------------------------------------------------- physical bounds
#
# What a number may be before the maths runs on it (issue 28, docs/errors.md "Value
# limits"): each bound is far outside anything real, and far inside what makes the
# maths overflow, so a value beyond it is a typo or hostile, never data.

#: Largest |altitude| and |offset| (lever arm, own-position error), m: 1e7 m is 1.6 Earth
#: radii (GNSS orbits are 2e7 m up); within it every ECEF coordinate stays below 2.4e7 m
#: and a squared distance below 1e15 m², far from overflow.
MAX_DISTANCE_M = 1.0e7
#: Shortest camera-to-target range, m, for a direction: double-precision ECEF holds a
#: point to 1e-9 m but a position given in degrees to 1e-7° (1.1 cm of latitude) does not;
#: below 1 cm the "direction" is rounding noise of the inputs.
MIN_RANGE_M = 0.01
#: Largest |time stamp|, s: 1e10 s is 317 years (Unix time is 1.7e9 s); the cv filter's
#: process noise grows as dt³, so a time span near 1e103 s overflows a float.
MAX_TIME_S = 1.0e10
#: Largest |angular rate| of a gyro sample, rad/s: 1e5 rad/s is 2900 times the largest
#: MEMS range (2000 °/s = 34.9 rad/s) and 25 times that range mis-scaled as deg/s (4000, which
#: the AHRS warns about); a rate times a step stays a meaningful angle.
MAX_GYRO_RAD_S = 1.0e5
#: Largest |specific force| component, m/s²: 1e4 m/s² is 1000 g (MEMS ranges end at 400 g).
MAX_ACC_M_S2 = 1.0e4
#: Largest |magnetometer| component in any unit a reader yields (µT, gauss, nT, counts):
#: the Earth's field is 5e4 nT; a norm of 1e9 still squares without overflow.
MAX_MAG = 1.0e9
#: Sample rates, Hz, of an IMU or attitude stream: 1 mHz to 1 MHz.
RATE_HZ_RANGE = (1.0e-3, 1.0e6)
#: Replay speed factor: 1/1000 to 10000 times real time (an hour's flight in 0.36 s; beyond,
#: the player only sleeps less than its own loop takes).
SPEED_RANGE = (1.0e-3, 1.0e4)
#: MAVLink system ids: 1..255 (0 is the broadcast address, never a sender's id).
SYSID_RANGE = (1, 255)


def bounded_vector(value, name: str, bound: float, unit: str = "m") -> tuple:
    """A 3-vector of finite floats, each within ±``bound``; InputError naming ``name``."""
    vals = tuple(finite_number(v, name) for v in value)
    for v in vals:
        if abs(v) > bound:
            raise InputError(f"{name} must be within ±{bound:g} {unit} per axis; got {v:g}")
    return vals


def check_range_m(name: str, value, *, allow_inf: bool = True) -> float:
    """A distance/range, m: > 0, finite unless ``allow_inf`` (inf: "very far")."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number of metres; got {value!r}") from None
    if v != v or v <= 0 or (v == _math.inf and not allow_inf):
        raise InputError(f"{name} must be > 0 m{' (inf allowed)' if allow_inf else ''}; "
                         f"got {value!r}")
    return v


def check_time_stamps(name: str, t) -> None:
    """InputError if a finite time stamp lies beyond ±:data:`MAX_TIME_S`."""
    import numpy as np

    a = np.asarray(t, dtype=np.float64)
    fin = a[np.isfinite(a)]
    if fin.size and float(np.abs(fin).max()) > MAX_TIME_S:
        bad = float(fin[np.abs(fin) > MAX_TIME_S][0])
        raise InputError(f"{name}: time stamp {bad:g} s is beyond ±{MAX_TIME_S:g} s "
                         "(317 years; is it in µs or ns?)")


def check_abs_bound(name: str, value, bound: float, unit: str) -> None:
    """InputError if a finite element of ``value`` exceeds ``bound`` in magnitude
    (NaN, a dropout, passes: the caller's finiteness rule)."""
    import numpy as np

    a = np.abs(np.asarray(value, dtype=np.float64))
    with np.errstate(invalid="ignore"):
        big = a > bound
    if np.any(big):
        raise InputError(f"{name} holds {float(a[big].flat[0]):g} {unit}; the limit is "
                         f"{bound:g} {unit}")


def check_covariance(name: str, value, shape: tuple | None = None) -> np.ndarray:
    """A covariance (..., n, n): finite, symmetric, positive semidefinite (to rounding)."""
    import numpy as np

    a = as_float_array(name, value)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2] or (shape is not None and a.shape[-2:] != shape):
        want = f"(..., {shape[0]}, {shape[1]})" if shape else "(..., n, n)"
        raise InputError(f"{name} must have shape {want}; got {a.shape}")
    scale = float(np.abs(a).max(initial=0.0))
    if np.abs(a - np.swapaxes(a, -1, -2)).max(initial=0.0) > 1e-9 * max(scale, 1e-300):
        raise InputError(f"{name} is not symmetric")
    if a.size and float(np.linalg.eigvalsh(a).min()) < -1e-9 * max(scale, 1e-300):
        raise InputError(f"{name} is not positive semidefinite (a variance below 0)")
    return a


def check_mount_angles(name: str, mount, *, degrees: bool):
    """Mount (yaw, pitch, roll) array (..., 3): finite, pitch within ±90° (the CLI's
    ``--mount`` rule); with ``degrees`` yaw and roll reduced exactly. Returns the array."""
    arr = as_float_array(name, mount)
    check_pitch(f"{name} pitch", arr[..., 1], degrees=degrees)
    if degrees:
        arr = arr.copy()
        arr[..., 0] = reduce_degrees(arr[..., 0])
        arr[..., 2] = reduce_degrees(arr[..., 2])
    return arr


def number_list(text, name: str, *, lo: float | None = None, hi: float | None = None,
                unit: str = "") -> list[float]:
    """``"a,b,c"`` as finite floats within ``[lo, hi]``; an empty list or item is an error."""
    parts = [p.strip() for p in str(text).split(",")]
    if not any(parts):
        what = f"comma-separated numbers, {unit}" if unit else "comma-separated numbers"
        raise InputError(f"{name}: empty list (give {what})")
    out = []
    for p in parts:
        if not p:
            raise InputError(f"{name}: empty item in {text!r}")
        out.append(finite_number(p, name, lo=lo, hi=hi))
    return out


def name_list(text, name: str) -> list[str]:
    """``"a,b"`` as names: none empty, none twice."""
    parts = [p.strip() for p in str(text).split(",")]
    if not any(parts):
        raise InputError(f"{name}: empty list of names")
    if "" in parts:
        raise InputError(f"{name}: empty name in {text!r}")
    dup = next((p for i, p in enumerate(parts) if p in parts[:i]), None)
    if dup is not None:
        raise InputError(f"{name}: {dup!r} given twice")
    return parts


def check_progress(progress):
    """``progress`` if it is a callable, None for None (or False, "no progress"): the
    protocol of :mod:`steadyaim.analysis._progress`, checked before any work.

    ``True`` (the former "draw a tqdm bar") is a TypeError saying what to pass
    instead: the analyses do not draw.
    """
    if progress is None or progress is False:
        return None
    if progress is True or not callable(progress):
        raise TypeError("progress must be None or a callable progress(done, total); the "
                        "analyses do not draw bars (the command line does, "
                        f"steadyaim.cli._common.counting_bar); got {progress!r}")
    return progress
