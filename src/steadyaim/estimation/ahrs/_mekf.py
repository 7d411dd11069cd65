"""Compiled kernel of the multiplicative error-state Kalman filter (``method="mekf"``).

Nominal state: ``q`` (wxyz, q_geo_from_sensor, ENU), the gyro bias ``b`` (sensor frame,
rad/s) and the horizontal leaky velocity ``w`` (ẇ = C f − g e_z − w / tau_w). Error state
(8): ``δθ`` (global frame, C_true = exp([δθ]×) C_est), ``δb``, ``δw``, with

    δθ̇ = −C δb − C n_g,   δḃ = n_b,   δẇ = −[C f]×₁₂ δθ − δw / tau_w + n_a.

The models (velocity pseudo-measurement, heading-only magnetometer, rest updates) and
their defaults: docs/ahrs.md, "The MEKF's models and why these defaults". The covariance
and the updates run every ``m`` samples; :func:`mekf_batch` loops :func:`mekf_step`, so
batch and step-by-step results are equal bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from steadyaim.geometry._quat import qexp, qmul, qnormalize, qrot

# ---- parameter vector layout -------------------------------------------------------
P_DT = 0  # sample period (s)
P_QG = 1  # gyro white noise PSD (rad²/s)
P_SCALE = 2  # scale/misalignment error (fraction)
P_TAUS = 3  # correlation time of that error's effect (s)
P_QB = 4  # bias random-walk PSD (rad²/s³)
P_B0 = 5  # initial bias std (rad/s)
P_QA = 6  # accelerometer white noise PSD ((m/s²)²/s)
P_TAUW = 7  # leaky-velocity time constant (s)
P_RW = 8  # velocity pseudo-measurement PSD ((m/s)² s)
P_GATE = 9  # NIS (2 dof) above which the velocity update is down-weighted
P_RM = 10  # heading measurement PSD (rad² s)
P_MNORM = 11  # mag norm threshold (fraction of the reference)
P_MDIP = 12  # mag dip threshold (rad)
P_MMAXREJ = 13  # longest magnetic rejection (s)
P_MNEW = 14  # time a steady new field must last to become the reference (s)
P_RESTG = 15  # rest: gyro deviation threshold (rad/s)
P_RESTA = 16  # rest: acc deviation threshold (m/s²)
P_RESTT = 17  # rest: minimum duration (s)
P_RESTTAU = 18  # rest: low-pass time constant (s)
P_RESTRB = 19  # rest: bias measurement PSD (rad²/s)
P_RESTRA = 20  # rest: tilt measurement PSD (rad² s)
P_M = 21  # samples per update (int as float)
P_USEMAG = 22  # 1.0 if a magnetometer is used
P_TILT0 = 23  # initial tilt std (rad)
P_HEAD0 = 24  # initial heading std (rad)
P_BCLIP = 25  # bias clip (rad/s)
P_MREFTAU = 26  # magnetic reference adaptation time constant (s)
P_W0 = 27  # initial leaky-velocity std (m/s)
P_MMINUND = 28  # a field must be consistent this long (s) before it is used again
P_MNEWGYR = 29  # rotation rate (rad/s) above which a steady new field counts as consistent
P_MDISTH = 30  # heading disagreement (rad) beyond what the heading variance explains; 0: off
P_MDISTAU = 31  # low-pass time constant of the heading disagreement (s)
P_HITAU = 32  # memory of the sensor-fixed field offset estimate (s); 0 = no estimate
P_HIDT = 33  # time between the two field samples of one offset equation (s)
P_HIINFO = 34  # information (rad², Σ|I − R|²) needed before the offset is applied
P_MAGBIAS = 35  # 1.0 if the heading update may correct the gyro bias
P_HIEPS = 36  # error of one offset equation without rotation error (fraction of |m|); 0: unweighted
P_HIWALD = 37  # Wald statistic bᵀ Cov(b)⁻¹ b needed to apply the offset; 0 = no test
N_PARAMS = 38

# ---- state vector layout -----------------------------------------------------------
S_Q = 0  # 4
S_B = 4  # 3
S_W = 7  # 2
S_P = 9  # 64 (8 x 8 covariance, row major)
S_ATB = 73  # 9: accumulated Φ_θb (3 x 3)
S_AWT = 82  # 6: accumulated Φ_wθ (2 x 3)
S_QTH = 88  # accumulated attitude process variance
S_CNT = 89  # samples since the last update
S_GLP = 90  # 3: low-passed gyro
S_ALP = 93  # 3: low-passed acc
S_REST_T = 96  # time steady
S_REST = 97  # 1.0 at rest
S_MAG = 98  # 3: last valid magnetometer sample
S_MAG_NEW = 101  # 1.0 if a valid mag sample arrived since the last update
S_REFN = 102  # reference field norm
S_REFD = 103  # reference dip (rad)
S_REFOK = 104  # 1.0 once a reference exists
S_DIST_T = 105  # time the field has been rejected
S_CANDN = 106  # candidate norm
S_CANDD = 107  # candidate dip
S_CAND_T = 108  # time the candidate has been steady
S_MAGDIST = 109  # 1.0 if the last mag sample was rejected as disturbed
S_HEADOK = 110  # 1.0 once the heading was set from the magnetometer
S_INIT = 111  # 1.0 once initialised
S_GLAST = 112  # 3: last valid gyro (for dropouts)
S_ACC_N = 115  # valid accelerometer samples since the last update
S_ACCDIST = 116  # 1.0 if the last velocity update was down-weighted
S_MAGUSED = 117  # 1.0 if the last heading update used the magnetometer
S_NIS = 118  # last velocity NIS
S_GOOD = 119  # 1.0 if the last sample had a valid gyro
S_UND_T = 120  # time the field has been consistent (norm, dip and heading)
S_DIS_LP = 121  # low-passed heading disagreement, magnetometer minus estimate (rad)
S_REACQ = 122  # 1.0 after adopting a field, until the heading agrees with it again
S_HIQ = 123  # 4: attitude at the offset anchor
S_HIM = 127  # 3: raw field at the offset anchor
S_HIT = 130  # time since the anchor (s); < 0 before the first anchor
S_HIA = 131  # 9: normal matrix of the offset equations (forgetting)
S_HIR = 140  # 3: right-hand side of the offset equations
S_HIB = 143  # 3: the sensor-fixed field offset (hard iron, e.g. an attached magnet)
S_HIOK = 146  # 1.0 while the offset is determined well enough to apply
S_SCRATCH = 147  # 9: scratch for the one-sample entry point (no meaning between calls)
S_HIYY = 156  # sum of the squared right-hand sides of the offset equations (forgetting)
S_HIN = 157  # number of offset equations (forgetting)
S_HISIG = 158  # 1.0 while the determined offset is significant (Wald test)
S_WORK = 159  # 144: workspace of the update (F, F P, gain, row, dx; no meaning between calls)
N_STATE = 303

NX = 8


@njit(cache=True, inline="always")
def _rotmat(q0, q1, q2, q3, C):
    C[0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    C[1] = 2.0 * (q1 * q2 - q0 * q3)
    C[2] = 2.0 * (q1 * q3 + q0 * q2)
    C[3] = 2.0 * (q1 * q2 + q0 * q3)
    C[4] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    C[5] = 2.0 * (q2 * q3 - q0 * q1)
    C[6] = 2.0 * (q1 * q3 - q0 * q2)
    C[7] = 2.0 * (q2 * q3 + q0 * q1)
    C[8] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)


@njit(cache=True, inline="always")
def _set_unit_q(s, q):
    """``s[0:4]`` = the 4-tuple ``q`` normalised."""
    s[0], s[1], s[2], s[3] = qnormalize(q[0], q[1], q[2], q[3])


@njit(cache=True, inline="always")
def _apply_rot_left(s, dx, dy, dz):
    """q ← exp(δθ) ⊗ q (global-frame correction)."""
    e0, e1, e2, e3 = qexp(dx, dy, dz)
    _set_unit_q(s, qmul(e0, e1, e2, e3, s[0], s[1], s[2], s[3]))


@njit(cache=True, inline="always")
def _scalar_update(s, dx, idx, z, R, mask):
    """Joseph-form update of the error state with one component ``idx`` measured:
    innovation ``z − dx[idx]``, variance ``R``; the gain is zeroed for the states whose
    bit is 0 in the integer ``mask`` (those states are not corrected by this
    measurement). Works in place on the covariance in ``s``."""
    P = s[S_P:S_P + NX * NX]
    S = P[idx * NX + idx] + R
    if not (S > 0.0):
        return
    K = s[S_WORK + 128:S_WORK + 136]
    row = s[S_WORK + 136:S_WORK + 144]
    for i in range(NX):
        K[i] = P[i * NX + idx] / S if (mask >> i) & 1 else 0.0
        row[i] = P[idx * NX + i]
    nu = z - dx[idx]
    for i in range(NX):
        dx[i] += K[i] * nu
    for i in range(NX):
        for j in range(i, NX):
            v = P[i * NX + j] - K[i] * row[j] - row[i] * K[j] + S * K[i] * K[j]
            P[i * NX + j] = v
            P[j * NX + i] = v


@njit(cache=True, inline="always")
def dip_norm(s, mx, my, mz):
    ex, ey, ez = qrot(s[0], s[1], s[2], s[3], mx, my, mz)
    n = math.sqrt(ex * ex + ey * ey + ez * ez)
    return ex, ey, ez, n, math.asin(max(-1.0, min(1.0, ez / n)))


@njit(cache=True, inline="always")
def _new_mag_ref(s, n, dip):
    """The field's norm ``n`` and dip become the magnetic reference (and the candidate)."""
    s[S_REFN] = n
    s[S_REFD] = dip
    s[S_REFOK] = 1.0
    s[S_CANDN] = n
    s[S_CANDD] = dip


@njit(cache=True, inline="always")
def _first_heading(s, p, mx, my, mz):
    """Turn the estimate about the vertical so the field points North; the field's
    norm and dip become the reference."""
    ex, ey, ez, n, dip = dip_norm(s, mx, my, mz)
    if n > 0.0 and math.sqrt(ex * ex + ey * ey) > 1e-3 * n:
        _apply_rot_left(s, 0.0, 0.0, math.atan2(ex, ey))
        s[S_HEADOK] = 1.0
        _new_mag_ref(s, n, dip)
        s[S_UND_T] = p[P_MMINUND]  # the first field is the reference: consistent


@njit(cache=True)
def mekf_init(s, p, ax, ay, az):
    """Initial state from one accelerometer sample: tilt from the specific force,
    heading zero (set later from the first magnetometer sample if one is used)."""
    n = math.sqrt(ax * ax + ay * ay + az * az)
    fx, fy, fz = ax / n, ay / n, az / n
    # minimal rotation taking f (sensor) to e_z (ENU): axis f × e_z
    cx, cy = fy, -fx
    c = fz
    sn = math.sqrt(cx * cx + cy * cy)
    if sn < 1e-12:
        q = (1.0, 0.0, 0.0, 0.0) if c > 0 else (0.0, 1.0, 0.0, 0.0)
    else:
        ang = math.atan2(sn, c)
        q = qexp(cx / sn * ang, cy / sn * ang, 0.0)
    s[0], s[1], s[2], s[3] = q
    for i in range(S_B, N_STATE):
        s[i] = 0.0
    P = s[S_P:S_P + NX * NX]
    t0 = p[P_TILT0] ** 2
    P[0] = t0
    P[1 * NX + 1] = t0
    P[2 * NX + 2] = p[P_HEAD0] ** 2 if p[P_USEMAG] > 0.5 else 1e-6
    b0 = p[P_B0] ** 2
    for i in range(3, 6):
        P[i * NX + i] = b0
    w0 = p[P_W0] ** 2
    P[6 * NX + 6] = w0
    P[7 * NX + 7] = w0
    s[S_ALP] = ax
    s[S_ALP + 1] = ay
    s[S_ALP + 2] = az
    s[S_HIT] = -1.0
    s[S_INIT] = 1.0


@njit(cache=True, inline="always")
def _offset_update(s, p, C):
    """Sensor-fixed field offset ``b`` (hard iron: a magnet attached to the sensor)
    from the gyro-propagated attitude alone. Between the anchor sample ``a`` and now,
    ``m − b = Rᵀ (m_a − b)`` with ``Rᵀ = C_nowᵀ C_a``, so ``(I − Rᵀ) b = m − Rᵀ m_a``:
    linear least squares with exponential forgetting (``P_HITAU``); it needs no Earth
    field and no heading, only rotation (each equation adds ``|I − R|²`` of
    information). An equation that a determined offset misses by more than the norm
    threshold means the offset changed: the old equations are forgotten at once. ``C``
    is a 9-element scratch. The offset is applied while the information's weakest
    direction exceeds ``P_HIINFO`` (``S_HIOK``)."""
    t = s[S_HIT]
    mx, my, mz = s[S_MAG], s[S_MAG + 1], s[S_MAG + 2]
    take = t >= p[P_HIDT]
    if take:
        q0, q1, q2, q3 = qmul(s[0], -s[1], -s[2], -s[3],
                              s[S_HIQ], s[S_HIQ + 1], s[S_HIQ + 2], s[S_HIQ + 3])
        _rotmat(q0, q1, q2, q3, C)  # C = Rᵀ = C_nowᵀ C_a
        ax, ay, az = s[S_HIM], s[S_HIM + 1], s[S_HIM + 2]
        y0 = mx - (C[0] * ax + C[1] * ay + C[2] * az)
        y1 = my - (C[3] * ax + C[4] * ay + C[5] * az)
        y2 = mz - (C[6] * ax + C[7] * ay + C[8] * az)
        lam = math.exp(-t / p[P_HITAU])
        # weight: the equation's error is the field noise ε|m| plus the propagated rotation's
        # scale/misalignment error κ φ |m| (φ the rotation between the two samples), so
        # its variance relative to a rotation-free equation is 1 + (κ φ / ε)²
        wgt = 1.0
        if p[P_HIEPS] > 0.0:
            r = p[P_SCALE] * 2.0 * math.acos(min(1.0, abs(q0))) / p[P_HIEPS]
            wgt = 1.0 / (1.0 + r * r)
        for i in range(9):
            C[i] = (1.0 if i % 4 == 0 else 0.0) - C[i]  # M = I − Rᵀ
        # an equation the current offset misses by more than the norm threshold: the
        # offset changed (a magnet attached or removed); forget the old equations
        bx, by, bz = s[S_HIB], s[S_HIB + 1], s[S_HIB + 2]
        e0 = y0 - (C[0] * bx + C[1] * by + C[2] * bz)
        e1 = y1 - (C[3] * bx + C[4] * by + C[5] * bz)
        e2 = y2 - (C[6] * bx + C[7] * by + C[8] * bz)
        if s[S_HIOK] > 0.5 and e0 * e0 + e1 * e1 + e2 * e2 > (p[P_MNORM] * s[S_REFN]) ** 2:
            lam = 0.0
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += C[3 * k + i] * C[3 * k + j]
                s[S_HIA + 3 * i + j] = lam * s[S_HIA + 3 * i + j] + wgt * acc
            s[S_HIR + i] = lam * s[S_HIR + i] + wgt * (C[i] * y0 + C[3 + i] * y1
                                                       + C[6 + i] * y2)
        s[S_HIYY] = lam * s[S_HIYY] + wgt * (y0 * y0 + y1 * y1 + y2 * y2)
        s[S_HIN] = lam * s[S_HIN] + wgt
        A = s[S_HIA:S_HIA + 9]
        c00 = A[4] * A[8] - A[5] * A[7]
        c01 = A[5] * A[6] - A[3] * A[8]
        c02 = A[3] * A[7] - A[4] * A[6]
        det = A[0] * c00 + A[1] * c01 + A[2] * c02
        s[S_HIOK] = 0.0
        s[S_HISIG] = 0.0
        if det > 0.0:
            c11 = A[0] * A[8] - A[2] * A[6]
            c12 = A[1] * A[6] - A[0] * A[7]
            c22 = A[0] * A[4] - A[1] * A[3]
            # the weakest direction: the largest diagonal element of A⁻¹ (cofactor / det)
            if max(c00, c11, c22) / det < 1.0 / p[P_HIINFO]:
                r0, r1, r2 = s[S_HIR], s[S_HIR + 1], s[S_HIR + 2]
                s[S_HIB] = (c00 * r0 + c01 * r1 + c02 * r2) / det
                s[S_HIB + 1] = (c01 * r0 + c11 * r1 + c12 * r2) / det
                s[S_HIB + 2] = (c02 * r0 + c12 * r1 + c22 * r2) / det
                s[S_HIOK] = 1.0
                s[S_HISIG] = 1.0
                if p[P_HIWALD] > 0.0:
                    # significance: Wald statistic bᵀ A b / σ̂² with σ̂² the residual
                    # variance of the (weighted) equations; a rotation error that the
                    # weights do not capture (fast rotation: gyro and magnetometer
                    # timing, scale errors) leaves large residuals and no offset
                    bx, by, bz = s[S_HIB], s[S_HIB + 1], s[S_HIB + 2]
                    btr = bx * r0 + by * r1 + bz * r2  # = bᵀ A b at the solution
                    dof = 3.0 * s[S_HIN] - 3.0
                    rss = max(s[S_HIYY] - btr, 0.0)
                    if dof <= 0.0 or btr * dof <= p[P_HIWALD] * rss:
                        s[S_HISIG] = 0.0
    if t < 0.0 or take:
        for i in range(4):
            s[S_HIQ + i] = s[i]
        s[S_HIM] = mx
        s[S_HIM + 1] = my
        s[S_HIM + 2] = mz
        s[S_HIT] = 0.0


@njit(cache=True, inline="always")
def _field_dev(s, p, mx, my, mz):
    """How far the field's norm and dip are from the reference, in units of their
    thresholds (the larger of the two; below 1 passes the test)."""
    if s[S_REFOK] < 0.5:
        return 0.0
    ex, ey, ez, n, dip = dip_norm(s, mx, my, mz)
    return max(abs(n - s[S_REFN]) / (p[P_MNORM] * s[S_REFN]),
               abs(dip - s[S_REFD]) / p[P_MDIP])


@njit(cache=True, inline="always")
def _mag_consistent(s, p, P, T_eff, n, dip, psi):
    """Disturbance detection for one magnetometer update (VQF's scheme, Laidig & Seel
    2023, plus a heading test): the field is *consistent* when its norm and dip are
    within the thresholds of the learned reference AND its heading agrees with the
    gyro-propagated heading (the low-passed disagreement ``psi`` within ``P_MDISTH``
    plus 3 σ of the heading); it is used once consistent for ``P_MMINUND``. A steady
    *different* field (norm and dip steady while the sensor turns faster than
    ``P_MNEWGYR``, for ``P_MNEW``), or any field after ``P_MMAXREJ`` of rejection,
    becomes the reference; the heading test then waits until the estimate agrees
    with the adopted field. Returns True if the magnetometer may correct the heading."""
    a = min(1.0, T_eff / p[P_MDISTAU])
    s[S_DIS_LP] += a * (psi - s[S_DIS_LP])
    dis = abs(s[S_DIS_LP])
    if s[S_REACQ] > 0.5 and dis < p[P_MDISTH]:
        s[S_REACQ] = 0.0
    head_ok = (p[P_MDISTH] <= 0.0 or s[S_HEADOK] < 0.5 or s[S_REACQ] > 0.5
               or dis < p[P_MDISTH] + 3.0 * math.sqrt(P[2 * NX + 2]))
    field_ok = (abs(n - s[S_REFN]) < p[P_MNORM] * s[S_REFN]
                and abs(dip - s[S_REFD]) < p[P_MDIP])
    ok = False
    if field_ok and head_ok:
        s[S_UND_T] += T_eff
        if s[S_UND_T] >= p[P_MMINUND] - 1e-12:
            ok = True
            s[S_DIST_T] = 0.0
            s[S_CAND_T] = 0.0
            s[S_CANDN] = n
            s[S_CANDD] = dip
            a = min(1.0, T_eff / p[P_MREFTAU])
            s[S_REFN] += a * (n - s[S_REFN])
            s[S_REFD] += a * (dip - s[S_REFD])
    else:
        s[S_UND_T] = 0.0
    if ok:
        return True
    s[S_DIST_T] += T_eff
    if (abs(n - s[S_CANDN]) < p[P_MNORM] * s[S_CANDN]
            and abs(dip - s[S_CANDD]) < p[P_MDIP]):
        wx = s[S_GLP] - s[S_B]
        wy = s[S_GLP + 1] - s[S_B + 1]
        wz = s[S_GLP + 2] - s[S_B + 2]
        if wx * wx + wy * wy + wz * wz >= p[P_MNEWGYR] * p[P_MNEWGYR]:
            s[S_CAND_T] += T_eff
        a = min(1.0, T_eff / p[P_MNEW])
        s[S_CANDN] += a * (n - s[S_CANDN])
        s[S_CANDD] += a * (dip - s[S_CANDD])
    else:
        s[S_CANDN] = n
        s[S_CANDD] = dip
        s[S_CAND_T] = 0.0
    if s[S_CAND_T] >= p[P_MNEW] or s[S_DIST_T] >= p[P_MMAXREJ]:
        # a steady new field (or a rejection lasting too long): adopt it
        s[S_REFN] = n
        s[S_REFD] = dip
        s[S_DIST_T] = 0.0
        s[S_CAND_T] = 0.0
        s[S_UND_T] = p[P_MMINUND]
        s[S_REACQ] = 1.0
        return True
    return False


@njit(cache=True)
def _update(s, p):
    """Covariance propagation over the accumulated interval, then the measurement updates."""
    T = s[S_CNT] * p[P_DT]
    P = s[S_P:S_P + NX * NX]
    if s[S_HIT] >= 0.0:
        s[S_HIT] += T
    # Φ = I + blocks
    F = s[S_WORK:S_WORK + 64].reshape((NX, NX))
    FP = s[S_WORK + 64:S_WORK + 128].reshape((NX, NX))
    for i in range(NX):
        for j in range(NX):
            F[i, j] = 0.0
            FP[i, j] = 0.0
        F[i, i] = 1.0
    for i in range(3):
        for j in range(3):
            F[i, 3 + j] = s[S_ATB + 3 * i + j]
    ew = math.exp(-T / p[P_TAUW])
    F[6, 6] = ew
    F[7, 7] = ew
    for i in range(2):
        for j in range(3):
            F[6 + i, j] = s[S_AWT + 3 * i + j]
    # P ← F P Fᵀ + Q
    for i in range(NX):
        for k in range(NX):
            f = F[i, k]
            if f != 0.0:
                for j in range(NX):
                    FP[i, j] += f * P[k * NX + j]
    for i in range(NX):
        for j in range(i, NX):
            acc = 0.0
            for k in range(NX):
                f = F[j, k]
                if f != 0.0:
                    acc += FP[i, k] * f
            P[i * NX + j] = acc
            P[j * NX + i] = acc
    # the rate-proportional (scale/misalignment) term goes to the inclination only: the
    # heading's gain stays independent of the rotation rate (as VQF's constant tau_mag),
    # so a fast rotation does not make it follow the magnetometer more closely
    qth = s[S_QTH]
    P[0] += qth
    P[1 * NX + 1] += qth
    P[2 * NX + 2] += p[P_QG] * T
    qb = p[P_QB] * T
    for i in range(3, 6):
        P[i * NX + i] += qb
    qa = p[P_QA] * T
    P[6 * NX + 6] += qa
    P[7 * NX + 7] += qa

    dx = s[S_SCRATCH:S_SCRATCH + NX]  # the sample's scratch is free during the update
    for i in range(NX):
        dx[i] = 0.0
    ALL = 0xFF
    NO_HEADING = ALL & ~(1 << 2)
    T_eff = max(T, p[P_DT])

    # ---- leaky-velocity pseudo-measurement (inclination, bias, w; never heading) ----
    s[S_ACCDIST] = 0.0
    if s[S_ACC_N] > 0.0:
        R = p[P_RW] / T_eff
        sxx = P[6 * NX + 6] + R
        syy = P[7 * NX + 7] + R
        sxy = P[6 * NX + 7]
        det = sxx * syy - sxy * sxy
        zx = -s[S_W]
        zy = -s[S_W + 1]
        nis = (syy * zx * zx - 2.0 * sxy * zx * zy + sxx * zy * zy) / det
        s[S_NIS] = nis
        if nis > p[P_GATE]:
            R *= nis / p[P_GATE]  # robust down-weighting of an acceleration disturbance
            s[S_ACCDIST] = 1.0
        _scalar_update(s, dx, 6, zx, R, NO_HEADING)
        _scalar_update(s, dx, 7, zy, R, NO_HEADING)

    # ---- rest: the low-passed gyro measures the bias, the acc the tilt ----
    if s[S_REST] > 0.5:
        Rb = p[P_RESTRB] / T_eff
        for i in range(3):
            _scalar_update(s, dx, 3 + i, s[S_GLP + i] - s[S_B + i], Rb, ALL)
        fx, fy, fz = qrot(s[0], s[1], s[2], s[3], s[S_ALP], s[S_ALP + 1], s[S_ALP + 2])
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        if fn > 0.0:
            _scalar_update(s, dx, 0, fy / fn, p[P_RESTRA] / T_eff, NO_HEADING)
            _scalar_update(s, dx, 1, -fx / fn, p[P_RESTRA] / T_eff, NO_HEADING)

    # ---- magnetometer: heading only, with disturbance rejection ----
    s[S_MAGUSED] = 0.0
    if p[P_USEMAG] > 0.5 and s[S_MAG_NEW] > 0.5:
        s[S_MAG_NEW] = 0.0
        mx, my, mz = s[S_MAG], s[S_MAG + 1], s[S_MAG + 2]
        if p[P_HITAU] > 0.0:
            _offset_update(s, p, s[S_WORK:S_WORK + 9])  # F is free after the propagation
            bx, by, bz = s[S_HIB], s[S_HIB + 1], s[S_HIB + 2]
            if (s[S_HIOK] > 0.5 and s[S_HISIG] > 0.5
                    and bx * bx + by * by + bz * bz > (0.5 * p[P_MNORM] * s[S_REFN]) ** 2
                    and _field_dev(s, p, mx - bx, my - by, mz - bz)
                    <= _field_dev(s, p, mx, my, mz)):
                # an offset that matters (half the norm threshold; a smaller one passes
                # the tests anyway and is mostly estimation noise) and explains the field
                # better than none (a magnet removed again makes the raw field the better
                # one): use the corrected field
                mx -= s[S_HIB]
                my -= s[S_HIB + 1]
                mz -= s[S_HIB + 2]
        ex, ey, ez, n, dip = dip_norm(s, mx, my, mz)
        h = math.sqrt(ex * ex + ey * ey)
        if n > 0.0 and h > 1e-3 * n:
            if s[S_REFOK] < 0.5:
                _new_mag_ref(s, n, dip)
                s[S_UND_T] = p[P_MMINUND]
            psi = math.atan2(ex, ey)  # heading disagreement: field heading in the estimate
            ok = _mag_consistent(s, p, P, T_eff, n, dip, psi)
            s[S_MAGDIST] = 0.0 if ok else 1.0
            if s[S_HEADOK] < 0.5:
                if ok:
                    # first heading: rotate the estimate about the vertical, no filtering
                    _apply_rot_left(s, 0.0, 0.0, psi)
                    s[S_HEADOK] = 1.0
                    s[S_DIS_LP] = 0.0
                    psi = 0.0
                    for j in range(NX):
                        if j != 2:
                            P[2 * NX + j] = 0.0
                            P[j * NX + 2] = 0.0
                    P[2 * NX + 2] = p[P_HEAD0] ** 2
            elif ok:
                # heading and bias only: the magnetometer never corrects the inclination
                _scalar_update(s, dx, 2, psi, p[P_RM] / T_eff,
                               0b00111100 if p[P_MAGBIAS] > 0.5 else 0b00000100)
                s[S_MAGUSED] = 1.0

    # ---- inject the error into the nominal state ----
    _apply_rot_left(s, dx[0], dx[1], dx[2])
    clip = p[P_BCLIP]
    for i in range(3):
        b = s[S_B + i] + dx[3 + i]
        s[S_B + i] = max(-clip, min(clip, b))
    s[S_W] += dx[6]
    s[S_W + 1] += dx[7]

    # reset the accumulators
    for i in range(9):
        s[S_ATB + i] = 0.0
    for i in range(6):
        s[S_AWT + i] = 0.0
    s[S_QTH] = 0.0
    s[S_CNT] = 0.0
    s[S_ACC_N] = 0.0


@njit(cache=True, inline="always")
def mekf_step(s, p, C, gx, gy, gz, ax, ay, az, mx, my, mz):
    """One sample. ``C`` is a 9-element scratch array. NaN gyro = dropout (the last
    valid rate is held, with extra attitude uncertainty); NaN acc = no velocity
    information this sample; NaN mag = no heading information this sample."""
    if _sample(s, p, C, gx, gy, gz, ax, ay, az, mx, my, mz):
        _update(s, p)


@njit(cache=True, inline="always")
def _sample(s, p, C, gx, gy, gz, ax, ay, az, mx, my, mz):
    """The per-sample part of :func:`mekf_step` (strapdown, accumulators, rest detection);
    True when the covariance and measurement update is due."""
    dt = p[P_DT]
    acc_ok = not ((ax != ax) or (ay != ay) or (az != az))
    if s[S_INIT] < 0.5:
        if not acc_ok:
            return False
        mekf_init(s, p, ax, ay, az)
        if p[P_USEMAG] > 0.5 and not ((mx != mx) or (my != my) or (mz != mz)):
            _first_heading(s, p, mx, my, mz)
        # the state now describes this sample's time; its gyro sample covers the
        # interval before it, which the initial attitude already includes
        if not ((gx != gx) or (gy != gy) or (gz != gz)):
            s[S_GLAST] = gx
            s[S_GLAST + 1] = gy
            s[S_GLAST + 2] = gz
        s[S_ALP] = ax
        s[S_ALP + 1] = ay
        s[S_ALP + 2] = az
        return False
    gyr_ok = not ((gx != gx) or (gy != gy) or (gz != gz))
    extra = 0.0
    if gyr_ok:
        s[S_GLAST] = gx
        s[S_GLAST + 1] = gy
        s[S_GLAST + 2] = gz
        s[S_GOOD] = 1.0
    else:
        gx = s[S_GLAST]
        gy = s[S_GLAST + 1]
        gz = s[S_GLAST + 2]
        extra = (gx * gx + gy * gy + gz * gz) * dt  # held rate: up to |ω|·dt wrong per sample
        s[S_GOOD] = 0.0
    wx = gx - s[S_B]
    wy = gy - s[S_B + 1]
    wz = gz - s[S_B + 2]
    # attitude Jacobian accumulation uses the attitude at the start of the sample
    _rotmat(s[0], s[1], s[2], s[3], C)
    for i in range(9):
        s[S_ATB + i] -= C[i] * dt
    w2 = wx * wx + wy * wy + wz * wz
    s[S_QTH] += (p[P_QG] + p[P_SCALE] * p[P_SCALE] * w2 * p[P_TAUS]) * dt + extra
    # strapdown: q ← q ⊗ exp(ω dt)
    e0, e1, e2, e3 = qexp(wx * dt, wy * dt, wz * dt)
    _set_unit_q(s, qmul(s[0], s[1], s[2], s[3], e0, e1, e2, e3))
    # leaky velocity
    ew = 1.0 - dt / p[P_TAUW]
    s[S_W] *= ew
    s[S_W + 1] *= ew
    if acc_ok:
        fx, fy, fz = qrot(s[0], s[1], s[2], s[3], ax, ay, az)
        s[S_W] += fx * dt
        s[S_W + 1] += fy * dt
        # δẇ = −[f]×₁₂ δθ : rows (0, fz, −fy) and (−fz, 0, fx)
        s[S_AWT + 1] += fz * dt
        s[S_AWT + 2] -= fy * dt
        s[S_AWT + 3] -= fz * dt
        s[S_AWT + 5] += fx * dt
        s[S_ACC_N] += 1.0
        # rest detection
        a = dt / p[P_RESTTAU]
        for i in range(3):
            s[S_ALP + i] += a * ((ax, ay, az)[i] - s[S_ALP + i])
        da = ((ax - s[S_ALP]) ** 2 + (ay - s[S_ALP + 1]) ** 2 + (az - s[S_ALP + 2]) ** 2)
        if gyr_ok:
            s[S_GLP] += a * (gx - s[S_GLP])
            s[S_GLP + 1] += a * (gy - s[S_GLP + 1])
            s[S_GLP + 2] += a * (gz - s[S_GLP + 2])
            dg = ((gx - s[S_GLP]) ** 2 + (gy - s[S_GLP + 1]) ** 2 + (gz - s[S_GLP + 2]) ** 2)
            mg = ((s[S_GLP] - s[S_B]) ** 2 + (s[S_GLP + 1] - s[S_B + 1]) ** 2
                  + (s[S_GLP + 2] - s[S_B + 2]) ** 2)
            thg = p[P_RESTG] * p[P_RESTG]
            if dg < thg and mg < thg and da < p[P_RESTA] * p[P_RESTA]:
                s[S_REST_T] += dt
            else:
                s[S_REST_T] = 0.0
        else:
            s[S_REST_T] = 0.0
        s[S_REST] = 1.0 if s[S_REST_T] >= p[P_RESTT] else 0.0
    else:
        s[S_REST_T] = 0.0
        s[S_REST] = 0.0
    if p[P_USEMAG] > 0.5 and not ((mx != mx) or (my != my) or (mz != mz)) and (
            mx != 0.0 or my != 0.0 or mz != 0.0):
        s[S_MAG] = mx
        s[S_MAG + 1] = my
        s[S_MAG + 2] = mz
        s[S_MAG_NEW] = 1.0
    s[S_CNT] += 1.0
    return s[S_CNT] >= p[P_M]


@njit(cache=True, inline="always")
def _write_row(s, i, out, flags, cov, keep_cov):
    """Row ``i`` of a batch's outputs from the state ``s``: the quaternion, the four flags
    and (``keep_cov``) the attitude block of the covariance."""
    out[i, 0] = s[0]
    out[i, 1] = s[1]
    out[i, 2] = s[2]
    out[i, 3] = s[3]
    flags[i, 0] = s[S_REST]
    flags[i, 1] = s[S_MAGDIST]
    flags[i, 2] = s[S_ACCDIST]
    flags[i, 3] = s[S_MAGUSED]
    if keep_cov:
        for a in range(3):
            for b in range(3):
                cov[i, a, b] = s[S_P + a * NX + b]


@njit(cache=True)
def mekf_batch(s, p, gyr, acc, mag, out, flags, cov):
    """Run ``N`` samples. ``out`` (N, 4) q; ``flags`` (N, 4): rest, mag disturbed,
    acc disturbed, mag used; ``cov`` (N, 3, 3) attitude covariance, or a (0, 3, 3)
    array to skip it."""
    C = np.empty(9)
    use_mag = mag.shape[0] == gyr.shape[0]
    keep_cov = cov.shape[0] == gyr.shape[0]
    for i in range(gyr.shape[0]):
        if use_mag:
            mekf_step(s, p, C, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1],
                      acc[i, 2], mag[i, 0], mag[i, 1], mag[i, 2])
        else:
            mekf_step(s, p, C, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1],
                      acc[i, 2], math.nan, math.nan, math.nan)
        _write_row(s, i, out, flags, cov, keep_cov)


#: Per-update record of :func:`mekf_batch_record` (one row per covariance update): the
#: sample index, the nominal state before and after the update (q, b, w), the
#: accumulated transition blocks (Φ_θb, Φ_wθ), the attitude process variance, the
#: interval, and the covariance after the update.
R_I = 0
R_PRIOR = 1  # 9: q, b, w before the update
R_POST = 10  # 9: q, b, w after the update
R_ATB = 19  # 9
R_AWT = 28  # 6
R_QTH = 34
R_T = 35
R_P = 36  # 64: covariance after the update
N_REC = 100


@njit(cache=True)
def mekf_batch_record(s, p, gyr, acc, mag, out, flags, cov, rec):
    """:func:`mekf_batch` (same numbers) that also records every covariance update in
    ``rec`` (rows of ``N_REC``, layout ``R_*``; at least N // P_M + 1 rows) for a
    Rauch-Tung-Striebel pass. Returns the number of rows written."""
    C = np.empty(9)
    use_mag = mag.shape[0] == gyr.shape[0]
    keep_cov = cov.shape[0] == gyr.shape[0]
    k = 0
    for i in range(gyr.shape[0]):
        if use_mag:
            due = _sample(s, p, C, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1],
                          acc[i, 2], mag[i, 0], mag[i, 1], mag[i, 2])
        else:
            due = _sample(s, p, C, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1],
                          acc[i, 2], math.nan, math.nan, math.nan)
        if due:
            r = rec[k]
            r[R_I] = i
            for j in range(9):
                r[R_PRIOR + j] = s[j]
                r[R_ATB + j] = s[S_ATB + j]
            for j in range(6):
                r[R_AWT + j] = s[S_AWT + j]
            r[R_QTH] = s[S_QTH]
            r[R_T] = s[S_CNT] * p[P_DT]
            _update(s, p)
            for j in range(9):
                r[R_POST + j] = s[j]
            for j in range(64):
                r[R_P + j] = s[S_P + j]
            k += 1
        _write_row(s, i, out, flags, cov, keep_cov)
    return k
