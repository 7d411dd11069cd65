"""``steadyaim aim``: turntable angles for one attitude and one target."""

from __future__ import annotations

import math

from steadyaim.cli._common import (
    CLIError,
    add_mount_args,
    pitch_encoder_zero_deg,
    print_json,
    resolve_mount_args,
)
from steadyaim.cli._inputs import (
    parse_attitude,
    parse_direction,
    parse_geodetic,
    parse_offset,
    parse_std_triple,
)
from steadyaim.conventions import SEQUENCES


def register(sub) -> None:
    p = sub.add_parser(
        "aim",
        help="turntable azimuth/pitch that point at a target (eqs. 14-19)",
        description="Turntable azimuth and pitch (degrees) that point the gimbal at a target.",
    )
    p.add_argument(
        "--attitude", required=True, metavar="YAW,PITCH,ROLL", help="body attitude, degrees"
    )
    tg = p.add_mutually_exclusive_group(required=True)
    tg.add_argument(
        "--target", metavar="AZ,EL", help="target azimuth (from North, clockwise) and pitch"
    )
    tg.add_argument(
        "--target-geodetic", metavar="LAT,LON,ALT", help="target position (deg, deg, m)"
    )
    p.add_argument(
        "--position", metavar="LAT,LON,ALT", help="platform position, with --target-geodetic"
    )
    p.add_argument(
        "--lever-arm", metavar="X,Y,Z", help="camera offset in body axes (right, forward, up), m"
    )
    add_mount_args(p)
    p.add_argument(
        "--sequence", choices=SEQUENCES, default="zxy", help="Euler sequence (default zxy)"
    )
    p.add_argument(
        "--attitude-std", metavar="YAW,PITCH,ROLL",
        help="1-sigma attitude error, degrees: print the 1-sigma pointing uncertainty "
             "(with the --mount-file's std and --position-std; sequence zxy)")
    p.add_argument(
        "--position-std", metavar="E,N,U", help="1-sigma own-position error, m "
                                               "(with --target-geodetic)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _uncertainty(args, yaw, pitch, roll, taz, tel, mount, mseq, range_m) -> dict | None:
    """The 1σ pointing ellipse (mrad) for --attitude-std / --position-std, or None."""
    import numpy as np

    if getattr(args, "attitude_std", None) is None and getattr(args, "position_std", None) is None:
        return None
    if args.sequence != "zxy":
        raise CLIError("--attitude-std needs --sequence zxy")
    from steadyaim.geometry.uncertainty import pointing_covariance

    d = math.pi / 180
    att_cov = None
    if args.attitude_std is not None:  # "" too: parsed, and refused
        sd = parse_std_triple(args.attitude_std, "--attitude-std")
        att_cov = np.diag(np.square(np.array(sd) * d))
    pos_cov = None
    if args.position_std is not None:
        if range_m is None:
            raise CLIError("--position-std goes with --target-geodetic (it needs the range)")
        ps = parse_std_triple(args.position_std, "--position-std")
        pos_cov = np.diag(np.square(ps))
    mount_cov = None
    m_arg = mount
    if getattr(args, "mount_file", None):
        from steadyaim.io.mountfile import load_mount_file

        spec = load_mount_file(args.mount_file)
        m_arg, mseq = np.asarray(spec.angles, dtype=float), spec.sequence
        if spec.std is not None:
            mount_cov = np.diag(np.square(np.asarray(spec.std, dtype=float)))
    elif not isinstance(mount, np.ndarray):
        m_arg = np.asarray(mount, dtype=float) * d
    u = pointing_covariance(np.array([yaw, pitch, roll]) * d, target=(taz * d, tel * d),
                            mount=m_arg, mount_sequence=mseq or "zxy", attitude_cov=att_cov,
                            mount_cov=mount_cov, position_cov=pos_cov,
                            target_range=math.inf if range_m is None else range_m)
    mrad = {f"{k}_mrad": float(getattr(u, k)[0] * 1e3)
            for k in ("sigma", "sigma_az", "sigma_el", "major", "minor")}
    return {**mrad, "orientation_deg": float(math.degrees(u.orientation[0])),
            "mount_std_used": mount_cov is not None}


def run(args) -> int:
    import numpy as np

    from steadyaim.geometry.aiming import aim, target_direction_geodetic

    yaw, pitch, roll = parse_attitude(args.attitude, "--attitude")
    mount, mseq = resolve_mount_args(args, args.sequence)
    out: dict = {}
    if args.target_geodetic is not None:  # "" is an error, not --target
        if args.position is None:
            raise CLIError("--target-geodetic needs --position LAT,LON,ALT")
        lat, lon, alt = parse_geodetic(args.position, "--position")
        tlat, tlon, talt = parse_geodetic(args.target_geodetic, "--target-geodetic")
        kw = {}
        if args.lever_arm is not None:
            from steadyaim.geometry.rotations import attitude_matrix

            kw = dict(
                lever_arm_body=np.array(parse_offset(args.lever_arm, "--lever-arm")),
                C_body_from_geo=attitude_matrix(
                    yaw, pitch, roll, sequence=args.sequence, degrees=True
                ),
            )
        try:
            td = target_direction_geodetic(lat, lon, alt, tlat, tlon, talt, degrees=True, **kw)
        except ValueError as e:  # e.g. the target at the camera: name both options
            opts = "--target-geodetic / --position" + (" / --lever-arm" if kw else "")
            raise CLIError(f"{opts}: {e}") from None
        taz, tel = float(td.azimuth), float(td.pitch)
        out.update(target_azimuth_deg=taz, target_pitch_deg=tel, range_m=float(td.range))
    else:
        if args.position is not None or args.lever_arm is not None:
            raise CLIError("--position and --lever-arm go with --target-geodetic")
        taz, tel = parse_direction(args.target, "--target")
    # mount: degree angles in the attitude's sequence, or a matrix from a mount
    # file written in another sequence (a matrix has no units)
    res = aim(yaw, pitch, roll, taz, tel, mount=mount, sequence=args.sequence, degrees=True)
    az, el = float(res[0]), float(res[1])
    out = {"azimuth_deg": az, "pitch_deg": el, "singular": bool(res.singular), **out}
    out["sequence"] = args.sequence
    unc = _uncertainty(args, yaw, pitch, roll, taz, tel, mount, mseq, out.get("range_m"))
    if unc is not None:
        out["pointing_uncertainty"] = unc
    zero = pitch_encoder_zero_deg(args)
    if zero is not None:  # calibrated encoder zero: what the pitch encoder should read
        out["pitch_encoder_zero_deg"] = zero
        out["pitch_encoder_deg"] = el + zero
    if args.json:
        print_json(out)
    else:
        line = f"azimuth {az:.4f} deg  pitch {el:.4f} deg"
        if res.singular:
            line += "  (line of sight along the turntable axis: azimuth undefined)"
        print(line)
        if zero is not None:
            print(f"pitch encoder {el + zero:.4f} deg (calibrated zero {zero:+.4f} deg)")
        if unc is not None:
            print(f"1-sigma pointing uncertainty {unc['sigma_mrad']:.3f} mrad (azimuth axis "
                  f"{unc['sigma_az_mrad']:.3f}, pitch {unc['sigma_el_mrad']:.3f}; ellipse "
                  f"{unc['major_mrad']:.3f} x {unc['minor_mrad']:.3f} mrad at "
                  f"{unc['orientation_deg']:+.1f} deg from azimuth"
                  f"{'; mount std from the mount file' if unc['mount_std_used'] else ''})")
        if "range_m" in out:
            print(
                f"target: azimuth {taz:.4f} deg  pitch {tel:.4f} deg  range {out['range_m']:.1f} m"
            )
    return 0 if math.isfinite(az) else 1
