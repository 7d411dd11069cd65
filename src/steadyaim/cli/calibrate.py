"""``steadyaim calibrate``: measure the installation error (mount) from a CSV file."""

from __future__ import annotations

import math
import warnings

from steadyaim.cli._common import CLIError, print_json
from steadyaim.cli._inputs import out_file, print_warnings
from steadyaim.conventions import SEQUENCES


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate",
        help="estimate the mount (body -> turntable, eq. 10) from paired attitudes or landmarks",
        description=(
            "Estimate the installation error C_turntable_from_body with a 1-sigma per angle. "
            "--kind paired: columns time, body_yaw, body_pitch, body_roll, turntable_yaw, "
            "turntable_pitch, turntable_roll (degrees). --kind landmarks: columns time, lat, "
            "lon, alt, body_yaw, body_pitch, body_roll, joint_azimuth, joint_pitch, "
            "landmark_lat, landmark_lon, landmark_alt (degrees, metres above MSL). Rows with "
            "an empty or NaN value are skipped and counted."
        ),
    )
    p.add_argument("file", metavar="FILE.csv", help="calibration rows")
    p.add_argument("--kind", required=True, choices=("paired", "landmarks"))
    p.add_argument(
        "--sequence",
        choices=SEQUENCES,
        default="zxy",
        help="Euler sequence of the attitudes in the file and of the mount (default zxy)",
    )
    p.add_argument("--out", metavar="MOUNT.toml", type=out_file,
                   help="write the mount for --mount-file")
    p.add_argument(
        "--joint-pitch-offset",
        action="store_true",
        help="landmarks: also estimate the pitch-encoder zero offset",
    )
    p.add_argument("--no-outlier-rejection", action="store_true", help="use every complete row")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _calibrate(path, fn, table, **kw):
    """``fn(table, **kw)``; a ValueError about the rows names the file."""
    try:
        return fn(table, **kw)
    except ValueError as e:
        msg = str(e)
        raise CLIError(msg if str(path) in msg else f"{path}: {msg}") from None


def run(args) -> int:
    from steadyaim.estimation.mount import CalibrationWarning, calibrate_mount
    from steadyaim.io.mountfile import write_mount_file
    from steadyaim.io.tables import read_calibration_csv

    if args.joint_pitch_offset and args.kind != "landmarks":
        raise CLIError("--joint-pitch-offset goes with --kind landmarks")
    table = read_calibration_csv(args.file, args.kind)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CalibrationWarning)
        res = _calibrate(args.file, calibrate_mount,
            table,
            kind=args.kind,
            sequence=args.sequence,
            degrees=True,
            joint_pitch_offset=args.joint_pitch_offset,
            reject_outliers=not args.no_outlier_rejection,
        )
    for w in caught:
        if not issubclass(w.category, CalibrationWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    if not all(math.isfinite(v) for v in (*res.mount, *res.std, res.residual_rms)):
        raise CLIError(f"{args.file}: calibration produced a non-finite result (degenerate data)")
    out = res.to_dict()
    out["file"] = str(args.file)
    if args.out:
        meta = {"source": f"steadyaim calibrate --kind {args.kind} {args.file}"}
        write_mount_file(args.out, res.to_mount_spec(meta))
        out["mount_file"] = str(args.out)
    print_warnings(res.warnings)
    if args.json:
        print_json(out)
        return 0
    names = ("yaw", "pitch", "roll")
    print(f"mount ({res.sequence}), turntable relative to body:")
    for k, name in enumerate(names):
        print(
            f"  {name:5s} {math.degrees(res.mount[k]):+10.4f} deg  "
            f"± {math.degrees(res.std[k]):.4f} (1 sigma)"
        )
    if res.joint_pitch_offset is not None:
        assert res.joint_pitch_offset_std is not None  # set together with the offset
        print(
            f"  joint pitch offset {math.degrees(res.joint_pitch_offset):+.4f} deg  "
            f"± {math.degrees(res.joint_pitch_offset_std):.4f} (1 sigma)"
        )
    print(
        f"residual RMS {math.degrees(res.residual_rms):.4f} deg; rows: {res.n_rows} given, "
        f"{res.n_used} used, {res.n_outliers} outliers, {res.n_nan} with NaN skipped"
    )
    if res.n_effective < res.n_used - 0.5:
        print(
            f"residuals autocorrelated (lag-1 {res.autocorrelation:.2f}): 1 sigma inflated to "
            f"{res.n_effective:.1f} effective rows"
        )
    if res.outlier_rows:
        shown = ", ".join(str(i) for i in res.outlier_rows[:20])
        more = " ..." if len(res.outlier_rows) > 20 else ""
        print(f"outlier rows (0-based data rows): {shown}{more}")
    if args.out:
        print(f"wrote {args.out}")
    return 0
