"""Figure for docs/ahrs.md, "Fast motion": what loses on BROAD's fast translation trial.

    PYTHONPATH=src python benchmarks/ahrs_fast_motion_figure.py [--data DIR] [--out PNG]

Runs the MEKF step by step on trial 15 (fast translation A) twice: with the heading update
allowed to correct the gyro bias (``mag_corrects_bias=1``, the previous design) and with it
correcting the heading only (``0``, VQF's design), plus VQF 2.1 online; plots the heading and
inclination error and the gyro bias estimates against time, and prints the RMSEs and the
share of velocity updates that the acceleration gate down-weighted.

    PYTHONPATH=src python benchmarks/ahrs_fast_motion_figure.py --rotation [--out PNG]

Trial 07 (fast rotation B, up to 600 °/s): the MEKF with the attached-magnet offset
estimate as before issue 26's second round (every equation weighted alike, no significance
test), with the defaults (equations weighted by their rotation's scale-factor error, the
offset applied only when significant), and VQF 2.1 online: heading error, the estimated
sensor-fixed offset's norm (thick where it is applied) and the rotation rate
(``docs/figures/ahrs_fast_rotation.png``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import steadyaim.ahrs as sa
from steadyaim.io.imu import load_broad

ROOT = Path(__file__).resolve().parents[1]
TRIAL = "15_undisturbed_fast_translation_A.hdf5"
ROT_TRIAL = "07_undisturbed_fast_rotation_B.hdf5"


def _run(t, **ov):
    f = sa.AhrsFilter(rate_hz=t.rate_hz, **ov)
    q = np.empty((t.n, 4))
    b = np.empty((t.n, 3))
    for i in range(t.n):
        q[i] = f.step(t.gyr[i], t.acc[i], t.mag[i])
        b[i] = f.bias
    acc_dist = sa.run(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, **ov).acc_disturbed.mean()
    return q, b, acc_dist


def _run_offset(t, **ov):
    """Step by step: q, the sensor-fixed offset estimate's norm, and whether it is applied
    (determined, significant and larger than half the norm threshold)."""
    from steadyaim.estimation.ahrs import _mekf

    f = sa.AhrsFilter(rate_hz=t.rate_hz, **ov)
    q = np.empty((t.n, 4))
    b = np.empty(t.n)
    used = np.zeros(t.n, dtype=bool)
    for i in range(t.n):
        q[i] = f.step(t.gyr[i], t.acc[i], t.mag[i])
        s = f._s
        b[i] = np.linalg.norm(s[_mekf.S_HIB:_mekf.S_HIB + 3])
        used[i] = (s[_mekf.S_HIOK] > 0.5 and s[_mekf.S_HISIG] > 0.5
                   and b[i] > 0.5 * f.params.mag_norm_th * s[_mekf.S_REFN])
    return q, b, used


def rotation_figure(data: Path, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import vqf

    t = load_broad(data / ROT_TRIAL)
    time = np.arange(t.n) / t.rate_hz
    runs = {"mekf, offset equations unweighted, no significance test":
            _run_offset(t, mag_offset_noise=0.0, mag_offset_significance=0.0),
            "mekf (defaults)": _run_offset(t)}
    v = vqf.VQF(1.0 / t.rate_hz).updateBatch(t.gyr, t.acc, t.mag)["quat9D"]
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for (name, (q, b, used)), c in zip(list(runs.items()) + [("VQF 2.1 online",
                                                              (v, None, None))],
                                       ("C3", "C0", "C7")):
        e = sa.error_quaternion(q, t.opt_quat)
        head = np.rad2deg(2.0 * np.arctan(e[:, 3] / e[:, 0]))
        r = sa.broad_rmse(q, t.opt_quat, t.movement)
        lab = (f"{name}: total {r['total_rmse_deg']:.2f}°, heading {r['heading_rmse_deg']:.2f}°,"
               f" inclination {r['inclination_rmse_deg']:.2f}°")
        print(lab)
        ax[0].plot(time, head, c, lw=0.8, label=lab)
        if b is not None:
            ax[1].plot(time, b, c, lw=0.6)
            ax[1].plot(time, np.where(used, b, np.nan), c, lw=2.5)
            print(f"  offset applied on {100 * used[t.movement].mean():.1f} % of the scored "
                  f"samples, largest {b.max():.2f} µT")
    ax[2].plot(time, np.rad2deg(np.linalg.norm(t.gyr, axis=1)), "0.3", lw=0.5)
    mv = np.where(t.movement, 1.0, np.nan)
    lo, hi = ax[0].get_ylim()
    ax[0].fill_between(time, lo, hi * mv, color="0.92", lw=0, zorder=0)
    ax[0].set_ylabel("heading error (°)")
    ax[1].set_ylabel("|sensor-fixed offset| (µT)\nthick: applied")
    ax[2].set_ylabel("|ω| (°/s)")
    ax[2].set_xlabel("time (s); grey: scored movement")
    ax[0].legend(fontsize=7, loc="lower left")
    ax[0].set_title("BROAD 07 (fast rotation B): a spurious magnet offset turned the heading")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import vqf

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT / "../shared/data/imu/broad"))
    ap.add_argument("--out")
    ap.add_argument("--rotation", action="store_true",
                    help="trial 07's figure (the attached-magnet offset on fast rotation)")
    args = ap.parse_args(argv)
    if args.rotation:
        rotation_figure(Path(args.data),
                        Path(args.out or ROOT / "docs/figures/ahrs_fast_rotation.png"))
        return 0
    args.out = args.out or str(ROOT / "docs/figures/ahrs_fast_motion.png")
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
