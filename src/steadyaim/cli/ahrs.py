"""``steadyaim ahrs INPUT``: IMU orientation (the gimbal's own attitude) from raw samples.

INPUT: a BROAD trial (.hdf5/.mat), a CSV (``time``, ``gyr_x..``, ``acc_x..``,
optional ``mag_x..``, optional reference ``ref_qw..``), a PX4 ULog (.ulg:
``sensor_combined`` + magnetometer) or an ArduPilot DataFlash log (.bin: ``IMU`` +
``MAG``). Where a reference exists it prints the total, heading and inclination
RMSE (BROAD scoring; for BROAD only over ``movement`` samples). OUT.csv: ``time``,
``qw qx qy qz`` (wxyz, q_enu_from_sensor), ``roll_deg pitch_deg yaw_deg`` (ENU,
yaw counter-clockwise from East, z-y'-x'') and the flags.
"""

from __future__ import annotations

import csv
import math
import sys
import time

from steadyaim._validate import RATE_HZ_RANGE
from steadyaim.cli._common import CLIError, print_json
from steadyaim.cli._inputs import number, out_file

#: ``--rate`` may differ from the rate of the file's time stamps by at most this factor
#: (a typo by orders of magnitude is refused; a clock slightly off is what --rate is for).
RATE_MISMATCH = 10.0


def register(sub) -> None:
    p = sub.add_parser(
        "ahrs",
        help="IMU orientation (MEKF, Madgwick, Mahony) from a BROAD trial, CSV or flight log",
        description="Estimate the sensor's orientation in ENU (wxyz q_enu_from_sensor) from "
        "gyro, accelerometer and optional magnetometer samples; with a reference in the "
        "input, print total/heading/inclination RMSE as BROAD scores them.",
    )
    p.add_argument("input", metavar="INPUT", help=".hdf5/.mat (BROAD), .csv, .ulg or .bin")
    p.add_argument("--method", choices=("mekf", "mekf_offline", "madgwick", "mahony"),
                   default="mekf", help="estimator (default mekf)")
    p.add_argument("--no-mag", action="store_true",
                   help="ignore the magnetometer (6D: heading free)")
    p.add_argument("--rate", type=number(lo=RATE_HZ_RANGE[0], hi=RATE_HZ_RANGE[1]),
                   metavar="HZ", help="sample rate (default: from the file's time stamps; "
                   f"within {RATE_MISMATCH:g}x of them)")
    p.add_argument("--out", metavar="OUT.csv", type=out_file,
                   help="write the orientation per sample")
    p.add_argument("--plot", metavar="OUT.png", type=out_file,
                   help="plot roll/pitch/yaw (and the errors)")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    import steadyaim.estimation.ahrs as ahrs
    from steadyaim.cli._inputs import call_quietly, print_warnings
    from steadyaim.io.imu import load_imu
    from steadyaim.report.ahrs import euler_deg

    t0 = time.perf_counter()
    # a regular file; what the log parsers print becomes warnings (stdout stays ours)
    rec, chatter = call_quietly(load_imu, args.input, path=args.input, what="input file")
    print_warnings(chatter)
    rate = rec.rate_hz if args.rate is None else args.rate
    file_rate = float(rec.rate_hz)
    if args.rate is not None and math.isfinite(file_rate) and file_rate > 0 and not (
            1.0 / RATE_MISMATCH <= args.rate / file_rate <= RATE_MISMATCH):
        raise CLIError(f"--rate {args.rate:g} Hz: the time stamps of {args.input} say "
                       f"{file_rate:.4g} Hz (more than {RATE_MISMATCH:g}x apart)")
    mag = None if args.no_mag else rec.mag
    dt = np.diff(rec.time)
    notes = list(rec.warnings)
    if dt.size and np.std(dt) > 0.2 * np.median(dt):
        notes.append(f"irregular sampling (dt std {np.std(dt) * 1e3:.2f} ms, median "
                     f"{np.median(dt) * 1e3:.2f} ms): the filter assumes {rate:.4g} Hz")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the notes carry them
        try:
            res = ahrs.run(rec.gyr, rec.acc, mag, rate_hz=rate, method=args.method)
        except ValueError as e:
            raise CLIError(f"{args.input}: {e}") from None
    notes += res.warnings
    elapsed = time.perf_counter() - t0
    summary = {
        "input": args.input, "source": rec.source, "method": args.method,
        "samples": len(res), "rate_hz": rate, "duration_s": float(rec.time[-1] - rec.time[0]),
        "magnetometer": (mag is not None) and not res.heading_free,
        "heading_free": res.heading_free, "sensor_frame": rec.frame,
        "rest_fraction": float(res.rest.mean()),
        "mag_disturbed_fraction": float(res.mag_disturbed.mean()),
        "final_q_wxyz": res.q[-1], "seconds": elapsed, "warnings": notes,
    }
    if rec.ref_q is not None:
        mask = np.all(np.isfinite(rec.ref_q), axis=1)
        if rec.movement is not None:
            mask &= rec.movement
        if mask.any():
            try:
                scores = ahrs.broad_rmse(res.q, np.where(np.isfinite(rec.ref_q), rec.ref_q,
                                                         1.0), mask,
                                         heading_free=res.heading_free)
            except ValueError as e:
                raise CLIError(f"{args.input}: reference {rec.ref_name}: {e}") from None
            summary["reference"] = rec.ref_name
            summary["scored_samples"] = int(mask.sum())
            summary.update(scores)
            if res.heading_free:
                notes.append("6D: a constant heading offset was removed before scoring")
            elif rec.movement is None:
                notes.append("the reference heading is the autopilot's (true North); ours is "
                             "magnetic North: the heading RMSE includes the declination")
    if args.out:
        _write_csv(args.out, rec.time, res)
    if args.plot:
        from steadyaim.report.ahrs import plot_orientation

        try:
            plot_orientation(args.plot, rec, res, summary)
        except OSError as e:
            raise CLIError(f"{args.plot}: cannot write: {e.strerror or e}") from None
    if args.json:
        print_json(summary)
        return 0
    print(f"{rec.source}: {len(res)} samples at {rate:.4g} Hz, method {args.method}"
          f"{' (6D, heading free)' if res.heading_free else ''}")
    if "total_rmse_deg" in summary:
        print(f"vs {summary['reference']} ({summary['scored_samples']} samples): total "
              f"{summary['total_rmse_deg']:.3f} deg, heading {summary['heading_rmse_deg']:.3f} "
              f"deg, inclination {summary['inclination_rmse_deg']:.3f} deg (RMSE)")
    else:
        print("no reference orientation in the input: nothing to score")
    r, pch, y = euler_deg(res.q[-1:])[0]
    print(f"final roll {r:.2f} deg, pitch {pch:.2f} deg, yaw {y:.2f} deg (ENU)")
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    return 0


def _write_csv(path, t, res) -> None:
    from steadyaim.io.files import open_output
    from steadyaim.report.ahrs import euler_deg

    eul = euler_deg(res.q)
    try:
        f = open_output(path, "w", "--out", newline="")
    except OSError as e:
        raise CLIError(f"{path}: cannot write: {e.strerror}") from None
    with f:
        w = csv.writer(f)
        w.writerow(["time", "qw", "qx", "qy", "qz", "roll_deg", "pitch_deg", "yaw_deg", "rest",
                    "mag_disturbed", "acc_disturbed"])
        for i in range(len(res)):
            w.writerow([f"{t[i]:.6f}", *(f"{v:.9f}" for v in res.q[i]),
                        *(f"{v:.4f}" for v in eul[i]), int(res.rest[i]),
                        int(res.mag_disturbed[i]), int(res.acc_disturbed[i])])
