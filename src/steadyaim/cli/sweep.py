"""``steadyaim sweep SPEC.toml --out DIR``: seeded simulated runs over a grid of settings."""

from __future__ import annotations

import sys

from steadyaim.cli._common import CLIError, counting_bar, print_json
from steadyaim.cli._inputs import out_dir
from steadyaim.cli.simulate import output_dir


def add_scheduler_args(p, *, default: str = "local", workers: bool = True) -> None:
    """``--scheduler none|local|tcp://HOST:PORT`` (and ``--workers N``)."""
    p.add_argument(
        "--scheduler", default=default, metavar="none|local|tcp://HOST:PORT",
        help="where the runs go: 'none' serially in this process, 'local' a Dask LocalCluster "
        "on 127.0.0.1 with one worker process per core, or the address of a running Dask "
        f"scheduler (default {default})")
    if workers:
        p.add_argument("--workers", type=int, metavar="N",
                       help="worker processes of --scheduler local (default: one per core)")


def check_scheduler_args(args) -> None:
    from steadyaim.analysis._dask import check_scheduler

    try:
        check_scheduler(args.scheduler)
    except ValueError as e:
        raise CLIError(str(e)) from None
    w = getattr(args, "workers", None)
    if w is not None:
        if w < 1 or w > 1024:
            raise CLIError(f"--workers must be within 1..1024; got {w}")
        if args.scheduler != "local":
            raise CLIError(f"--workers applies to --scheduler local only (got --scheduler "
                           f"{args.scheduler})")


def register(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="seeded closed/open-loop runs over a grid of scenario and stabilisation settings",
        description=(
            "Run every cell of the SPEC's grid (the product of its [axes]) for seeds 0..N-1 "
            "and write DIR/results.parquet (one row per cell and seed), DIR/summary.csv (mean, "
            "std and 95 % confidence interval of the mean over seeds per cell) and "
            "DIR/sweep.png (one panel per axis pair). Re-running into the same DIR skips the "
            "finished rows. SPEC format: docs/scaling.md."
        ),
    )
    p.add_argument("spec", metavar="SPEC.toml", help="sweep specification")
    p.add_argument("--out", metavar="DIR", type=out_dir, required=True,
                   help="output directory")
    add_scheduler_args(p)
    p.add_argument("--no-figures", action="store_true", help="skip sweep.png")
    p.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    p.set_defaults(func=run)


def run(args) -> int:
    check_scheduler_args(args)
    from steadyaim.analysis.sweep import load_sweep_spec, run_sweep
    from steadyaim.report.sweep import plot_sweep, write_summary_csv

    spec = load_sweep_spec(args.spec)  # regular, bounded TOML (the shared input rules)
    out = output_dir(args.out)
    with counting_bar(not args.json and sys.stderr.isatty(), "sweep", "run") as progress:
        res = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers,
                        progress=progress)
    if res["note"]:  # a local cluster would not have paid for itself: ran serially
        print(res["note"], file=sys.stderr)
    summary = res.pop("summary")
    res["files"].append(str(write_summary_csv(out / "summary.csv", summary)))
    if not args.no_figures:
        res["files"].append(str(plot_sweep(summary, spec, out / "sweep.png")))
    res.update(spec=args.spec, scheduler=args.scheduler, axes={k: list(v) for k, v in
                                                               spec.axes.items()},
               seeds=spec.seeds, pipeline=spec.pipeline)
    if args.json:
        print_json(res)
    else:
        print(f"sweep {args.spec}: {res['cells']} cells x {spec.seeds} seeds = {res['runs']} "
              f"runs ({res['ran']} run now, {res['skipped']} already done, {res['failed']} "
              f"failed) in {res['elapsed_s']:.1f} s on --scheduler "
              f"{res['scheduler_used'] if res['note'] else args.scheduler}")
        for e in res["errors"]:
            print(f"  error: {e}", file=sys.stderr)
        for f in res["files"]:
            print(f"wrote {f}")
    return 0 if res["failed"] == 0 else 1
