r"""Pointing uncertainty: the 1σ error ellipse of the boresight from its error sources.

To first order every error is a small rotation of the believed body frame: an attitude
error δθ (``"zxy"``) is ``φ = B(θ) δθ`` (``B`` by central differences of the attitude
matrix), a mount-knowledge error μ the body rotation ``L3ᵀ μ``, an unknown latency δt the
attitude error ``θ̇ δt``, and a position error δp (ENU, m) turns the target direction by
``−(I − los losᵀ) δp / range``. Along the sky axes ``e_az`` (increasing azimuth, unit:
the cross-elevation axis) and ``e_el`` the 2-D error has covariance

.. math:: Σ = J Σ_φ Jᵀ + Σ_{pos},\quad J = [e_{az}\ e_{el}]ᵀ [los×] C^T ;

each axis is normal and the squared Mahalanobis distance χ² with 2 dof (radii
:data:`CHI2_2DOF_RADII`). See docs/simulation.md, "Pointing uncertainty".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from steadyaim._validate import (
    InputError,
    as_float_array,
    check_covariance,
    check_range_m,
    finite_number,
)
from steadyaim.geometry.aiming import los_vector
from steadyaim.geometry.rotations import attitude_matrix, mount_matrix

__all__ = ["PointingUncertainty", "pointing_covariance", "pointing_error_vector",
           "sky_axes", "body_rotation_jacobian", "mount_rotation_jacobian",
           "CHI2_2DOF_RADII", "NORMAL_COVERAGE"]

#: P(|N(0,1)| <= k) for k = 1, 2, 3.
NORMAL_COVERAGE = tuple(math.erf(k / math.sqrt(2.0)) for k in (1, 2, 3))
#: Mahalanobis radii of a 2-D normal holding the NORMAL_COVERAGE probabilities.
CHI2_2DOF_RADII = tuple(math.sqrt(-2.0 * math.log(1.0 - p)) for p in NORMAL_COVERAGE)


class PointingUncertainty(NamedTuple):
    """1σ pointing uncertainty per sample (rad); arrays of shape (N,) unless noted.

    Attributes
    ----------
    cov : ndarray, shape (N, 2, 2)
        Covariance of the (cross-elevation/azimuth, pitch) error, rad².
    sigma : ndarray
        ``√tr Σ``: the RMS of the pointing-error angle.
    sigma_az, sigma_el : ndarray
        Per-axis 1σ: along ``e_az`` (azimuth error × cos pitch) and along pitch.
    major, minor : ndarray
        Semi-axes of the 1σ ellipse.
    orientation : ndarray
        Angle of the major axis from the azimuth axis towards pitch, rad.
    """

    cov: np.ndarray
    sigma: np.ndarray
    sigma_az: np.ndarray
    sigma_el: np.ndarray
    major: np.ndarray
    minor: np.ndarray
    orientation: np.ndarray


def sky_axes(azimuth, pitch) -> np.ndarray:
    """(…, 3, 2): unit vectors ``e_az`` (increasing azimuth) and ``e_el`` (increasing pitch)
    at the geographic (ENU) direction (azimuth clockwise from North, pitch up), rad."""
    a, e = np.broadcast_arrays(np.asarray(azimuth, dtype=float), np.asarray(pitch, dtype=float))
    e_az = np.stack([np.cos(a), -np.sin(a), np.zeros_like(a)], axis=-1)
    e_el = np.stack([-np.sin(a) * np.sin(e), -np.cos(a) * np.sin(e), np.cos(e)], axis=-1)
    return np.stack([e_az, e_el], axis=-1)


def _vee(M):
    return np.stack([M[..., 2, 1], M[..., 0, 2], M[..., 1, 0]], axis=-1)


def _rotation_jacobian(matrix_of, x, eps: float) -> np.ndarray:
    """(…, 3, 3): columns φ_i with ``∂C/∂x_i = −[φ_i×] C``, ``C = matrix_of(x)``, by central
    differences."""
    C = matrix_of(x)
    cols = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        dC = (matrix_of(x + d) - matrix_of(x - d)) / (2 * eps)
        cols.append(_vee(-(dC @ np.swapaxes(C, -1, -2))))
    return np.stack(cols, axis=-1)


def body_rotation_jacobian(attitude, *, eps: float = 1e-6) -> np.ndarray:
    """(…, 3, 3) ``B``: body-axis rotation φ of a ``"zxy"`` Euler-angle error δθ, φ = B δθ
    (``C(θ + δθ) = exp(−[φ×]) C(θ)``), by central differences."""
    return _rotation_jacobian(lambda x: attitude_matrix(x[..., 0], x[..., 1], x[..., 2]),
                              np.asarray(attitude, dtype=float), eps)


def mount_rotation_jacobian(mount_angles, sequence: str = "zxy", *, eps: float = 1e-6):
    """(3, 3) ``M``: turntable-axis rotation μ of a mount-angle error δm, μ = M δm
    (``L3(m + δm) = exp(−[μ×]) L3(m)``), by central differences."""
    return _rotation_jacobian(lambda x: mount_matrix(x, sequence=sequence),
                              np.asarray(mount_angles, dtype=float), eps)


def _cross_matrix(v):
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], axis=-2)


def pointing_covariance(attitude, *, target, mount=(0.0, 0.0, 0.0), mount_sequence="zxy",
                        attitude_cov=None, body_cov=None, mount_cov=None, attitude_rates=None,
                        latency_std=0.0, position_cov=None, target_range=math.inf,
                        servo_std=0.0) -> PointingUncertainty:
    """1σ pointing uncertainty from the error sources (see the module docstring).

    Parameters
    ----------
    attitude : array_like, shape (N, 3) or (3,)
        Estimated (yaw, pitch, roll), rad, ``"zxy"``.
    target : (azimuth, pitch)
        The line of sight aimed at, rad (scalars or (N,) arrays).
    mount : array_like, shape (3,) or (3, 3)
        The mount L3 (angles in ``mount_sequence``, rad, or the matrix).
    attitude_cov : array_like, shape (N, 3, 3) or (3, 3), optional
        Covariance of the Euler-angle error, rad² (a filter's angle block plus
        coloured terms).
    body_cov : array_like, shape (3, 3), optional
        Covariance of an attitude error given as a body-axis rotation (an INS
        misalignment), rad².
    mount_cov : array_like, shape (3, 3), optional
        Covariance of the mount angles, rad² (``MOUNT.toml`` 1σ squared on the diagonal);
        needs ``mount`` as angles.
    attitude_rates : array_like, shape (N, 3), optional
        Euler-angle rates, rad/s, for the latency term.
    latency_std : float
        1σ of the latency the attitude is *not* compensated for, s.
    position_cov : array_like, shape (3, 3), optional
        Own-position error covariance, ENU, m².
    target_range : float
        Distance to the target, m.
    servo_std : float or (2,) array_like
        1σ of the servo's tracking error, rad (0 for an ideal servo): isotropic, or per
        sky axis (azimuth axis, pitch).

    Examples
    --------
    Level and aiming North at the horizon, a heading error moves the line of sight
    in azimuth only, by the same angle:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> u = sa.pointing_covariance([0.0, 0.0, 0.0], target=(0.0, 0.0),
    ...                            attitude_cov=np.diag([1e-6, 0.0, 0.0]))
    >>> print(f"{u.sigma_az[0]:.6f} {u.sigma_el[0]:.6f} {u.sigma[0]:.6f}")
    0.001000 0.000000 0.001000
    """
    a = np.atleast_2d(as_float_array("attitude", attitude))
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"attitude must have shape (N, 3) or (3,); got {np.shape(attitude)}")
    # every error source a variance, latency and servo a 1σ >= 0, the range > 0 (issue 28)
    attitude_cov, body_cov, mount_cov, position_cov = (
        None if v is None else check_covariance(name, v, (3, 3))
        for name, v in (("attitude_cov", attitude_cov), ("body_cov", body_cov),
                        ("mount_cov", mount_cov), ("position_cov", position_cov)))
    if attitude_rates is not None:
        attitude_rates = as_float_array("attitude_rates", attitude_rates, finite=False)
    latency_std = finite_number(latency_std, "latency_std", lo=0.0)
    ss = as_float_array("servo_std", servo_std)
    if np.any(ss < 0):
        raise InputError(f"servo_std must be >= 0 (a 1σ); got {servo_std!r}")
    target_range = check_range_m("target_range", target_range)
    n = a.shape[0]
    taz = np.broadcast_to(np.asarray(target[0], dtype=float), (n,))
    tel = np.broadcast_to(np.asarray(target[1], dtype=float), (n,))
    los = los_vector(taz, tel)
    E = sky_axes(taz, tel)  # (N, 3, 2)
    C = attitude_matrix(a[:, 0], a[:, 1], a[:, 2])  # body_from_geo
    J = np.swapaxes(E, -1, -2) @ _cross_matrix(los) @ np.swapaxes(C, -1, -2)  # (N, 2, 3)
    S_phi = np.zeros((n, 3, 3))
    # body rotation per attitude-angle error; only needed (and computed) for these terms
    B = (body_rotation_jacobian(a)
         if attitude_cov is not None or (attitude_rates is not None and latency_std)
         else np.zeros((0, 3, 3)))
    if attitude_cov is not None:
        P = np.broadcast_to(np.asarray(attitude_cov, dtype=float), (n, 3, 3))
        S_phi += B @ P @ np.swapaxes(B, -1, -2)
    if attitude_rates is not None and latency_std:
        r = np.broadcast_to(np.asarray(attitude_rates, dtype=float), (n, 3))
        br = np.einsum("nij,nj->ni", B, r)
        S_phi += latency_std**2 * br[:, :, None] * br[:, None, :]
    if body_cov is not None:
        S_phi += np.asarray(body_cov, dtype=float)
    m = np.asarray(mount, dtype=float)
    if mount_cov is not None:
        if m.shape != (3,):
            raise ValueError("mount_cov needs the mount as 3 angles")
        L3 = mount_matrix(m, sequence=mount_sequence)
        M = L3.T @ mount_rotation_jacobian(m, mount_sequence)  # body rotation per δm
        S_phi += M @ np.asarray(mount_cov, dtype=float) @ M.T
    cov = J @ S_phi @ np.swapaxes(J, -1, -2)
    if position_cov is not None and math.isfinite(target_range):
        G = np.swapaxes(E, -1, -2) / float(target_range)
        cov = cov + G @ np.asarray(position_cov, dtype=float) @ np.swapaxes(G, -1, -2)
    if np.any(ss):
        cov = cov + np.diag(np.broadcast_to(ss, (2,)) ** 2)
    return _summarise(cov)


def _summarise(cov) -> PointingUncertainty:
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    w, v = np.linalg.eigh(cov)
    w = np.maximum(w, 0.0)
    major = np.sqrt(w[..., 1])
    minor = np.sqrt(w[..., 0])
    orient = np.arctan2(v[..., 1, 1], v[..., 0, 1])
    orient = np.where(orient > math.pi / 2, orient - math.pi, orient)
    orient = np.where(orient <= -math.pi / 2, orient + math.pi, orient)
    return PointingUncertainty(cov, np.sqrt(w.sum(-1)), np.sqrt(np.maximum(cov[..., 0, 0], 0)),
                               np.sqrt(np.maximum(cov[..., 1, 1], 0)), major, minor, orient)


def pointing_error_vector(boresight_geo, target) -> np.ndarray:
    """(N, 2) error of boresight unit vectors (N, 3) against the target direction, rad,
    along (``e_az``, ``e_el``): the quantity :class:`PointingUncertainty` describes."""
    b = np.asarray(boresight_geo, dtype=float)
    taz, tel = target
    E = sky_axes(np.broadcast_to(np.asarray(taz, float), b.shape[:-1]),
                 np.broadcast_to(np.asarray(tel, float), b.shape[:-1]))
    los = los_vector(taz, tel)
    d = b - los
    return np.einsum("...i,...ij->...j", d, E)
