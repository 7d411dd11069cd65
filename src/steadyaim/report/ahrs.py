"""Figures of ``steadyaim ahrs``: the estimated orientation beside its reference."""

from __future__ import annotations

import numpy as np


def euler_deg(q: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw in degrees (z-y'-x'' of wxyz q_enu_from_sensor; yaw
    counter-clockwise from East); NaN rows for non-finite quaternions."""
    from scipy.spatial.transform import Rotation

    good = np.all(np.isfinite(q), axis=1)
    out = np.full((len(q), 3), np.nan)
    if good.any():
        r = Rotation.from_quat(np.column_stack([q[good, 1:], q[good, :1]]))
        out[good] = r.as_euler("ZYX", degrees=True)[:, ::-1]
    return out


def plot_orientation(path, rec, res, summary) -> None:
    """Roll/pitch/yaw of the estimate (and of the reference) and the heading and
    inclination errors over time, written to ``path`` (PNG)."""
    from steadyaim.estimation import ahrs
    from steadyaim.report._figures import pyplot, save_figure

    plt = pyplot()

    t = rec.time - rec.time[0]
    eul = euler_deg(res.q)
    has_ref = rec.ref_q is not None
    fig, axes = plt.subplots(4 if has_ref else 3, 1, sharex=True, figsize=(10, 9))
    ref = euler_deg(rec.ref_q) if has_ref else None
    for k, name in enumerate(("roll", "pitch", "yaw")):
        ax = axes[k]
        ax.plot(t, eul[:, k], lw=0.8, label=f"{summary['method']}")
        if ref is not None:  # has_ref
            ax.plot(t, ref[:, k], lw=0.8, ls="--", label=rec.ref_name)
        ax.set_ylabel(f"{name} (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    if has_ref:
        tot, head, incl = ahrs.error_angles(ahrs.error_quaternion(res.q, rec.ref_q))
        ax = axes[3]
        ax.plot(t, np.rad2deg(head), lw=0.7, label="heading error")
        ax.plot(t, np.rad2deg(incl), lw=0.7, label="inclination error")
        ax.set_ylabel("error (deg)")
        ax.set_ylim(0, max(1.0, float(np.nanpercentile(np.rad2deg(tot), 99)) * 1.2))
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    title = f"{rec.source}: {summary['method']}"
    if "total_rmse_deg" in summary:
        title += (f" — RMSE total {summary['total_rmse_deg']:.2f}°, heading "
                  f"{summary['heading_rmse_deg']:.2f}°, "
                  f"incl. {summary['inclination_rmse_deg']:.2f}°")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, 110)
