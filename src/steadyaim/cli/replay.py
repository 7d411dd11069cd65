"""``steadyaim replay LOG --target LAT,LON,ALT``: turntable angles over a real flight."""

from __future__ import annotations

import sys
import time

from steadyaim.cli._common import CLIError, add_mount_args, print_json, resolve_mount_args
from steadyaim.cli._inputs import check_option, out_file, parse_geodetic


def register(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="turntable azimuth/pitch that keep a ground point in view over a flight log",
        description="Replay a flight log (PX4 ULog, ArduPilot .bin/.log/.tlog, DJI CSV): the "
        "turntable "
        "azimuth and pitch (degrees) that point at the target at every attitude sample, raw "
        "and Kalman-filtered.",
    )
    p.add_argument("log", metavar="LOG", help="flight log file")
    p.add_argument(
        "--target",
        metavar="LAT,LON,ALT",
        help="target (deg, deg, m in the log's altitude datum: MSL), or 'gimbal' to use "
        "the ground points the logged gimbal looked at (DJI)",
    )
    p.add_argument(
        "--position",
        metavar="LAT,LON,ALT",
        help="fixed platform position for a log without GPS (bench logs)",
    )
    add_mount_args(p)
    p.add_argument(
        "--filter",
        choices=("none", "paper", "cv", "adaptive"),
        default="none",
        help="Kalman model for the filtered columns (default none)",
    )
    p.add_argument(
        "--ground-alt",
        type=float,
        metavar="M",
        help="ground altitude for --target gimbal (default: the takeoff altitude)",
    )
    p.add_argument("--out", metavar="OUT.csv", type=out_file, help="write every sample as CSV")
    p.add_argument("--plot", metavar="OUT.png", type=out_file,
                   help="plot angles over time and the track")
    p.add_argument("--html", metavar="REPORT.html", type=out_file,
                   help="write an interactive, self-contained report (works offline)")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument(
        "--attitude-std", metavar="YAW,PITCH,ROLL",
        help="1-sigma error of the log's attitude, degrees (a log has no covariance): report "
             "the per-row 1-sigma pointing uncertainty of the unfiltered command (with the "
             "--mount-file's std, --position-std, --latency-std)")
    p.add_argument("--position-std", metavar="E,N,U",
                   help="1-sigma own-position error, m (at each row's range to the target)")
    p.add_argument("--latency-std", metavar="MS", type=float,
                   help="1-sigma of the attitude's uncompensated latency, ms (default 0)")
    add_mavlink_args(p)
    p.set_defaults(func=run)


def _mount(args):
    """``(spec, C_turntable_from_body, angles)`` from ``--mount-file`` (read here, once:
    ``spec`` is its record, ``angles`` None) or ``--mount`` (``spec`` None, ``angles`` its
    zxy angles in radians, zero without the option)."""
    import numpy as np

    from steadyaim.geometry.rotations import mount_matrix

    if args.mount_file is not None:  # "" too: an empty path is an error
        from steadyaim.io.mountfile import load_mount_file

        spec = load_mount_file(args.mount_file)
        return spec, mount_matrix(spec.angles, sequence=spec.sequence), None
    angles, _ = resolve_mount_args(args, "zxy")
    rad = np.deg2rad(np.asarray(angles, dtype=float))
    return None, mount_matrix(rad, sequence="zxy"), rad


def _uncertainty_options(args, spec, angles):
    """Parsed --attitude-std / --position-std / --latency-std and the mount as
    :func:`~steadyaim.analysis.uncertainty.replay_uncertainty` takes it, or None."""
    if not (args.attitude_std or args.position_std or args.latency_std is not None):
        return None
    from steadyaim.analysis.uncertainty import uncertainty_mount
    from steadyaim.cli._inputs import parse_std_triple

    if not args.attitude_std:
        raise CLIError("--position-std and --latency-std go with --attitude-std YAW,PITCH,ROLL")
    out = {key: None if getattr(args, key) is None else parse_std_triple(getattr(args, key), opt)
           for opt, key in (("--attitude-std", "attitude_std"), ("--position-std", "position_std"))}
    out["latency_std"] = check_option(args.latency_std, "--latency-std", lo=0, hi=1000,
                                      unit="ms") or 0.0
    if spec is None:
        out["mount"], out["mount_std"] = angles, None
        return out
    try:
        out["mount"], out["mount_std"] = uncertainty_mount(spec)
    except ValueError as e:
        raise CLIError(f"--attitude-std with {args.mount_file}: {e}") from None
    return out


def add_mavlink_args(p) -> None:
    """``--mavlink URL [--speed X] [--loop]``: play the flight as a MAVLink vehicle."""
    g = p.add_argument_group("MAVLink vehicle (see docs/live.md)")
    g.add_argument("--mavlink", metavar="URL",
                   help="play the flight out as a MAVLink vehicle on URL (e.g. "
                   "udpout:127.0.0.1:14550) at its recorded timing, instead of the analysis")
    from steadyaim._validate import SPEED_RANGE, SYSID_RANGE
    from steadyaim.cli._inputs import integer, number

    g.add_argument("--speed", type=number(lo=SPEED_RANGE[0], hi=SPEED_RANGE[1]), default=1.0,
                   metavar="X", help="with --mavlink: play X times faster (default 1; "
                   f"{SPEED_RANGE[0]:g}..{SPEED_RANGE[1]:g})")
    g.add_argument("--loop", action="store_true", help="with --mavlink: start over at the end")
    g.add_argument("--sysid", type=integer(lo=SYSID_RANGE[0], hi=SYSID_RANGE[1]), default=1,
                   help="with --mavlink: system id, 1..255 (default 1)")


def play_mavlink(player, args) -> int:
    """Run a :class:`steadyaim.live.vehicle.VehiclePlayer` per the ``--mavlink`` options."""
    import signal

    import numpy as np

    from ..io.mavlink import Link, LinkError
    from ..live.vehicle import play
    from ._inputs import check_link_options

    check_link_options([("--mavlink", args.mavlink)])
    if not (args.speed > 0 and np.isfinite(args.speed)):
        raise CLIError(f"--speed must be > 0; got {args.speed:g}")
    try:  # refused, unbindable, not a serial port: an error before anything is played
        link = Link(args.mavlink, "vehicle")
    except LinkError as e:
        raise CLIError(f"--mavlink {args.mavlink}: {e.reason}") from None
    stop = []
    old = {s: signal.signal(s, lambda *_: stop.append(1)) for s in
           (signal.SIGINT, signal.SIGTERM)}
    stats: dict = {}
    t0 = time.monotonic()
    try:
        if not args.json:
            print(f"steadyaim: playing {player.duration:.1f} s as MAVLink system "
                  f"{player.sysid} on {args.mavlink} (speed {args.speed:g}"
                  f"{', loop' if args.loop else ''})", file=sys.stderr)
        n = play(player, link, speed=args.speed, loop=args.loop,
                 should_stop=lambda: bool(stop), stats=stats)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    dropped = stats.get("tx_dropped", 0)
    if args.json:
        print_json({"mavlink": args.mavlink, "sysid": player.sysid, "speed": args.speed,
                    "loop": bool(args.loop), "duration_s": float(player.duration),
                    "wall_time_s": time.monotonic() - t0, "messages_sent": n,
                    "messages_dropped": dropped, "stopped": bool(stop)})
    else:
        print(f"steadyaim: sent {n} messages"
              + (f" ({dropped} dropped: the link was down)" if dropped else ""), file=sys.stderr)
    return 0


def run(args) -> int:
    import numpy as np

    from steadyaim.analysis.replay import gimbal_look_points, replay, replay_warnings
    from steadyaim.cli.info import finite_json, load_with_progress
    from steadyaim.io.mountfile import pitch_encoder_zero_deg

    if args.mavlink:
        from ..live.vehicle import player_from_log
        from ._inputs import check_link_options

        check_link_options([("--mavlink", args.mavlink)])  # before the log is read
        log, _ = load_with_progress(args.log, True)
        return play_mavlink(player_from_log(log, sysid=args.sysid), args)
    if not args.target:
        raise CLIError("--target is required (unless --mavlink)")
    position = parse_geodetic(args.position, "--position") if args.position is not None else None
    if args.target.strip().lower() != "gimbal":
        target = parse_geodetic(args.target, "--target")
        if args.ground_alt is not None:
            raise CLIError("--ground-alt goes with --target gimbal")
    else:
        target = None
    check_option(args.ground_alt, "--ground-alt", lo=-12000, hi=1e5, unit="m")
    spec, mount, angles = _mount(args)
    unc_opts = _uncertainty_options(args, spec, angles)

    log, parse_s = load_with_progress(args.log, args.json)
    if target is None:
        try:
            la, lo, al, _ = gimbal_look_points(log, ground_alt_m=args.ground_alt)
        except ValueError as e:
            raise CLIError(f"--target gimbal: {args.log}: {e}") from None
        target = (la, lo, al)
    t0 = time.perf_counter()
    res = replay(log, target, mount=mount, filter=args.filter, position=position)
    compute_s = time.perf_counter() - t0
    unc = None
    if unc_opts is not None:
        from steadyaim.analysis.uncertainty import replay_uncertainty

        try:
            unc = replay_uncertainty(
                res, attitude_std=np.asarray(unc_opts["attitude_std"]) * (np.pi / 180),
                mount=unc_opts["mount"],
                mount_std=unc_opts["mount_std"], position_std=unc_opts["position_std"],
                latency_std=unc_opts["latency_std"] * 1e-3, sequence=log.euler_sequence)
        except ValueError as e:
            raise CLIError(f"--attitude-std: {args.log}: {e}") from None
    if args.out or args.plot:
        from steadyaim.report.replay import plot_replay, write_replay_csv

        if args.out:
            write_replay_csv(res, args.out, uncertainty=unc)
        if args.plot:
            plot_replay(res, args.plot, title=f"{log.path.rsplit('/', 1)[-1]} ({log.format})")
    if args.html:
        from steadyaim.report.replay_html import replay_html

        replay_html(log, res, args.html)
    s = res.summary()
    s.update(
        log=log.path,
        format=log.format,
        dialect=log.meta.get("dialect"),
        attitude_source=log.attitude_source,
        parse_time_s=parse_s,
        compute_time_s=compute_s,
        warnings=replay_warnings(log, res, position=position),
    )
    if unc is not None:
        from steadyaim.analysis.uncertainty import uncertainty_summary

        s["pointing_uncertainty"] = dict(
            uncertainty_summary(unc), attitude_std_deg=list(unc_opts["attitude_std"]),
            position_std_m=None if unc_opts["position_std"] is None
            else list(unc_opts["position_std"]),
            latency_std_ms=unc_opts["latency_std"],
            mount_std_deg=None if unc_opts["mount_std"] is None
            else [float(np.rad2deg(x)) for x in unc_opts["mount_std"]],
            applies_to="azimuth_deg, pitch_deg (the unfiltered command)")
    off = None if spec is None else pitch_encoder_zero_deg(spec)
    if off is not None:
        s["warnings"].append(
            f"{args.mount_file} holds a pitch-encoder zero of {off:+.4f} deg, not applied: "
            f"pitch_deg is the turntable's pitch; its encoder would read pitch_deg {off:+.4f}"
        )
    if args.out:
        s["csv"] = args.out
    if args.plot:
        s["plot"] = args.plot
    if args.html:
        s["html"] = args.html
    if args.json:
        print_json(finite_json(s))
    else:
        print(
            f"{log.path}: {log.format}, {s['rows']} rows, {s['valid_rows']} valid, "
            f"{s.get('time_span_s', 0.0):.1f} s "
            f"(parse {parse_s:.2f} s, aim+filter {compute_s:.3f} s)"
        )
        if s["valid_rows"]:
            a, p = s["azimuth_deg"], s["pitch_deg"]
            print(
                f"azimuth {a['min']:.2f}..{a['max']:.2f} deg, "
                f"pitch {p['min']:.2f}..{p['max']:.2f} deg"
                f", range {s['range_m']['min']:.1f}..{s['range_m']['max']:.1f} m"
            )
        if "gimbal_error_deg" in s and s["gimbal_error_deg"].get("samples"):
            ge = s["gimbal_error_deg"]
            print(
                f"vs measured gimbal direction: median {ge['median']:.3g} deg, "
                f"max {ge['max']:.3g} deg"
            )
        rg = s.get("recorded_gimbal_error_deg")
        if rg and rg.get("samples"):
            print(
                f"recorded gimbal vs target ({rg['source']}): rms {rg['rms']:.3g} deg, "
                f"p95 {rg['p95']:.3g} deg, max {rg['max']:.3g} deg over {rg['samples']} rows"
            )
        pu = s.get("pointing_uncertainty")
        if pu and pu["rows"]:
            sg = pu["sigma_mrad"]
            print(
                f"1-sigma pointing uncertainty: median {sg['median']:.3f} mrad, p95 "
                f"{sg['p95']:.3f}, max {sg['max']:.3f} (rms per axis: azimuth "
                f"{pu['sigma_az_mrad']:.3f}, pitch {pu['sigma_el_mrad']:.3f}; ellipse rms "
                f"{pu['major_mrad']:.3f} x {pu['minor_mrad']:.3f} mrad"
                f"{'; mount std from the mount file' if pu['mount_std_deg'] else ''})"
            )
        for w in s["warnings"]:
            print(f"warning: {w}", file=sys.stderr)
    return 0 if s["valid_rows"] else 1
