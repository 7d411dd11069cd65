"""``steadyaim stabilize``: closed-loop stabilisation on a simulated flight, pipelines compared."""

from __future__ import annotations

import math
import sys

from steadyaim.cli._common import (
    CLIError,
    add_mount_args,
    assumed_mount_matrix,
    counting_bar,
    mount_report,
    print_json,
    with_sensor_options,
)
from steadyaim.cli._inputs import check_option, number, out_dir
from steadyaim.cli.simulate import output_dir, simulate_flight_option
from steadyaim.cli.sweep import add_scheduler_args, check_scheduler_args


def register(sub) -> None:
    p = sub.add_parser(
        "stabilize",
        help="closed-loop gimbal stabilisation in the paper's wind cases, pipelines compared",
        description=(
            "Simulate a flight (--wind preset or --scenario file), then hold the line of sight "
            "with three pipelines: no_stabilization (turntable fixed to the body), "
            "paper_open_loop (the paper's filtered angles to an ideal servo) and closed_loop "
            "(gimbal plant + cascaded controller + gyro feed-forward + Kalman filter). Prints "
            "the line-of-sight error (mrad) of each over the aiming window and the sensor "
            "floors. The scenario's [mount] is the TRUE installation error of the simulated "
            "aircraft; --mount Y,P,R (sequence zxy) or --mount-file MOUNT.toml (from "
            "`steadyaim calibrate --out`) is the mount the pipelines' commands assume "
            "(default: the true one). The plant and the error always use the true mount, "
            "so a wrong assumed mount shows as line-of-sight error; the floors use the true "
            "mount."
        ),
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--wind", choices=("weak", "strong"),
                     help="the paper's wind case (preset; default strong)")
    src.add_argument("--scenario", metavar="FILE.toml", help="any scenario file")
    p.add_argument("--duration", type=float, metavar="S",
                   help="aiming window, s (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--control-rate", type=float, default=1000.0, metavar="HZ",
                   help="control loop rate, Hz (default 1000)")
    add_mount_args(p)
    p.add_argument("--sensors", metavar="PRESET",
                   help="sensor error model instead of the scenario's (table1_white, "
                        "consumer_mems, tactical_ins; docs/simulation.md)")
    p.add_argument("--latency", type=number(lo=0.0, hi=1000.0), metavar="MS",
                   help="attitude latency, ms (replaces the sensor model's)")
    p.add_argument("--no-compensation", action="store_true",
                   help="use late attitude samples as if they were current (no latency "
                        "compensation)")
    p.add_argument("--ins", choices=("table1", "imu", "imu-6d"), default="table1",
                   help="attitude source: the scenario's INS errors (Table 1, default), or a "
                   "simulated MEMS IMU on the gimbal base through steadyaim.ahrs (imu: with "
                   "magnetometer near the motors; imu-6d: without)")
    p.add_argument("--out", metavar="DIR", type=out_dir,
                   help="write los_error.png and joint_angles.png")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_scheduler_args(p, default="none")
    p.set_defaults(func=run)


def _check_control_rate(rate_hz: float, ins_dt: float) -> str | None:
    """CLIError if ``--control-rate`` (rounded to a whole multiple of the INS rate, as the
    closed loop runs it) is too slow for the default controller's rate loop; a warning
    (returned) when the rate that runs is not the one asked for."""
    from steadyaim.control.controller import ControllerParams

    m = max(1, int(round(rate_hz * ins_dt)))
    h = ins_dt / m
    warning = None
    if abs(1 / h - rate_hz) > 1e-9 * rate_hz:
        warning = (f"--control-rate {rate_hz:g} Hz is not a whole multiple of the "
                   f"{1 / ins_dt:g} Hz INS rate; running at {1 / h:g} Hz")
    c = ControllerParams()
    if 2 * math.pi * c.rate_bandwidth_hz * h > 0.6:
        need = 2 * math.pi * c.rate_bandwidth_hz / 0.6
        k = math.ceil(need * ins_dt)
        raise CLIError(
            f"--control-rate {rate_hz:g} Hz runs at {1 / h:g} Hz (a whole multiple of the "
            f"{1 / ins_dt:g} Hz INS rate), too slow for the {c.rate_bandwidth_hz:g} Hz rate "
            f"loop; use --control-rate >= {k / ins_dt:g}")
    return warning


def run(args) -> int:
    from steadyaim.analysis.closed_loop import compare_pipelines, compare_pipelines_on
    from steadyaim.report.closed_loop import plot_pipelines
    from steadyaim.sim import load_scenario, preset_scenario

    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0; got {args.seed}")
    check_option(args.duration, "--duration", lo=0, lo_open=True, hi=1e6, hi_open=True, unit="s")
    if not (args.control_rate > 0 and args.control_rate <= 1e5):
        raise CLIError(f"--control-rate must be in (0, 1e5] Hz; got {args.control_rate}")
    check_scheduler_args(args)
    if args.scenario is not None:  # "" too: an empty path is an error, not the preset
        scenario = load_scenario(args.scenario)
    else:
        scenario = preset_scenario(args.wind or "strong")
    scenario = with_sensor_options(scenario, args)
    compensate = not args.no_compensation
    L3_assumed = assumed_mount_matrix(args)  # None: the commands assume the true mount
    if args.out:
        output_dir(args.out)  # now, not after the simulation
    rate_warning = _check_control_rate(args.control_rate, scenario.dt)
    if rate_warning and not args.json:
        print(f"steadyaim: warning: {rate_warning}", file=sys.stderr)
    if args.ins != "table1" and (args.sensors or args.latency is not None):
        raise CLIError(f"--ins {args.ins} makes its own attitude errors; it does not go with "
                       "--sensors or --latency")
    if args.ins != "table1" and args.scheduler != "none":
        raise CLIError(f"--ins {args.ins} runs with --scheduler none only")
    flight = simulate_flight_option(scenario, args.seed, args.duration)
    ins_info = None
    if args.ins != "table1":
        from steadyaim.sim.imu import ahrs_flight

        flight, ins_info = ahrs_flight(flight, use_mag=args.ins == "imu")
    if args.scheduler == "none":
        with counting_bar(not args.json and sys.stderr.isatty(), "closed loop", "sample",
                          leave=False) as progress:
            cmp = compare_pipelines(flight, progress=progress, control_rate_hz=args.control_rate,
                                    mount=L3_assumed, latency_compensation=compensate)
    else:  # the pipelines side by side on Dask workers
        cmp = compare_pipelines_on(scenario, seed=args.seed, duration=args.duration,
                                   mount=L3_assumed, scheduler=args.scheduler,
                                   workers=args.workers, control_rate_hz=args.control_rate,
                                   latency_compensation=compensate)
    metrics = cmp["metrics"]
    out = {
        "scenario": scenario.name,
        "seed": args.seed,
        "duration_s": float(flight.t[-1] - flight.t[flight.window_start] + flight.dt),
        "ins_rate_hz": 1.0 / flight.dt,
        "mode": "lock",
        "pipelines": metrics,
        "sensor_floor": cmp["floors"]["sensor_floor"],
        "white_noise_floor": cmp["floors"]["white_noise_floor"],
        "mount_sequence": scenario.mount_sequence,
        "true_mount_deg": [math.degrees(a) for a in scenario.mount],
        "assumed_mount_deg": mount_report(L3_assumed, scenario.mount_sequence),
        "warnings": [rate_warning] if rate_warning else [],
        "error_model": scenario.error_model_name,
        "sensors": scenario.error_model.to_dict(),
        "latency_compensation": compensate,
    }
    if ins_info is not None:
        out["ins"] = ins_info
        out["error_model"] = f"ahrs_{args.ins}"
    if args.out:
        paths = plot_pipelines(cmp["results"], args.out,
                               title=f"({scenario.name}, seed {args.seed})")
        out["plots"] = [str(p) for p in paths]
    if args.json:
        print_json(out)
        return 0
    print(f"scenario {scenario.name}, seed {args.seed}, {out['duration_s']:.1f} s window, "
          f"INS {out['ins_rate_hz']:.0f} Hz, control "
          f"{metrics['closed_loop']['control_rate_hz']:.0f} Hz, line of sight locked")
    em = out["sensors"]
    print(f"  error model {out['error_model']}: attitude latency "
          f"{em['attitude_latency_ms']:g} ms (+ jitter {em['attitude_latency_jitter_ms']:g} ms), "
          f"latency compensation {'on' if compensate else 'off'}")
    if ins_info is not None:
        print(f"  attitude from {ins_info['ins']}: RMS error total "
              f"{ins_info['attitude_error_total_rms_deg']:.3f} deg, heading "
              f"{ins_info['attitude_error_heading_rms_deg']:.3f} deg, inclination "
              f"{ins_info['attitude_error_inclination_rms_deg']:.3f} deg")
    am = out["assumed_mount_deg"]
    f3 = lambda v: "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"  # noqa: E731
    print(f"  mount (yaw, pitch, roll; {scenario.mount_sequence}), deg: true "
          f"{f3(out['true_mount_deg'])}, commands assume "
          f"{'the true one' if am == 'true' else f3(am)}")
    print(f"  {'pipeline':<20s} {'RMS':>9s} {'p95':>9s} {'max':>9s}  [mrad]")
    rows = list(metrics.items()) + [("(sensor floor)", out["sensor_floor"]),
                                    ("(white-noise floor)", out["white_noise_floor"])]
    for name, m in rows:
        line = (f"  {name:<20s} {m['los_error_rms_mrad']:9.3f} {m['los_error_p95_mrad']:9.3f} "
                f"{m['los_error_max_mrad']:9.3f}")
        if "torque_saturation_fraction" in m:
            line += f"   torque saturated {100 * m['torque_saturation_fraction']:.2f} % of periods"
        print(line)
    for p in out.get("plots", []):
        print(f"wrote {p}")
    return 0
