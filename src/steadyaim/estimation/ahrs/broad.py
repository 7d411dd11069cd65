"""The BROAD benchmark's scoring and its trial record (the trial files are read by
:func:`steadyaim.io.imu.load_broad`).

BROAD (Laidig, Caruso, Cereatti, Seel, "BROAD - A Benchmark for Robust Inertial
Orientation Estimation", Data 6(7):72, 2021, doi:10.3390/data6070072) scores the error
quaternion in the global frame, ``q_est ⊗ q_ref⁻¹``, as total ``2·acos|w|``, heading
``2·atan|z / w|`` and inclination ``2·acos √(w² + z²)``, RMS over the ``movement``
samples: exactly what ``calculateRMSE`` of dlaidig/broad's ``example_code/broad_utils.py``
computes (``tests/test_ahrs_broad.py`` checks the published results). A 9D estimate must
be absolute in ENU; ``heading_free=True`` (6D, not BROAD's protocol) first removes the
best constant heading offset. See docs/ahrs.md, "BROAD scoring".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steadyaim.geometry.rotations import quat_from_matrix, quat_multiply

__all__ = [
    "BroadTrial",
    "error_quaternion",
    "error_angles",
    "broad_rmse",
    "quat_from_acc_mag",
    "broad_start_quaternion",
]


@dataclass(frozen=True)
class BroadTrial:
    """One BROAD trial. Arrays are float64 with N rows; ``opt_quat`` is wxyz,
    q_enu_from_imu (NaN where the optical tracking dropped)."""

    name: str
    rate_hz: float
    gyr: np.ndarray  #: (N, 3) rad/s
    acc: np.ndarray  #: (N, 3) m/s²
    mag: np.ndarray  #: (N, 3) µT
    opt_quat: np.ndarray  #: (N, 4) wxyz, ENU from IMU
    movement: np.ndarray  #: (N,) bool: samples that are scored

    @property
    def n(self) -> int:
        return int(self.gyr.shape[0])


def error_quaternion(q_est, q_ref) -> np.ndarray:
    """q_est ⊗ q_ref⁻¹ (wxyz), both normalised first: the error in the global frame."""
    q_est = np.asarray(q_est, dtype=np.float64)
    q_ref = np.asarray(q_ref, dtype=np.float64)
    if q_est.shape[-1:] != (4,) or q_ref.shape[-1:] != (4,):
        raise ValueError(
            f"quaternions must have shape (..., 4); got {q_est.shape} and {q_ref.shape}"
        )
    q_est = q_est / np.linalg.norm(q_est, axis=-1, keepdims=True)
    q_ref = q_ref / np.linalg.norm(q_ref, axis=-1, keepdims=True)
    q_ref_inv = q_ref * np.array([1.0, -1.0, -1.0, -1.0])
    out = quat_multiply(q_est, q_ref_inv)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def error_angles(q_err) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(total, heading, inclination) error in radians of global-frame error quaternions."""
    q = np.asarray(q_err, dtype=np.float64)
    w, z = q[..., 0], q[..., 3]
    total = 2.0 * np.arccos(np.clip(np.abs(w), 0.0, 1.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        heading = 2.0 * np.arctan(np.abs(z / w))
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(w**2 + z**2), 0.0, 1.0))
    return total, heading, inclination


def _rms(x: np.ndarray) -> float:
    with np.errstate(invalid="ignore"):
        return float(np.sqrt(np.nanmean(x**2)))


def _remove_heading_offset(q_est: np.ndarray, q_ref: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Rotate q_est about the global z axis by the constant angle that best aligns it."""
    e = error_quaternion(q_est, q_ref)[mask]
    e = e[np.all(np.isfinite(e), axis=1)]
    if e.size == 0:
        return q_est
    # the heading of each error (2·atan2(z, w)) averaged on the circle
    ang = 2.0 * np.arctan2(e[:, 3] * np.sign(e[:, 0] + (e[:, 0] == 0)), np.abs(e[:, 0]))
    mean = np.arctan2(np.mean(np.sin(ang)), np.mean(np.cos(ang)))
    rot = np.array([np.cos(-mean / 2), 0.0, 0.0, np.sin(-mean / 2)])
    return quat_multiply(np.broadcast_to(rot, q_est.shape), q_est)


def broad_rmse(q_est, q_ref, movement, *, heading_free: bool = False) -> dict[str, float]:
    """Total, heading and inclination RMSE in degrees over the ``movement`` samples.

    Same result as BROAD's ``calculateRMSE(imu_quat, opt_quat, movement)``. Keys:
    ``total_rmse_deg``, ``heading_rmse_deg``, ``inclination_rmse_deg``.
    ``heading_free=True`` (for 6D estimates) first removes the best constant
    heading offset, as is usual for magnetometer-free estimates.
    """
    q_est = np.asarray(q_est, dtype=np.float64)
    q_ref = np.asarray(q_ref, dtype=np.float64)
    movement = np.asarray(movement)
    if movement.dtype != bool:
        raise ValueError(f"movement must be a boolean array; got dtype {movement.dtype}")
    if q_est.ndim != 2 or q_est.shape != q_ref.shape or movement.shape != q_est.shape[:1]:
        raise ValueError(
            "q_est and q_ref must have shape (N, 4) and movement (N,); got "
            f"{q_est.shape}, {q_ref.shape}, {movement.shape}"
        )
    norm = np.linalg.norm(q_ref[movement], axis=1)
    # a zero or non-unit reference is refused; a NaN one (no motion-capture fix) is skipped,
    # as BROAD's calculateRMSE does
    bad = np.isfinite(norm) & ~((norm > 0.5) & (norm < 2.0))
    if np.any(bad):
        i = int(np.flatnonzero(movement)[np.flatnonzero(bad)[0]])
        raise ValueError(f"q_ref sample {i} has norm {norm[bad][0]:g}, not a unit quaternion "
                         "(a zero quaternion is no orientation)")
    if heading_free:
        q_est = _remove_heading_offset(q_est, q_ref, movement)
    total, heading, incl = error_angles(error_quaternion(q_est, q_ref))
    return {
        "total_rmse_deg": float(np.rad2deg(_rms(total[movement]))),
        "heading_rmse_deg": float(np.rad2deg(_rms(heading[movement]))),
        "inclination_rmse_deg": float(np.rad2deg(_rms(incl[movement]))),
    }


def quat_from_acc_mag(acc, mag) -> np.ndarray:
    """wxyz quaternion q_enu_from_sensor from one accelerometer and magnetometer sample.

    z up along the specific force, y toward the horizontal part of the magnetic
    field (magnetic North), x = y × z (East). Shape (..., 3) each, result (..., 4).
    """
    acc = np.asarray(acc, dtype=np.float64)
    mag = np.asarray(mag, dtype=np.float64)
    z = acc / np.linalg.norm(acc, axis=-1, keepdims=True)
    e = np.cross(mag, z)  # East = North × Up, m has a North and an Up part
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    n = np.cross(z, e)
    # rows of C_sensor_from_enu... columns: sensor coordinates of E, N, U
    C_sensor_from_enu = np.stack([e, n, z], axis=-1)
    C_enu_from_sensor = np.swapaxes(C_sensor_from_enu, -1, -2)
    return quat_from_matrix(C_enu_from_sensor, order="wxyz", check=False)


def broad_start_quaternion(acc, mag) -> np.ndarray:
    """The initial orientation BROAD's example code gives its Madgwick and Mahony runs,
    as a wxyz q_enu_from_sensor to pass as ``q0`` (one (3,) sample each).

    BROAD's ``process_data.py`` starts both filters from ``quatFromAccMag(acc[0],
    mag[0])``: the quaternion of South-East-Up axes in sensor coordinates written into
    the filters' North-West-Up state, heading 180° − ψ for a level sensor at heading ψ;
    Mahony's integral term keeps that start for minutes, so reproducing BROAD's Mahony
    numbers needs it. See docs/ahrs.md, "BROAD scoring"; the closed form is tested in
    ``tests/test_ahrs_broad.py::test_broad_start_quaternion_closed_form``.
    """
    a = np.asarray(acc, dtype=np.float64)
    m = np.asarray(mag, dtype=np.float64)
    if a.shape != (3,) or m.shape != (3,):
        raise ValueError(f"acc and mag must have shape (3,); got {a.shape} and {m.shape}")
    x = np.cross(np.cross(a, -m), a)
    y = np.cross(a, x)
    M = np.stack([x / np.linalg.norm(x), y / np.linalg.norm(y), a / np.linalg.norm(a)],
                 axis=-1)
    w, qx, qy, qz = quat_from_matrix(M, order="wxyz")  # the filters' NWU-frame state
    h = np.sqrt(0.5)  # q_enu_from_nwu = +90° about z
    return np.array([h * (w - qz), h * (qx - qy), h * (qy + qx), h * (qz + w)])

