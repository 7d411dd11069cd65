r"""Measure the installation error ``L3 = C_turntable_from_body`` from data.

The paper measures L3 "using a micrometer installation" (Sec. II); this module
estimates it from flight or bench data, with an honest 1σ per angle, by two
estimators returning a :class:`MountCalibration`: :func:`calibrate_paired` (body and
turntable-base attitudes per row, eq. 10) and :func:`calibrate_landmarks` (sightings of
surveyed landmarks, eqs. 15-19). Both share one robust fit (:func:`_robust_fit`: robust
start, outlier gate, final least squares) and one covariance treatment (residual
variance, Euler-angle Jacobian, AR(1) autocorrelation inflation, observability
warnings). See docs/calibration.md#how-the-estimates-are-made.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import chi2
from scipy.stats import f as f_dist

from steadyaim._validate import (
    as_float_array,
    as_vectors,
    check_rotation_matrix,
    project_to_rotation,
)
from steadyaim.conventions import sequence_code
from steadyaim.geometry.rotations import (
    attitude_matrix,
    euler_from_matrix,
    matrix_from_rotvec,
    rotvec_from_matrix,
    wrap_angle,
)

__all__ = ["MountCalibration", "CalibrationWarning", "calibrate_mount", "calibrate_paired",
           "calibrate_landmarks", "steady_mask", "PAIRED_COLUMNS", "LANDMARK_COLUMNS", "KINDS",
           "calibration_columns"]

KINDS = ("paired", "landmarks")

#: Columns of the paired-attitude CSV (angles in degrees).
PAIRED_COLUMNS = ("time", "body_yaw", "body_pitch", "body_roll", "turntable_yaw",
                  "turntable_pitch", "turntable_roll")
#: Columns of the landmark-sighting CSV (degrees; altitudes in metres above MSL).
LANDMARK_COLUMNS = ("time", "lat", "lon", "alt", "body_yaw", "body_pitch", "body_roll",
                    "joint_azimuth", "joint_pitch", "landmark_lat", "landmark_lon",
                    "landmark_alt")
_COLUMNS = {"paired": PAIRED_COLUMNS, "landmarks": LANDMARK_COLUMNS}

#: Outlier gate: probability that an inlier row is rejected.
OUTLIER_ALPHA = 1e-3
_MEDIAN_CHI2 = {2: chi2.median(2), 3: chi2.median(3)}
#: Warning thresholds of the observability analysis (landmark Jacobian).
WEAK_CONDITION = 30.0
WEAK_CORRELATION = 0.95
_SINGULAR_RATIO = 1e-7


class CalibrationWarning(UserWarning):
    """The data determine an angle poorly (observability, gimbal lock, few rows)."""


@dataclass(frozen=True)
class MountCalibration:
    """Result of a mount calibration. Angles in **radians**.

    Attributes
    ----------
    kind : {"paired", "landmarks"}
    sequence : str
        Euler sequence of ``mount`` (as :func:`~steadyaim.geometry.rotations.attitude_matrix`).
    mount : tuple of 3 float
        (yaw, pitch, roll) of the turntable relative to the body, radians.
    std : tuple of 3 float
        1σ of each angle, radians.
    covariance : ndarray, shape (p, p)
        Covariance of ``(yaw, pitch, roll[, joint_pitch_offset])``, rad².
    C_turntable_from_body : ndarray, shape (3, 3)
        The estimated L3.
    residual_rms : float
        RMS over the inliers of the per-row angular residual, radians (rotation
        angle of ``L3^T A_i`` for ``paired``; line-of-sight angle for ``landmarks``).
    n_rows, n_used, n_outliers, n_nan : int
        Rows given, rows used in the final fit, rows rejected as outliers, rows
        skipped because a value was NaN/inf.
    outlier_rows, nan_rows : tuple of int
        0-based indices (into the rows given) of the rejected and skipped rows.
    residuals : ndarray, shape (n_rows,)
        Per-row angular residual at the final estimate, radians (NaN for skipped rows).
    joint_pitch_offset, joint_pitch_offset_std : float or None
        Estimated zero offset of the pitch encoder (measured = true + offset) and
        its 1σ, radians; ``None`` unless requested (landmarks only).
    n_effective : float
        Effective number of independent rows after the autocorrelation correction.
    autocorrelation : float
        Lag-1 autocorrelation of the whitened residuals (largest component).
    condition_number : float
        Condition number of the Jacobian of the residuals with respect to a small
        mount rotation [and the encoder zero] (landmarks), or of the Euler-angle
        map (paired; large near the gimbal lock of the sequence).
    warnings : tuple of str
    """

    kind: str
    sequence: str
    mount: tuple[float, float, float]
    std: tuple[float, float, float]
    covariance: np.ndarray
    C_turntable_from_body: np.ndarray
    residual_rms: float
    n_rows: int
    n_used: int
    n_outliers: int
    n_nan: int
    outlier_rows: tuple[int, ...]
    nan_rows: tuple[int, ...]
    residuals: np.ndarray
    joint_pitch_offset: float | None = None
    joint_pitch_offset_std: float | None = None
    n_effective: float = float("nan")
    autocorrelation: float = 0.0
    condition_number: float = float("nan")
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def yaw(self) -> float:
        return self.mount[0]

    @property
    def pitch(self) -> float:
        return self.mount[1]

    @property
    def roll(self) -> float:
        return self.mount[2]

    def to_dict(self) -> dict:
        """JSON-ready summary in **degrees** (the keys of ``steadyaim calibrate --json``)."""
        d = {
            "kind": self.kind,
            "sequence": self.sequence,
            "mount_yaw_deg": math.degrees(self.mount[0]),
            "mount_pitch_deg": math.degrees(self.mount[1]),
            "mount_roll_deg": math.degrees(self.mount[2]),
            "mount_yaw_std_deg": math.degrees(self.std[0]),
            "mount_pitch_std_deg": math.degrees(self.std[1]),
            "mount_roll_std_deg": math.degrees(self.std[2]),
            "residual_rms_deg": math.degrees(self.residual_rms),
            "n_rows": self.n_rows,
            "n_used": self.n_used,
            "n_outliers": self.n_outliers,
            "n_nan_skipped": self.n_nan,
            "outlier_rows": list(self.outlier_rows),
            "n_effective": self.n_effective,
            "autocorrelation": self.autocorrelation,
            "condition_number": self.condition_number,
            "covariance_deg2": np.rad2deg(np.rad2deg(self.covariance)).tolist(),
            "C_turntable_from_body": self.C_turntable_from_body.tolist(),
            "warnings": list(self.warnings),
        }
        if self.joint_pitch_offset is not None:
            assert self.joint_pitch_offset_std is not None  # set together with the offset
            d["joint_pitch_offset_deg"] = math.degrees(self.joint_pitch_offset)
            d["joint_pitch_offset_std_deg"] = math.degrees(self.joint_pitch_offset_std)
        return d

    def to_mount_spec(self, meta: dict | None = None):
        """This result as a :class:`~steadyaim.geometry.mount_spec.MountSpec`.

        For :func:`steadyaim.io.mountfile.write_mount_file`.

        ``meta`` entries are added to the file's ``[mount.meta]`` table.
        """
        from steadyaim.geometry.mount_spec import MountSpec

        d = self.to_dict()
        m = {k: d[k] for k in ("kind", "residual_rms_deg", "n_used", "n_outliers",
                               "n_nan_skipped", "joint_pitch_offset_deg",
                               "joint_pitch_offset_std_deg") if k in d}
        if self.joint_pitch_offset is not None:
            m["joint_pitch_offset_note"] = "encoder = pitch + zero (aim: pitch_encoder_deg)"
        if meta:
            m.update(meta)
        return MountSpec(*self.mount, sequence=self.sequence, std=(*self.std,), meta=m)


# --------------------------------------------------------------------------- helpers


def _exp(v: np.ndarray) -> np.ndarray:
    return matrix_from_rotvec(v, check=False)


def _euler(C: np.ndarray, sequence: str) -> np.ndarray:
    return np.array(euler_from_matrix(C, sequence=sequence), dtype=float)


def _euler_jacobian(L3_0: np.ndarray, delta: np.ndarray, sequence: str, h: float = 1e-6):
    """Angles at ``L3_0 Exp(δ)`` and ``d(yaw, pitch, roll)/dδ`` by central differences."""
    ang = _euler(L3_0 @ _exp(delta), sequence)
    E = h * np.eye(3)  # row k: a step along δ_k; column k of G: its angles' derivative
    diff = _euler(L3_0 @ _exp(delta + E), sequence) - _euler(L3_0 @ _exp(delta - E), sequence)
    return ang, wrap_angle(diff) / (2 * h)


def _inlier_ar1(w, order, inl, enabled: bool) -> tuple[float, float]:
    """``(factor, ρ)``: the variance inflation ``(1+ρ)/(1-ρ)`` for a significant (``ρ >
    3/√n``, else 1) lag-1 autocorrelation of the inliers' (n, k) whitened residuals ``w``
    in time order (``order`` sorts all rows, ``inl`` marks the inliers); ``(1, 0)`` when
    not ``enabled`` or n < 8."""
    n = w.shape[0]
    if not enabled or n < 8:
        return 1.0, 0.0
    if order is not None:
        w = w[np.argsort(np.argsort(order)[inl], kind="stable")]
    wc = w - w.mean(axis=0)
    den = np.sum(wc * wc, axis=0)
    den = np.where(den > 0, den, np.inf)
    rho_k = np.sum(wc[1:] * wc[:-1], axis=0) / den
    rho = float(np.clip(np.max(rho_k), 0.0, 0.99))
    if rho <= 3.0 / math.sqrt(n):
        return 1.0, rho
    return (1 + rho) / (1 - rho), rho


def _median_s2(d2: np.ndarray, k: int) -> float:
    """Robust variance of k-component residual rows from their squared norms ``d2``:
    the median over the χ²ₖ median (floored at 1e-30)."""
    return max(np.median(d2) / _MEDIAN_CHI2[k], 1e-30)


def _time_order(time, n: int) -> np.ndarray | None:
    if time is None:
        return None
    t = as_float_array("time", time, finite=False)
    if t.shape != (n,):
        raise ValueError(f"time must have shape ({n},); got {t.shape}")
    return np.argsort(t, kind="stable")


# --------------------------------------------------------------------------- robust fit


@dataclass
class _Fit:
    """Outcome of :func:`_robust_fit`: parameters, inliers and the final whitened fit."""

    x: np.ndarray  # parameters
    inliers: np.ndarray  # (n,) bool
    jac: np.ndarray  # Jacobian of the final (whitened) inlier residuals
    w: np.ndarray  # (n_inliers, k) final whitened residuals
    s2: float  # residual variance of the whitened residuals (sum of squares / dof)


def _robust_fit(resid, x0, *, k, n, reject_outliers, gate, whitener=None, too_few,
                start_kwargs=None) -> _Fit:
    """The loop both mount estimators share: a robust start (``least_squares``, ``soft_l1``
    loss scaled by the median residual, ``start_kwargs``; skipped without outlier
    rejection), then gate (``gate(r) -> inlier mask``) and refit the inliers by plain least
    squares (whitened by ``whitener(r_inliers) -> W`` if given) until stable (at most 6
    passes). ``resid(x, idx)``: the (len(idx), k) residuals of rows ``idx``; ``len(x0)``
    parameters need more than ``len(x0) / k`` inliers (else ``ValueError(too_few)``)."""
    p = len(x0)
    x = np.asarray(x0, dtype=float)
    r0 = resid(x)
    scale0 = math.sqrt(_median_s2(np.sum(r0 * r0, axis=1), k))
    if reject_outliers:
        x = least_squares(lambda y: resid(y).ravel(), x, loss="soft_l1", f_scale=2.0 * scale0,
                          **(start_kwargs or {})).x
    inl = np.ones(n, bool)
    for _ in range(6):
        r = resid(x)
        if reject_outliers:
            new = gate(r)
            if k * new.sum() <= p:
                raise ValueError(too_few)
        else:
            new = inl
        idx = np.flatnonzero(new)
        W = None if whitener is None else whitener(r[new])

        def fres(y, idx=idx, W=W):
            return resid(y, idx).ravel() if W is None else (resid(y, idx) @ W.T).ravel()

        sol = least_squares(fres, x, method="lm" if k * idx.size > p else "trf")
        changed = not np.array_equal(new, inl) or not np.allclose(sol.x, x, atol=1e-12)
        inl, x = new, sol.x
        if not changed:
            break
    n_in = int(inl.sum())
    w = sol.fun.reshape(n_in, k)
    return _Fit(x=x, inliers=inl, jac=sol.jac, w=w, s2=float(np.sum(w * w) / (k * n_in - p)))


# --------------------------------------------------------------------------- paired


def calibrate_paired(C_body_from_geo, C_turntable_from_geo, *, sequence: str = "zxy", time=None,
                     reject_outliers: bool = True, time_correlation: bool = True,
                     orthonormalize: bool = False) -> MountCalibration:
    r"""Mount from paired attitudes: robust mean of eq. 10 on SO(3).

    Parameters
    ----------
    C_body_from_geo : array_like, shape (n, 3, 3)
        Body attitudes ``L1_i`` from the INS.
    C_turntable_from_geo : array_like, shape (n, 3, 3)
        Independently measured turntable-base attitudes ``L2_i``.
    sequence : {"zxy", "ned-zyx", "paper"}
        Euler sequence of the returned mount angles.
    time : array_like, shape (n,), optional
        Row times (any unit), used only to order the rows for the
        autocorrelation correction (row order otherwise).
    reject_outliers : bool
        Reject rows beyond the 99.9 % gate of their Mahalanobis distance (geo axes).
    time_correlation : bool
        Inflate the covariance for significant lag-1 autocorrelation.
    orthonormalize : bool
        Project non-orthonormal input matrices onto SO(3) instead of rejecting them.

    Returns
    -------
    MountCalibration
        ``C_turntable_from_body`` with ``A_i ≈ C_turntable_from_body`` for every inlier
        (residual: the body-frame rotation vector ``Log(L3ᵀ L2_i L1_iᵀ)``, rad, whitened by
        the inliers' 3x3 covariance).
    """
    sequence_code(sequence)
    L1 = check_rotation_matrix("C_body_from_geo", C_body_from_geo, orthonormalize=orthonormalize)
    L2 = check_rotation_matrix(
        "C_turntable_from_geo", C_turntable_from_geo, orthonormalize=orthonormalize
    )
    if L1.ndim != 3 or L2.shape != L1.shape:
        raise ValueError(
            "C_body_from_geo and C_turntable_from_geo must both have shape (n, 3, 3); "
            f"got {L1.shape} and {L2.shape}"
        )
    n = L1.shape[0]
    if n < 2:
        raise ValueError(f"paired calibration needs at least 2 rows (3 unknowns); got {n}")
    order = _time_order(time, n)
    A = L2 @ np.swapaxes(L1, -1, -2)  # eq. 10 per row

    # 1. chordal mean
    L3_0 = project_to_rotation(A.sum(axis=0))
    B = np.swapaxes(L3_0, -1, -2)[None] @ A  # L3_0^T A_i

    def resid(delta, idx=slice(None)):
        """Body-frame error Log(Exp(δ)^T L3_0^T A_i), (n, 3)."""
        return rotvec_from_matrix(_exp(-delta)[None] @ B[idx], check=False)

    def geo(r):
        """The same errors in geo axes (L1^T r): heading noise always lies along geo z and
        tilt noise in the x-y plane, so one 3x3 covariance fits every row whatever the
        attitude; the outlier gate uses these."""
        return np.einsum("nji,nj->ni", L1, r)

    def whitener(r_in):
        Sigma = _floor_cov(r_in.T @ r_in / r_in.shape[0])
        return np.linalg.inv(np.linalg.cholesky(Sigma))  # w = W r

    fit = _robust_fit(resid, np.zeros(3), k=3, n=n, reject_outliers=reject_outliers,
                      gate=lambda r: _gate_mahalanobis(geo(r)),
                      whitener=whitener, start_kwargs={"x_scale": 1.0},
                      too_few="paired calibration: fewer than 2 rows agree with each other; "
                      "the data look inconsistent (check that body and turntable use the "
                      "same sequence)")
    res_angle = np.linalg.norm(resid(fit.x), axis=1)  # rotation angle: the same in any frame
    return _make_result("paired", sequence, L3_0, fit, res_angle, order, time_correlation, [],
                        few_dof=15)


def _floor_cov(S: np.ndarray) -> np.ndarray:
    """Symmetric positive-definite version of ``S`` (eigenvalue floor)."""
    S = 0.5 * (S + S.T)
    ev, V = np.linalg.eigh(S)
    floor = max(float(ev.max()) * 1e-8, 1e-24)
    return (V * np.maximum(ev, floor)) @ V.T


def _iterated_gate(r: np.ndarray, refine) -> np.ndarray:
    """Inliers of (n, k) residuals ``r``: the robust χ²ₖ gate of their squared norms (scale
    from the median), then ``inl = refine(inl, d2)`` until stable (at most 20 passes;
    ``refine`` returns None to keep the current set)."""
    k = r.shape[1]
    d2 = np.sum(r * r, axis=1)
    inl = d2 / _median_s2(d2, k) <= chi2.ppf(1 - OUTLIER_ALPHA, k)
    for _ in range(20):
        new = refine(inl, d2)
        if new is None or np.array_equal(new, inl):
            break
        inl = new
    return inl


def _gate_mahalanobis(r: np.ndarray) -> np.ndarray:
    """Inliers of (n, k) residuals by an iterated Mahalanobis gate (:func:`_iterated_gate`).

    The covariance is estimated from the current ``m`` inliers, so the gate is the
    predictive (Hotelling) quantile ``k (m-1)(m+1) / (m (m-k)) F(k, m-k)`` at ``1 - OUTLIER_ALPHA``
    rather than χ²ₖ, which would reject good rows too often when ``m`` is small.
    """
    k = r.shape[1]

    def refine(inl, d2):
        m = int(inl.sum())
        if m < k + 2:
            return None
        S = _floor_cov(r[inl].T @ r[inl] / m)
        md = np.einsum("ni,ij,nj->n", r, np.linalg.inv(S), r)
        gate = k * (m - 1) * (m + 1) / (m * (m - k)) * f_dist.ppf(1 - OUTLIER_ALPHA, k, m - k)
        return md <= gate

    return _iterated_gate(r, refine)


#: A residual RMS above this (rad) is no sensor noise: a sign, unit or sequence error.
_MISFIT_RMS = math.radians(10.0)


def _make_result(kind, sequence, L3_0, fit, res_angle, order, time_correlation, warn, *,
                 few_dof, cond=None):
    """The :class:`MountCalibration` of a fit at ``L3 = L3_0 Exp(δ)`` (``δ = fit.x[:3]``,
    then the encoder zero if fitted): covariance ``s² (JᵀJ)⁻¹``, inflated for a lag-1
    autocorrelation, through the Euler-angle Jacobian; ``res_angle`` (n,) the rows'
    residual angles; ``cond`` the condition number (default: of the Euler-angle map);
    warnings on gimbal lock, fewer than ``few_dof`` degrees of freedom and a poor fit."""
    x, inl = fit.x, fit.inliers
    p, n_in = x.size, int(inl.sum())
    factor, rho = _inlier_ar1(fit.w, order, inl, time_correlation)
    ang, G = _euler_jacobian(L3_0, x[:3], sequence)
    T = np.eye(p)  # d(reported parameters)/d(δ[, b])
    T[:3, :3] = G
    cov = T @ (fit.s2 * factor * np.linalg.inv(fit.jac.T @ fit.jac)) @ T.T
    lock = abs(abs(ang[1]) - math.pi / 2)
    if lock < math.radians(10):
        warn.append(
            f"mount pitch is {math.degrees(ang[1]):.2f} deg, within {math.degrees(lock):.2f} deg "
            f"of the gimbal lock of sequence {sequence!r}: mount yaw and mount roll are not "
            "separable there (their 1 sigma is large); the matrix C_turntable_from_body is "
            "well determined"
        )
    dof = fit.w.shape[1] * n_in - p
    if dof < few_dof:
        warn.append(f"only {n_in} rows used ({dof} degrees of freedom): the 1 sigma rests on "
                    "few residuals")
    rms = float(np.sqrt(np.mean(res_angle[inl] ** 2)))
    if rms > _MISFIT_RMS:
        warn.append(
            f"poor fit: residual RMS {math.degrees(rms):.1f} deg, far above any sensor noise; "
            "the mount is not meaningful: check the angle units (degrees), the Euler sequence"
            + (
                ", the joint angle signs (azimuth clockwise, pitch up) and the landmark of each row"
                if kind == "landmarks"
                else " and that both attitudes of a row are of the same instant"
            )
        )
    for msg in warn:
        warnings.warn(msg, CalibrationWarning, stacklevel=3)
    offset = float(x[3]) if p == 4 else None
    return MountCalibration(
        kind=kind,
        sequence=sequence,
        mount=tuple(float(a) for a in ang),
        std=tuple(float(math.sqrt(max(cov[k, k], 0.0))) for k in range(3)),
        covariance=cov,
        C_turntable_from_body=L3_0 @ _exp(x[:3]),
        residual_rms=rms,
        n_rows=inl.size,
        n_used=n_in,
        n_outliers=int((~inl).sum()),
        n_nan=0,
        outlier_rows=tuple(int(i) for i in np.flatnonzero(~inl)),
        nan_rows=(),
        residuals=res_angle,
        joint_pitch_offset=offset,
        joint_pitch_offset_std=None if offset is None else float(math.sqrt(cov[3, 3])),
        n_effective=float(n_in / factor),
        autocorrelation=float(rho),
        condition_number=float(np.linalg.cond(G) if cond is None else cond),
        warnings=tuple(warn),
    )


# --------------------------------------------------------------------------- landmarks


def _tangent_basis(az: np.ndarray, el: np.ndarray):
    """Measured unit direction (eq. 15 form) and its azimuth/pitch tangent vectors."""
    sa, ca, se, ce = np.sin(az), np.cos(az), np.sin(el), np.cos(el)
    u = np.stack([sa * ce, ca * ce, se], -1)
    e = np.stack([ca, -sa, np.zeros_like(sa)], -1)
    nn = np.stack([-sa * se, -ca * se, ce], -1)
    return u, e, nn


def calibrate_landmarks(C_body_from_geo, los_enu, joint_azimuth, joint_pitch, *,
                        sequence: str = "zxy", joint_pitch_offset: bool = False, time=None,
                        reject_outliers: bool = True, time_correlation: bool = True,
                        orthonormalize: bool = False) -> MountCalibration:
    r"""Mount (and optionally the pitch-encoder zero) from landmark sightings.

    Parameters
    ----------
    C_body_from_geo : array_like, shape (n, 3, 3)
        Platform attitude ``L1_i`` at each sighting.
    los_enu : array_like, shape (n, 3)
        Line of sight from the camera to the landmark in ENU (any length), e.g.
        ``target_direction_geodetic(...).los_enu``; this is ``I0`` of eq. 15.
    joint_azimuth, joint_pitch : array_like, shape (n,)
        Gimbal joint angles (radians) read when the camera was centred on the
        landmark (eq. 19 quantities, azimuth clockwise from the turntable's +y).
    sequence : {"zxy", "ned-zyx", "paper"}
        Euler sequence of the returned mount angles.
    joint_pitch_offset : bool
        Also estimate a constant pitch-encoder zero offset ``b``
        (``joint_pitch = true pitch + b``). The azimuth encoder zero is part of
        the mount (a rotation about the turntable z axis) and is absorbed by it.
    time, reject_outliers, time_correlation, orthonormalize
        As in :func:`calibrate_paired` (the gate is on the angular residual, 99.9 %).

    Returns
    -------
    MountCalibration

    Raises
    ------
    ValueError
        Too few rows, or degenerate geometry (a numerically singular Jacobian:
        the message names the angle the sightings cannot observe).
    """
    sequence_code(sequence)
    L1 = check_rotation_matrix("C_body_from_geo", C_body_from_geo, orthonormalize=orthonormalize)
    los = as_vectors("los_enu", los_enu)
    az = as_float_array("joint_azimuth", joint_azimuth)
    el = as_float_array("joint_pitch", joint_pitch)
    if L1.ndim != 3:
        raise ValueError(f"C_body_from_geo must have shape (n, 3, 3); got {L1.shape}")
    n = L1.shape[0]
    for name, arr, shp in (("los_enu", los, (n, 3)), ("joint_azimuth", az, (n,)),
                           ("joint_pitch", el, (n,))):
        if arr.shape != shp:
            raise ValueError(f"{name} must have shape {shp}; got {arr.shape}")
    p = 4 if joint_pitch_offset else 3
    if 2 * n <= p:
        raise ValueError(
            f"landmark calibration with {p} unknowns needs at least {p // 2 + 1} sightings "
            f"(2 residuals each); got {n}"
        )
    norm = np.linalg.norm(los, axis=-1)
    if np.any(norm == 0):
        raise ValueError("los_enu has a zero-length line of sight")
    v = np.einsum("nij,nj->ni", L1, los / norm[:, None])  # L1 I0: body frame (eq. 16)
    order = _time_order(time, n)

    # Kabsch start: L3 v_i ≈ u_i
    u0, _, _ = _tangent_basis(az, el)
    L3_0 = project_to_rotation(np.einsum("ni,nj->ij", u0, v))

    def resid(x, idx=slice(None)):
        b = x[3] if p == 4 else 0.0
        u, e, nn = _tangent_basis(az[idx], el[idx] - b)
        pred = v[idx] @ (L3_0 @ _exp(x[:3])).T  # I2 = L3 L1 I0 (eq. 18)
        c = np.sum(pred * u, -1)
        return np.stack(
            [np.arctan2(np.sum(pred * e, -1), c), np.arctan2(np.sum(pred * nn, -1), c)], -1
        )

    def refine(inl, d2):
        dof = 2 * int(inl.sum()) - p
        if dof <= 0:
            return None
        # |r|²/s² of a row is 2 F(2, dof) when s² comes from the other rows
        s2 = max(np.sum(d2[inl]) / dof, 1e-30)
        return d2 / s2 <= 2 * f_dist.ppf(1 - OUTLIER_ALPHA, 2, dof)

    fit = _robust_fit(resid, np.zeros(p), k=2, n=n, reject_outliers=reject_outliers,
                      gate=lambda r: _iterated_gate(r, refine),
                      too_few="landmark calibration: too few sightings agree with each other")
    warn: list[str] = []
    cn = _observability(fit.jac, p, warn)
    r_all = resid(fit.x)
    return _make_result("landmarks", sequence, L3_0, fit, np.hypot(r_all[:, 0], r_all[:, 1]),
                        order, time_correlation, warn, few_dof=12, cond=cn)


def _observability(J: np.ndarray, p: int, warn: list[str]) -> float:
    """Condition number of the Jacobian ``J`` with respect to ``(δx, δy, δz[, b])`` (a small
    mount rotation about the body axes: mount pitch, roll, yaw; the pitch-encoder zero);
    raise or warn on poor observability (docs/calibration.md, "Observability")."""
    names = ["mount pitch", "mount roll", "mount yaw"] + (["joint pitch offset"] if p == 4 else [])
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    ratio = s[-1] / s[0] if s[0] > 0 else 0.0
    null = Vt[-1]
    order = np.argsort(-np.abs(null))
    involved = [names[k] for k in order if abs(null[k]) >= 0.5 * np.max(np.abs(null))]
    ax = null[:3] / max(np.linalg.norm(null[:3]), 1e-300)
    axis = f"rotation about body axis ({ax[0]:+.2f}, {ax[1]:+.2f}, {ax[2]:+.2f})"
    if p == 4 and abs(null[3]) > 0.9:
        axis = "the pitch-encoder zero"
    if ratio < _SINGULAR_RATIO:
        raise ValueError(
            f"degenerate geometry: the sightings cannot observe {_join(involved)} "
            f"({axis}; Jacobian singular, condition {1 / max(ratio, 1e-300):.1e}); add "
            "sightings at other headings or attitudes, or of landmarks in other directions"
        )
    cond = 1.0 / ratio
    C = np.linalg.inv(J.T @ J)
    d = np.sqrt(np.diag(C))
    R = C / np.outer(d, d)
    np.fill_diagonal(R, 0.0)
    i, j = np.unravel_index(np.argmax(np.abs(R)), R.shape)
    if cond > WEAK_CONDITION or abs(R[i, j]) > WEAK_CORRELATION:
        warn.append(
            f"weakly observable: {_join(involved)} ({axis}; condition number {cond:.0f}; "
            f"correlation of {names[i]} and {names[j]} {R[i, j]:+.3f}); vary the heading, "
            "attitude or landmark direction between sightings"
        )
    return float(cond)


def _join(names: list[str]) -> str:
    if not names:
        return "a combination of the angles"
    if len(names) == 1:
        return names[0]
    return ", ".join(names[:-1]) + " and " + names[-1]


# --------------------------------------------------------------------------- tables and files


def calibration_columns(kind: str) -> tuple[str, ...]:
    """The columns a calibration table of ``kind`` ("paired" or "landmarks") needs."""
    try:
        return _COLUMNS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"kind must be 'paired' or 'landmarks'; got {kind!r}") from None


def calibrate_mount(table, *, kind: str, sequence: str = "zxy", degrees: bool = False,
                    joint_pitch_offset: bool = False, reject_outliers: bool = True,
                    time_correlation: bool = True) -> MountCalibration:
    """Estimate the mount ``C_turntable_from_body`` from a table of rows.

    Parameters
    ----------
    table : mapping of str to array_like
        Columns named as the CSV formats (:data:`PAIRED_COLUMNS` or
        :data:`LANDMARK_COLUMNS`), e.g. from :func:`steadyaim.io.tables.read_calibration_csv`.
        Rows with a NaN/inf in a needed column are skipped and counted.
    kind : {"paired", "landmarks"}
    sequence : {"zxy", "ned-zyx", "paper"}
        Euler sequence of the body and turntable attitudes in the table and of
        the returned mount.
    degrees : bool
        Angles (and latitudes/longitudes) in the table are degrees. The
        result is always in radians (:meth:`MountCalibration.to_dict` gives degrees).
    joint_pitch_offset : bool
        Landmarks only: also estimate the pitch-encoder zero offset.
    reject_outliers, time_correlation : bool
        See :func:`calibrate_paired`.

    Returns
    -------
    MountCalibration
        Row indices (``outlier_rows``, ``nan_rows``, ``residuals``) refer to the
        rows of ``table``.

    Examples
    --------
    Exact paired attitudes of a known mount (0.8°, -1.2°, 0.5°): the fit returns it.

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> yaw = np.linspace(-150.0, 150.0, 8)
    >>> pitch, roll = np.tile([5.0, -5.0], 4), np.tile([-3.0, 3.0, 0.0, 2.0], 2)
    >>> L2 = sa.mount_matrix((0.8, -1.2, 0.5), degrees=True) @ sa.attitude_matrix(
    ...     yaw, pitch, roll, degrees=True)
    >>> ty, tp, tr = sa.euler_from_matrix(L2, degrees=True)
    >>> table = dict(time=np.arange(8.0), body_yaw=yaw, body_pitch=pitch, body_roll=roll,
    ...              turntable_yaw=ty, turntable_pitch=tp, turntable_roll=tr)
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     d = sa.calibrate_mount(table, kind="paired", degrees=True).to_dict()
    >>> [round(d[f"mount_{a}_deg"], 9) for a in ("yaw", "pitch", "roll")]
    [0.8, -1.2, 0.5]

    Noise-free rows fit exactly, and the estimator says its 1σ then means nothing:

    >>> any("fit exactly" in str(w.message) for w in caught)
    True

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, eqs. 9-10 (``L3 = L2 L1^-1``).
    """
    cols = calibration_columns(kind)
    sequence_code(sequence)
    if isinstance(table, (str, bytes, os.PathLike)):
        raise ValueError(
            f"table must be a mapping of column name to array, not a path ({table!r}); read a "
            "CSV file with read_calibration_csv(path, kind) and pass degrees=True (its "
            "angles are degrees)"
        )
    if joint_pitch_offset and kind != "landmarks":
        raise ValueError("joint_pitch_offset applies to kind='landmarks' only")
    try:
        missing = [c for c in cols if c not in table]
    except TypeError:
        raise ValueError("table must be a mapping of column name to array") from None
    if missing:
        raise ValueError(f"table: missing column(s) {', '.join(missing)} for kind {kind!r}")
    arrs = {c: np.asarray(as_float_array(c, table[c], finite=False)).reshape(-1) for c in cols}
    n_rows = arrs[cols[0]].size
    for c, a in arrs.items():
        if a.size != n_rows:
            raise ValueError(f"column {c} has {a.size} rows; column {cols[0]} has {n_rows}")
    ok = np.all([np.isfinite(arrs[c]) for c in cols[1:]], axis=0)  # a missing time is fine
    nan_rows = np.flatnonzero(~ok)
    idx = np.flatnonzero(ok)
    need = 2 if kind == "paired" else (3 if joint_pitch_offset else 2)
    if idx.size < need:
        raise ValueError(
            f"{kind} calibration needs at least {need} complete rows; got {idx.size} of "
            f"{n_rows} ({nan_rows.size} with NaN skipped)"
        )
    g = {c: a[idx] for c, a in arrs.items()}
    L1 = attitude_matrix(g["body_yaw"], g["body_pitch"], g["body_roll"], sequence=sequence,
                         degrees=degrees)
    kw = dict(sequence=sequence, time=g["time"], reject_outliers=reject_outliers,
              time_correlation=time_correlation)
    if kind == "paired":
        L2 = attitude_matrix(g["turntable_yaw"], g["turntable_pitch"], g["turntable_roll"],
                             sequence=sequence, degrees=degrees)
        fit, rows = calibrate_paired, (L1, L2)
    else:
        from steadyaim.geometry.aiming import target_direction_geodetic

        td = target_direction_geodetic(g["lat"], g["lon"], g["alt"], g["landmark_lat"],
                                       g["landmark_lon"], g["landmark_alt"], degrees=degrees)
        az, el = g["joint_azimuth"], g["joint_pitch"]
        if degrees:
            az, el = np.deg2rad(az), np.deg2rad(el)
        fit, rows = calibrate_landmarks, (L1, td.los_enu, az, el)
        kw["joint_pitch_offset"] = joint_pitch_offset
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CalibrationWarning)
        res = fit(*rows, **kw)
    residuals = np.full(n_rows, np.nan)
    residuals[idx] = res.residuals
    extra = []
    if idx.size > 1 and all(np.ptp(g[c]) == 0 for c in cols[1:]):
        extra.append(
            f"all {idx.size} complete rows hold the same values: they are one measurement "
            "repeated, so the 1 sigma (from their zero scatter) means nothing; record rows at "
            "different attitudes"
        )
    elif res.residual_rms < 1e-9 and idx.size > 2:
        extra.append(
            f"residual RMS {res.residual_rms:.1e} rad: the rows fit exactly (noise-free or "
            "synthetic data), so the 1 sigma is not a measurement uncertainty"
        )
    out = dataclasses.replace(res, n_rows=n_rows, n_nan=int(nan_rows.size),
                              nan_rows=tuple(int(i) for i in nan_rows),
                              outlier_rows=tuple(int(idx[i]) for i in res.outlier_rows),
                              residuals=residuals, warnings=(*res.warnings, *extra))
    for w in caught:
        if not issubclass(w.category, CalibrationWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    for msg in out.warnings:
        warnings.warn(msg, CalibrationWarning, stacklevel=2)
    return out


def steady_mask(*series, window: int = 20, tol=0.5) -> np.ndarray:
    """Rows where every series stays within ``tol`` of its value over a centred window.

    A row ``i`` is steady when, for every series ``s``, ``max|s[j] - s[i]| <= tol``
    for all ``j`` in ``[i - window//2, i + window//2]`` and none is NaN. Use it
    to pick steady-state rows of a log (e.g. a gimbal holding its set-point).

    Parameters
    ----------
    *series : array_like, shape (n,)
    window : int
        Window length in rows.
    tol : float or sequence of float
        Tolerance per series (same units as the series).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    if not series:
        raise ValueError("steady_mask needs at least one series")
    if int(window) < 1:
        raise ValueError(f"window must be >= 1; got {window}")
    tols = np.broadcast_to(np.asarray(tol, float), (len(series),))
    arrs = [
        as_float_array(f"series[{k}]", s, finite=False).reshape(-1) for k, s in enumerate(series)
    ]
    n = arrs[0].size
    h = int(window) // 2
    mask = np.ones(n, bool)
    for a, t in zip(arrs, tols):
        if a.size != n:
            raise ValueError("steady_mask: all series must have the same length")
        pad = np.concatenate([np.full(h, np.nan), a, np.full(h, np.nan)])
        win = np.lib.stride_tricks.sliding_window_view(pad, 2 * h + 1)
        dev = np.abs(win - a[:, None])
        mask &= np.all(dev <= t, axis=1)  # NaN (also the padded edges) -> not steady
    return mask
