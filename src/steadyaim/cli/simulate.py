"""``steadyaim simulate``: run one scenario file (a UAV gimbal in wind)."""

from __future__ import annotations

from pathlib import Path

from steadyaim.cli._common import (
    CLIError,
    add_mount_args,
    assumed_mount_matrix,
    mount_report,
    print_json,
)
from steadyaim.cli._inputs import check_option, out_dir, parse_geodetic


def simulate_flight_option(scenario, seed: int, duration: float | None):
    """:func:`steadyaim.sim.simulate_flight`, a duration too short or too long for the
    scenario being a :class:`CLIError` naming ``--duration`` (one line, exit 2)."""
    from steadyaim.sim import simulate_flight

    try:
        return simulate_flight(scenario, seed=seed, duration=duration)
    except ValueError as e:
        if duration is not None and str(e).startswith("duration"):
            raise CLIError(f"--{e}") from None
        raise


def output_dir(path: str, option: str = "--out") -> Path:
    """Make the output directory ``path`` now, before any long computation (the rule:
    :func:`steadyaim.io.files.output_dir`); the error names ``option``."""
    from steadyaim.io.files import output_dir as make

    return make(path, option, create=True)


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate a UAV in wind (Dryden + 1-cosine gust) from a scenario TOML",
        description=(
            "Simulate one flight of SCENARIO.toml (or of a shipped preset: 'weak', 'strong'): "
            "wind, the UAV's attitude response under its autopilot, the INS measurements and "
            "the pointing error of the transformation with and without filtering. --out DIR "
            "writes flight.csv (time series, degrees) and flight.png. Angles in degrees. "
            "The scenario's [mount] is the TRUE installation error of the simulated aircraft; "
            "--mount Y,P,R (sequence zxy) or --mount-file MOUNT.toml (from `steadyaim "
            "calibrate --out`) is the mount the AIMING assumes (default: the true one). The "
            "turntable always sits on the true mount, so a wrong assumed mount shows as "
            "pointing error."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file, or 'weak'/'strong'")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="aiming-window length in s (default: the scenario's)",
    )
    add_mount_args(p)
    p.add_argument("--out", metavar="DIR", type=out_dir,
                   help="write flight.csv and flight.png here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    from .replay import add_mavlink_args

    add_mavlink_args(p)
    p.add_argument("--position", metavar="LAT,LON,ALT", default="47.3977,8.5456,488",
                   help="with --mavlink: where the simulated UAV hovers (deg, deg, m MSL; "
                   "default 47.3977,8.5456,488)")
    p.set_defaults(func=run)


def _load(arg: str):
    from steadyaim.sim import PRESETS, load_scenario, preset_scenario

    if not Path(arg).exists() and arg in PRESETS:
        return preset_scenario(arg)
    return load_scenario(arg)


def run(args) -> int:
    import numpy as np

    from steadyaim.analysis.reproduce import pointing_errors

    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0; got {args.seed}")
    check_option(args.duration, "--duration", lo=0, lo_open=True, unit="s")
    if args.mavlink:
        from ._inputs import check_link_options

        check_link_options([("--mavlink", args.mavlink)])  # before the simulation
    scn = _load(args.scenario)
    L3_assumed = assumed_mount_matrix(args)  # None: the aiming assumes the true mount
    d = output_dir(args.out) if args.out else None
    fl = simulate_flight_option(scn, args.seed, args.duration)
    if args.mavlink:
        from ..live.vehicle import player_from_flight
        from .replay import play_mavlink

        pos = parse_geodetic(args.position, "--position")
        return play_mavlink(player_from_flight(fl, pos, sysid=args.sysid), args)
    w = fl.window
    a0 = np.degrees(scn.attitude)
    dev = np.degrees(fl.attitude_true[w]) - a0
    pe = pointing_errors(fl, mount=L3_assumed)
    out = {
        "scenario": scn.name,
        "source": scn.source,
        "seed": args.seed,
        "samples": len(fl),
        "rate_hz": scn.rate,
        "window_start_s": float(fl.t[fl.window_start]),
        "attitude_deviation_mean_deg": dev.mean(axis=0),
        "attitude_deviation_std_deg": dev.std(axis=0),
        "wind_std_mps": fl.wind[w].std(axis=0),
        "ins_error_std_deg": np.degrees(fl.attitude_ins[w] - fl.attitude_true[w]).std(axis=0),
        "max_body_rate_dps": np.degrees(np.abs(fl.rates_body_true).max(axis=0)),
        "pointing_rms_mrad": {k: float(np.sqrt(np.mean(v**2)) * 1e3) for k, v in pe.items()},
        "mount_sequence": scn.mount_sequence,
        "true_mount_deg": np.degrees(scn.mount),
        "assumed_mount_deg": mount_report(L3_assumed, scn.mount_sequence),
    }
    if d is not None:
        from steadyaim.report.sim_figures import plot_flight

        cols = np.column_stack(
            [
                fl.t,
                np.degrees(fl.attitude_true),
                np.degrees(fl.attitude_ins),
                np.degrees(fl.rates_body_true),
                np.degrees(fl.gyro_body),
                fl.wind,
            ]
        )
        header = (
            "t_s,yaw_true_deg,pitch_true_deg,roll_true_deg,yaw_ins_deg,pitch_ins_deg,"
            "roll_ins_deg,rate_x_true_dps,rate_y_true_dps,rate_z_true_dps,gyro_x_dps,"
            "gyro_y_dps,gyro_z_dps,wind_x_mps,wind_y_mps,wind_z_mps"
        )
        from steadyaim.io.files import open_output

        with open_output(d / "flight.csv", "w", "--out") as fh:
            np.savetxt(fh, cols, delimiter=",", header=header, comments="", fmt="%.7g")
        plot_flight(fl, d / "flight.png")
        out["files"] = [str(d / "flight.csv"), str(d / "flight.png")]
    if args.json:
        print_json(out)
    else:
        f3 = lambda v: "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"  # noqa: E731
        print(
            f"scenario {scn.name} ({scn.source}), seed {args.seed}: {len(fl)} samples at "
            f"{scn.rate:g} Hz, aiming window from t = {out['window_start_s']:g} s"
        )
        print(
            f"attitude deviation in the window (yaw, pitch, roll), deg: mean {f3(dev.mean(0))}"
            f"  std {f3(dev.std(0))}"
        )
        print(f"wind std in the window (x, y, z), m/s: {f3(out['wind_std_mps'])}")
        am = out["assumed_mount_deg"]
        print(
            f"mount (yaw, pitch, roll; {scn.mount_sequence}), deg: true {f3(out['true_mount_deg'])}"
            f", aiming assumes {'the true one' if am == 'true' else f3(am)}"
        )
        print(
            "pointing error RMS, mrad: "
            + ", ".join(f"{k} {v:.2f}" for k, v in out["pointing_rms_mrad"].items())
        )
        if args.out:
            print(f"wrote {', '.join(out['files'])}")
    return 0
