"""``steadyaim reproduce``: the paper's Table 2 and Figs. 2-17, and pointing errors beyond it."""

from __future__ import annotations

import sys
import time

from steadyaim.cli._common import CLIError, counting_bar, print_json
from steadyaim.cli._inputs import out_dir
from steadyaim.cli.simulate import output_dir
from steadyaim.cli.sweep import add_scheduler_args, check_scheduler_args

#: Default Monte-Carlo runs per wind case: the std of the compensation is then
#: known to about ±5 % (1/sqrt(2N)), and the defaults run well under a minute.
DEFAULT_RUNS = 200
#: Upper bound of --runs: beyond it the std is known to better than ±0.3 % and a
#: run would take hours; a typo like 1e9 must not start a silent 100 % CPU job.
MAX_RUNS = 20_000


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's Table 2 and Figs. 2-17 (simulated weak/strong wind)",
        description=(
            "Run the paper's experiment end to end: both wind cases, before and after the "
            "coordinate transformation, with the paper's filter (Table 1). Prints Table 2 side "
            "by side (paper, one seeded run, Monte-Carlo mean ± std) and the pointing error of "
            "the paper's method and steadyaim's; writes DIR/table2.json, table2.csv, "
            "pointing.json, report.md and PNG figures. Angles in degrees, pointing in mrad."
        ),
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        type=out_dir,
        default="reproduction",
        help="output directory (default ./reproduction)",
    )
    p.add_argument(
        "--runs",
        metavar="N",
        type=int,
        default=DEFAULT_RUNS,
        help=f"Monte-Carlo runs per wind case (default {DEFAULT_RUNS})",
    )
    p.add_argument(
        "--seed",
        metavar="S",
        type=int,
        default=0,
        help="seed of the single run; MC runs use S+1..S+N (default 0)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_scheduler_args(p, default="none")
    p.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    p.set_defaults(func=run)


def run(args) -> int:
    from steadyaim.analysis._dask import scheduler_session

    if args.runs < 2:
        raise CLIError(f"--runs must be >= 2; got {args.runs}")
    if args.runs > MAX_RUNS:
        raise CLIError(f"--runs must be <= {MAX_RUNS} (each run is a full simulated flight per "
                       f"wind case); got {args.runs}")
    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0; got {args.seed}")
    check_scheduler_args(args)
    output_dir(args.out)  # now, not after a minute of simulation
    from steadyaim.analysis.reproduce import run_reproduction
    from steadyaim.report.reproduce import format_pointing, format_table2, write_outputs

    t0 = time.perf_counter()
    bar = not args.json and sys.stderr.isatty()
    if args.runs > 10 * DEFAULT_RUNS and not bar:  # long and no bar: say so at once
        print(f"steadyaim: warning: --runs {args.runs} is {args.runs / DEFAULT_RUNS:.0f} times "
              "the default; this takes correspondingly long", file=sys.stderr)
    with scheduler_session(args.scheduler, args.workers) as sched:  # one cluster for both
        with counting_bar(bar, "reproduce (Monte-Carlo flights)", "flight") as progress:
            rep = run_reproduction(runs=args.runs, seed=args.seed, progress=progress,
                                   scheduler=sched, workers=args.workers)
        written = write_outputs(rep, args.out, figures=not args.no_figures, scheduler=sched)
    elapsed = time.perf_counter() - t0
    if args.json:
        print_json(
            {
                "table2": rep.table2,
                "pointing": rep.pointing,
                "meta": rep.meta,
                "out_dir": args.out,
                "files": written["files"],
                "elapsed_s": elapsed,
            }
        )
    else:
        em = ", ".join(f"{w}: {n}" for w, n in rep.meta["error_model"].items())
        print(f"error model (sensor errors simulated): {em} (docs/simulation.md)")
        print(format_table2(rep.table2, args.runs))
        print()
        print(format_pointing(rep.pointing))
        print(
            f"wrote {len(written['files'])} files to {args.out}/ (report.md, table2.json, "
            f"table2.csv, pointing.json, PNGs) in {elapsed:.1f} s"
        )
    return 0
