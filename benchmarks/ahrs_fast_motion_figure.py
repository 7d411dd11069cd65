"""Figure for docs/ahrs.md, "Fast motion": what loses on BROAD's fast translation trial.

    PYTHONPATH=src python benchmarks/ahrs_fast_motion_figure.py [--data DIR] [--out PNG]

Runs the MEKF step by step on trial 15 (fast translation A) twice: with the heading update
allowed to correct the gyro bias (``mag_corrects_bias=1``, the previous design) and with it
correcting the heading only (``0``, VQF's design), plus VQF 2.1 online; plots the heading and
inclination error and the gyro bias estimates against time, and prints the RMSEs and the
share of velocity updates that the acceleration gate down-weighted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import steadyaim.ahrs as sa
from steadyaim.io.imu import load_broad

ROOT = Path(__file__).resolve().parents[1]
TRIAL = "15_undisturbed_fast_translation_A.hdf5"


def _run(t, **ov):
    f = sa.AhrsFilter(rate_hz=t.rate_hz, **ov)
    q = np.empty((t.n, 4))
    b = np.empty((t.n, 3))
    for i in range(t.n):
        q[i] = f.step(t.gyr[i], t.acc[i], t.mag[i])
        b[i] = f.bias
    acc_dist = sa.run(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, **ov).acc_disturbed.mean()
    return q, b, acc_dist


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import vqf

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT / "../shared/data/imu/broad"))
    ap.add_argument("--out", default=str(ROOT / "docs/figures/ahrs_fast_motion.png"))
    args = ap.parse_args(argv)
    t = load_broad(Path(args.data) / TRIAL)
    time = np.arange(t.n) / t.rate_hz
    runs = {"mekf, heading update corrects the bias": _run(t, mag_corrects_bias=1.0),
            "mekf, heading update corrects the heading only": _run(t, mag_corrects_bias=0.0)}
    v = vqf.VQF(1.0 / t.rate_hz).updateBatch(t.gyr, t.acc, t.mag)
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    series = [(k, q, b) for k, (q, b, _) in runs.items()] + [("VQF 2.1 online", v["quat9D"],
                                                              v["bias"])]
    for (name, q, b), c in zip(series, ("C3", "C0", "C7")):
        _, head, incl = sa.error_angles(sa.error_quaternion(q, t.opt_quat))
        r = sa.broad_rmse(q, t.opt_quat, t.movement)
        lab = (f"{name}: total {r['total_rmse_deg']:.2f}°, heading {r['heading_rmse_deg']:.2f}°,"
               f" inclination {r['inclination_rmse_deg']:.2f}°")
        print(lab)
        ax[0].plot(time, np.rad2deg(head), c, lw=0.8, label=lab)
        ax[1].plot(time, np.rad2deg(incl), c, lw=0.8)
        ax[2].plot(time, np.rad2deg(b[:, 2]), c, lw=1.0)
        ax[2].plot(time, np.rad2deg(b[:, 0]), c, lw=0.6, ls="--")
    for k, (_, _, a) in runs.items():
        print(f"{k}: velocity updates down-weighted by the acceleration gate: {100 * a:.2f} %")
    mv = np.where(t.movement, 1.0, np.nan)
    for a in ax[:2]:
        a.fill_between(time, 0, np.nanmax(a.get_ylim()) * mv, color="0.92", lw=0, zorder=0)
    ax[0].set_ylabel("heading error (°)")
    ax[1].set_ylabel("inclination error (°)")
    ax[2].set_ylabel("gyro bias z (—), x (--) (°/s)")
    ax[2].set_xlabel("time (s); grey: scored movement")
    ax[0].legend(fontsize=7, loc="upper left")
    ax[0].set_title("BROAD 15 (fast translation A): the bias learned from the heading loses")
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
