"""Offline MEKF: the heading of a forward and a backward pass fused by their covariances,
the inclination of a Rauch-Tung-Striebel pass over the forward filter.

The backward pass is the same kernel run on the time-reversed recording (gyro
negated and shifted by one sample, so that each backward output is aligned with the
forward one), started from the forward pass's final orientation and bias. For each
sample the two orientations are fused in the global frame,
``q = exp(P_f (P_f + P_b)⁻¹ · log(q_b ⊗ q_f⁻¹)) ⊗ q_f``, the two-filter smoother
for small errors. Each pass makes its own magnetic accept/reject decisions in its own
direction of time, which is what the heading gains from.

That fusion combines the two attitudes only: each pass's attitude was propagated with
its own causal bias estimate and its own causal leaky velocity. The inclination comes
from a Rauch-Tung-Striebel (RTS) pass over the forward filter's covariance updates
instead, which smooths all eight error states (attitude, bias, velocity) with the
filter's own transition matrices and covariances; between two updates the smoothed
attitude correction is interpolated linearly (``δθ̇ = −C δb`` is constant there). The
output is the RTS attitude turned about the vertical to the fused heading.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from steadyaim.geometry._quat import qexp, qmul, qnormalize
from steadyaim.geometry.rotations import quat_from_rotvec, quat_multiply, rotvec_from_quat

from . import _mekf
from .filters import AhrsFilter, AhrsResult, MekfParams, check_inputs, mag_usable

__all__ = ["smooth", "OFFLINE_DEFAULTS"]

#: Where the smoother's defaults differ from :class:`MekfParams`' (the online filter's):
#: chosen by leave-one-trial-out for the smoothed result (docs/ahrs.md, "Honest tuning").
#: With a backward pass to bridge a gap, a strict rejection (the heading test on, 0.5 s
#: of consistency before use, no offset estimate) pays; online, the lenient one.
OFFLINE_DEFAULTS: dict[str, float] = {"mag_offset_tau": 0.0, "mag_heading_th": 10.0 * np.pi / 180.0,
                                      "mag_min_undisturbed": 0.5}


@njit(cache=True, inline="always")
def _diff(r, o, qs, bs, ws, d):
    """``d`` = the error state (8) of the smoothed nominal (qs, bs, ws) relative to the
    nominal state stored in ``r[o:o + 9]`` (q, b, w): global-frame rotation vector of
    ``qs ⊗ q⁻¹``, bias and velocity differences."""
    e0, e1, e2, e3 = qmul(qs[0], qs[1], qs[2], qs[3], r[o], -r[o + 1], -r[o + 2], -r[o + 3])
    if e0 < 0.0:
        e0, e1, e2, e3 = -e0, -e1, -e2, -e3
    v = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    k = 2.0 * math.atan2(v, e0) / v if v > 1e-12 else 2.0
    d[0], d[1], d[2] = k * e1, k * e2, k * e3
    for i in range(3):
        d[3 + i] = bs[i] - r[o + 4 + i]
    for i in range(2):
        d[6 + i] = ws[i] - r[o + 7 + i]


@njit(cache=True)
def _rts_attitude_correction(rec, p, n):
    """Rauch-Tung-Striebel pass over the forward MEKF's per-update record ``rec``
    (:func:`_mekf.mekf_batch_record`): the smoothed attitude correction (global-frame
    rotation vector, (n, 3)) to apply to each forward output, ``exp(δθ) ⊗ q_f``.
    Per update k: ``G = P⁺_k Φᵀ (Φ P⁺_k Φᵀ + Q)⁻¹`` and ``δx_k = G δx⁻_{k+1}`` with
    ``δx⁻_{k+1}`` the smoothed state's error relative to the prior at k + 1."""
    K = rec.shape[0]
    err = np.zeros((n, 3))
    if K == 0:
        return err
    F = np.eye(8)
    Pk = np.empty((8, 8))
    dnext = np.zeros(8)
    dx = np.zeros(8)
    qs = np.empty(4)
    bs = np.empty(3)
    ws = np.empty(2)
    last = rec[K - 1]
    for i in range(4):
        qs[i] = last[_mekf.R_POST + i]
    for i in range(3):
        bs[i] = last[_mekf.R_POST + 4 + i]
    for i in range(2):
        ws[i] = last[_mekf.R_POST + 7 + i]
    _diff(last, _mekf.R_PRIOR, qs, bs, ws, dnext)
    for k in range(K - 2, -1, -1):
        r1 = rec[k + 1]
        r0 = rec[k]
        T = r1[_mekf.R_T]
        for i in range(3):
            for j in range(3):
                F[i, 3 + j] = r1[_mekf.R_ATB + 3 * i + j]
        ew = math.exp(-T / p[_mekf.P_TAUW])
        F[6, 6] = ew
        F[7, 7] = ew
        for i in range(2):
            for j in range(3):
                F[6 + i, j] = r1[_mekf.R_AWT + 3 * i + j]
        for i in range(8):
            for j in range(8):
                Pk[i, j] = r0[_mekf.R_P + 8 * i + j]
        A = Pk @ F.T
        Pp = F @ A
        Pp[0, 0] += r1[_mekf.R_QTH]
        Pp[1, 1] += r1[_mekf.R_QTH]
        Pp[2, 2] += p[_mekf.P_QG] * T
        for i in range(3, 6):
            Pp[i, i] += p[_mekf.P_QB] * T
        Pp[6, 6] += p[_mekf.P_QA] * T
        Pp[7, 7] += p[_mekf.P_QA] * T
        # G δ = A Pp⁻¹ δ (Pp symmetric)
        dx[:] = A @ np.linalg.solve(Pp, dnext)
        e0, e1, e2, e3 = qexp(dx[0], dx[1], dx[2])
        o = _mekf.R_POST
        c0, c1, c2, c3 = qmul(e0, e1, e2, e3, r0[o], r0[o + 1], r0[o + 2], r0[o + 3])
        qs[0], qs[1], qs[2], qs[3] = qnormalize(c0, c1, c2, c3)
        for i in range(3):
            bs[i] = r0[o + 4 + i] + dx[3 + i]
        for i in range(2):
            ws[i] = r0[o + 7 + i] + dx[6 + i]
        a = int(r0[_mekf.R_I])
        b = int(r1[_mekf.R_I])
        for i in range(a, b):
            al = (i - a) / (b - a)
            for j in range(3):
                err[i, j] = (1.0 - al) * dx[j] + al * dnext[j]
        _diff(r0, _mekf.R_PRIOR, qs, bs, ws, dnext)
    for i in range(int(rec[0, _mekf.R_I])):
        for j in range(3):
            err[i, j] = dx[j] if K > 1 else 0.0
    return err


def smooth(gyr, acc, mag=None, *, rate_hz: float, params=None, **overrides) -> AhrsResult:
    """Smoothed MEKF estimate of a whole recording: the two-filter fusion's heading, the
    RTS pass's inclination (see module docstring); ``attitude_cov`` is the two-filter
    fusion's.
    ``params=None`` or a dict start from :data:`OFFLINE_DEFAULTS` over MekfParams'
    defaults; a MekfParams object is used as given."""
    gyr, acc, mag, notes = check_inputs(gyr, acc, mag, rate_hz=rate_hz)
    use_mag = mag is not None and mag_usable(mag)  # check_inputs noted an unusable one
    if params is None:
        params = MekfParams().replace(**OFFLINE_DEFAULTS)
    elif isinstance(params, dict):
        params = {**OFFLINE_DEFAULTS, **params}
    fw = AhrsFilter("mekf", rate_hz=rate_hz, params=params, use_mag=use_mag, **overrides)
    rec = np.empty((gyr.shape[0] // int(fw._p[_mekf.P_M]) + 1, _mekf.N_REC))
    rf = fw._run(gyr, acc, mag if use_mag else None, True, [], rec=rec)
    qr = quat_multiply(quat_from_rotvec(_rts_attitude_correction(rec[:fw._n_rec], fw._p,
                                                                 gyr.shape[0])), rf.q)
    bw = AhrsFilter("mekf", rate_hz=rate_hz, params=fw.params, use_mag=use_mag)
    s = fw._s.copy()  # start where the forward pass ended
    s[_mekf.S_B:_mekf.S_B + 3] *= -1.0  # time reversal flips the sign of the bias
    s[_mekf.S_W:_mekf.S_W + 2] *= -1.0  # and of the velocity
    P = s[_mekf.S_P:_mekf.S_P + 64].reshape(8, 8)
    sign = np.array([1, 1, 1, -1, -1, -1, -1, -1], dtype=float)
    P *= np.outer(sign, sign)
    P[:3, :3] = np.diag(np.diag(P[:3, :3]))  # keep the attitude prior weak-correlated
    bw._s[:] = s
    # backward step j integrates from sample N-j to N-1-j with the rate that brought
    # the forward pass into sample N-j, then uses the accelerometer and magnetometer of
    # sample N-1-j; so its output j is the attitude at sample N-1-j. Step 0 starts at
    # the last sample: no rotation (the rate equals the bias).
    g_rev = np.empty_like(gyr)
    g_rev[0] = s[_mekf.S_B:_mekf.S_B + 3]
    g_rev[1:] = -gyr[:0:-1]
    rb = bw._run(g_rev, np.ascontiguousarray(acc[::-1]),
                 (np.ascontiguousarray(mag[::-1]) if use_mag else None), True, [])
    qf, qb = rf.q, rb.q[::-1]
    assert rf.attitude_cov is not None and rb.attitude_cov is not None  # _run(keep_cov=True)
    Pf, Pb = rf.attitude_cov, rb.attitude_cov[::-1]
    d = rotvec_from_quat(quat_multiply(qb, qf * np.array([1.0, -1.0, -1.0, -1.0])))
    S = Pf + Pb + 1e-15 * np.eye(3)
    K = Pf @ np.linalg.inv(S)
    corr = np.einsum("nij,nj->ni", K, d)
    q = quat_multiply(quat_from_rotvec(corr), qf)
    # the RTS attitude turned about the vertical to the fused heading: with
    # e = q ⊗ q_r⁻¹ = e_z ⊗ e_xy (e_z about the vertical), q_out = e_z ⊗ q_r
    e = quat_multiply(q, qr * np.array([1.0, -1.0, -1.0, -1.0]))
    e[:, 1:3] = 0.0
    q = quat_multiply(e / np.linalg.norm(e, axis=1, keepdims=True), qr)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    Ps = Pf - K @ Pf
    return AhrsResult(
        q=q, heading_free=rf.heading_free, rest=rf.rest | rb.rest[::-1],
        mag_disturbed=rf.mag_disturbed & rb.mag_disturbed[::-1],
        acc_disturbed=rf.acc_disturbed | rb.acc_disturbed[::-1],
        mag_used=rf.mag_used | rb.mag_used[::-1], attitude_cov=Ps, method="mekf_offline",
        warnings=notes + rf.warnings,
    )
