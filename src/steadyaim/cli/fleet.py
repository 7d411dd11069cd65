"""``steadyaim fleet PATH... --target LAT,LON,ALT --out DIR``: replay every log of a fleet."""

from __future__ import annotations

import sys

from steadyaim.cli._common import CLIError, add_mount_args, counting_bar, print_json
from steadyaim.cli._inputs import out_dir, out_file, parse_geodetic
from steadyaim.cli.simulate import output_dir
from steadyaim.cli.sweep import add_scheduler_args, check_scheduler_args


def register(sub) -> None:
    p = sub.add_parser(
        "fleet",
        help="replay every flight log under some folders in parallel, one row per log",
        description=(
            "Replay every file under the PATHs (recursively; PX4 ULog, ArduPilot .bin/.tlog, "
            "DJI CSV, detected from the content) against a target and write DIR/fleet.parquet "
            "with one row per log: format, duration, attitude rate, GPS quality, valid rows, "
            "pointing metrics, the error against the log's recorded gimbal where it has one, "
            "and the error of a file that could not be replayed (junk files are rows, never "
            "an abort). Columns: docs/scaling.md."
        ),
    )
    p.add_argument("paths", nargs="+", metavar="PATH", help="log files or directories")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--target", metavar="LAT,LON,ALT",
                   help="one target for every log (deg, deg, m MSL)")
    g.add_argument("--targets", metavar="FILE.csv",
                   help="per-log targets: header file,lat,lon,alt; file = path, path relative "
                   "to a PATH, base name, or * for every other log")
    p.add_argument("--out", metavar="DIR", type=out_dir, required=True,
                   help="output directory")
    add_mount_args(p, mount_angles=True)
    p.add_argument("--filter", choices=("none", "paper", "cv", "adaptive"), default="none",
                   help="Kalman model of the replay's filtered columns (default none)")
    add_scheduler_args(p)
    p.add_argument("--html", metavar="INDEX.html", type=out_file,
                   help="also write each flight's interactive report beside INDEX.html (in "
                   "INDEX_flights/) and an index page linking them")
    p.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from steadyaim.analysis.fleet import run_fleet
    from steadyaim.cli._common import assumed_mount_matrix
    from steadyaim.geometry.rotations import euler_from_matrix
    from steadyaim.io.targets import read_targets

    check_scheduler_args(args)
    target = targets = None
    if args.target is not None:  # "" is an error, not "use --targets"
        target = parse_geodetic(args.target, "--target")
    else:
        targets = read_targets(args.targets)
    L3 = assumed_mount_matrix(args)  # None: no mount given
    mount_zxy = tuple(float(a) for a in euler_from_matrix(np.eye(3) if L3 is None else L3))
    output_dir(args.out)
    html_kw = {}
    if args.html:
        from pathlib import Path

        from steadyaim.report.fleet_html import replay_one_with_report

        index = Path(args.html)
        if index.is_dir():
            raise CLIError(f"--html {args.html}: is a directory; give the index file's name")
        html_kw = {"html_dir": index.with_name(index.stem + "_flights"),
                   "task_fn": replay_one_with_report}
    with counting_bar(not args.json and sys.stderr.isatty(), "fleet", "log") as progress:
        res = run_fleet(args.paths, args.out, target=target, targets=targets, mount=mount_zxy,
                        filter=args.filter, scheduler=args.scheduler, workers=args.workers,
                        progress=progress, **html_kw)
    rows = res.pop("rows")
    if not rows:  # an empty folder (or a typo'd one): say so, not just "0 files"
        print(f"steadyaim: warning: no files under {', '.join(map(str, args.paths))}",
              file=sys.stderr)
    if args.html:
        from steadyaim.report.fleet_html import write_fleet_index

        res["html"] = str(write_fleet_index(rows, args.html))
    res["scheduler"] = args.scheduler
    if args.json:
        print_json(res)
    else:
        print(f"fleet: {res['logs']} files, {res['logs'] - res['failed']} replayed, "
              f"{res['failed']} failed, {res['bytes'] / 1e6:.1f} MB in {res['elapsed_s']:.1f} s "
              f"({res['logs_per_s']:.1f} logs/s, {res['mb_per_s']:.1f} MB/s) on --scheduler "
              f"{args.scheduler}")
        for e in res["errors"]:
            print(f"  {e}", file=sys.stderr)
        print(f"wrote {res['file']}" + (f" and {res['html']}" if args.html else ""))
    return 0
