"""``steadyaim budget``: the pointing-error budget of a scenario, source by source."""

from __future__ import annotations

import sys

from steadyaim._validate import number_list
from steadyaim.cli._common import CLIError, counting_bar, print_json, with_sensor_options
from steadyaim.cli._inputs import integer, number, out_file

#: Most latencies of one ``--latency-sweep`` (each one is ``--seeds`` simulated flights with
#: four pipelines): 300 values were minutes of silent full CPU, like ``reproduce --runs 1e9``.
MAX_LATENCY_SWEEP = 50


def register(sub) -> None:
    p = sub.add_parser(
        "budget",
        help="RMS pointing error broken into its sources (switch each off in turn)",
        description=(
            "Simulate SCENARIO (a preset name, weak or strong, or a scenario TOML file) with "
            "the same seeds, once with every error source on and once with each source off "
            "(attitude noise, attitude bias, gyro, mount knowledge, latency, position, servo "
            "tracking, wind), and print the RMS pointing error and each source's variance "
            "contribution (mrad). --latency-sweep instead tabulates the pointing error with "
            "and without latency compensation over attitude latencies."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO", help="weak, strong or FILE.toml")
    p.add_argument("--sensors", metavar="PRESET",
                   help="sensor error model instead of the scenario's: table1_white, "
                        "consumer_mems, tactical_ins")
    p.add_argument("--latency", type=number(lo=0.0, hi=1000.0), metavar="MS",
                   help="attitude latency, ms (replaces the model's)")
    p.add_argument("--seeds", type=integer(lo=1, hi=1000), default=3, metavar="N",
                   help="seeds 0..N-1 (default 3)")
    p.add_argument("--duration", type=number(lo=0.0, lo_open=True, hi=3600.0), metavar="S",
                   help="aiming window, s")
    p.add_argument("--pipeline", choices=("closed_loop", "open_loop"), default="closed_loop",
                   help="closed_loop (stepper + plant, default) or open_loop (filter + ideal "
                        "servo, fast)")
    p.add_argument("--no-compensation", action="store_true",
                   help="do not compensate latency")
    p.add_argument("--control-rate", type=number(lo=0.0, lo_open=True, hi=1e5), default=1000.0,
                   metavar="HZ",
                   help="control rate of the closed loop, Hz (default 1000)")
    p.add_argument("--latency-sweep", metavar="MS,MS,...",
                   help="tabulate closed loop / paper open loop with and without compensation "
                        "at these attitude latencies (ms) instead of the budget")
    p.add_argument("--plot", nargs="?", const="budget.png", metavar="FILE.png", type=out_file,
                   help="write the stacked-bar figure (default budget.png)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _scenario(args):
    from steadyaim.sim import load_scenario, preset_scenario
    from steadyaim.sim.scenario import PRESETS

    scn = preset_scenario(args.scenario) if args.scenario in PRESETS else load_scenario(
        args.scenario)
    return with_sensor_options(scn, args)


def run(args) -> int:
    from steadyaim.analysis.budget import error_budget, latency_table
    from steadyaim.report.budget import format_budget, format_latency_table, plot_budget

    sweep = None
    if args.latency_sweep is not None:  # "" too: an empty list is an error, not "off"
        sweep = number_list(args.latency_sweep, "--latency-sweep", lo=0.0, hi=1000.0,
                            unit="ms")
        if len(sweep) > MAX_LATENCY_SWEEP:
            raise CLIError(f"--latency-sweep takes at most {MAX_LATENCY_SWEEP} latencies (each "
                           f"is --seeds closed-loop flights); got {len(sweep)}")
    scn = _scenario(args)
    bar = not args.json and sys.stderr.isatty()
    seeds = range(args.seeds)
    if sweep is not None:
        with counting_bar(bar, "latency sweep", "flight") as progress:
            t = latency_table(scn, sweep, seeds=seeds, duration=args.duration,
                              control_rate_hz=args.control_rate, progress=progress)
        if args.json:
            print_json(t)
        else:
            print(format_latency_table(t))
        return 0
    with counting_bar(bar, "budget (flights)", "flight") as progress:
        b = error_budget(scn, seeds=seeds, duration=args.duration, pipeline=args.pipeline,
                         latency_compensation=not args.no_compensation,
                         control_rate_hz=args.control_rate, progress=progress)
    if args.plot:
        b["plot"] = str(plot_budget(b, args.plot))
    if args.json:
        print_json(b)
        return 0
    print(format_budget(b))
    if args.plot:
        print(f"wrote {b['plot']}")
    return 0
