"""Offline MEKF: a forward and a backward pass fused by their covariances.

The backward pass is the same kernel run on the time-reversed recording (gyro
negated and shifted by one sample, so that each backward output is aligned with the
forward one), started from the forward pass's final orientation and bias. For each
sample the two orientations are fused in the global frame,
``q = exp(P_f (P_f + P_b)⁻¹ · log(q_b ⊗ q_f⁻¹)) ⊗ q_f``, the two-filter smoother
for small errors.
"""

from __future__ import annotations

import numpy as np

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


def smooth(gyr, acc, mag=None, *, rate_hz: float, params=None, **overrides) -> AhrsResult:
    """Two-filter smoothed MEKF estimate of a whole recording (see module docstring).
    ``params=None`` or a dict start from :data:`OFFLINE_DEFAULTS` over MekfParams'
    defaults; a MekfParams object is used as given."""
    gyr, acc, mag, notes = check_inputs(gyr, acc, mag, rate_hz=rate_hz)
    use_mag = mag is not None and mag_usable(mag)  # check_inputs noted an unusable one
    if params is None:
        params = MekfParams().replace(**OFFLINE_DEFAULTS)
    elif isinstance(params, dict):
        params = {**OFFLINE_DEFAULTS, **params}
    fw = AhrsFilter("mekf", rate_hz=rate_hz, params=params, use_mag=use_mag, **overrides)
    rf = fw._run(gyr, acc, mag if use_mag else None, True, [])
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
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    Ps = Pf - K @ Pf
    return AhrsResult(
        q=q, heading_free=rf.heading_free, rest=rf.rest | rb.rest[::-1],
        mag_disturbed=rf.mag_disturbed & rb.mag_disturbed[::-1],
        acc_disturbed=rf.acc_disturbed | rb.acc_disturbed[::-1],
        mag_used=rf.mag_used | rb.mag_used[::-1], attitude_cov=Ps, method="mekf_offline",
        warnings=notes + rf.warnings,
    )
