"""``steadyaim bench [RECORDING] [--out DIR] [--json]``: identify the bench gimbal plant.

The bench identification's command line: :func:`steadyaim.io.bench.load_bench_recording`
reads the recording, :mod:`steadyaim.control.identify` fits the plant and re-runs the
firmware loop on it, :mod:`steadyaim.report.identification` draws it.
"""

from __future__ import annotations

from pathlib import Path

from steadyaim.cli._common import CLIError, print_json
from steadyaim.cli._inputs import out_dir

__all__ = ["DEFAULT_RECORDING", "register", "run"]

#: The recording of a source checkout (``tests/data/gimbal_bench``, mmorub/gimbal2022
#: @faf7948): the default RECORDING, found only when steadyaim runs from its source tree.
DEFAULT_RECORDING = (Path(__file__).resolve().parents[3] / "tests" / "data" / "gimbal_bench"
                     / "closed_loop_step_response.txt")

_UNITS = {"gain": "deg/deg", "omega_n": "rad/s", "zeta": "", "delay_s": "s",
          "command_offset_deg": "deg"}


def register(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="identify the one-axis bench gimbal plant from a step-response recording",
        description="Fit the second-order-plus-dead-time model of the bench gimbal axis to a "
        "recording (text lines time_us,angle,rate,integrator,command) and re-run the bench "
        "firmware's closed loop on the fitted model.",
    )
    p.add_argument("file", nargs="?", metavar="RECORDING",
                   help="recording (default: tests/data/gimbal_bench/"
                   "closed_loop_step_response.txt of a source checkout)")
    p.add_argument("--out", metavar="DIR", type=out_dir, help="write bench_identification.png")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from steadyaim.cli.simulate import output_dir
    from steadyaim.control.identify import PARAM_NAMES, run_bench_identification
    from steadyaim.io.bench import load_bench_recording

    path = args.file
    if path is None:
        if not DEFAULT_RECORDING.is_file():
            raise CLIError("give RECORDING: the default recording (tests/data/gimbal_bench/"
                           "closed_loop_step_response.txt) is only in a source checkout")
        path = DEFAULT_RECORDING
    out = output_dir(args.out) if args.out is not None else None  # now, before the fit
    rec = load_bench_recording(path)
    res, closed_loop_deg, rep = run_bench_identification(rec)
    if out is not None:
        from steadyaim.report.identification import plot_identification

        png = out / "bench_identification.png"
        plot_identification(rec, res, png, closed_loop_deg=closed_loop_deg)
        rep["plot"] = str(png)
    if args.json:
        print_json(rep)
        return 0
    p, se = rep["parameters"], rep["stderr"]
    for k in PARAM_NAMES:
        print(f"  {k:<20s} {p[k]:12.6g} ± {se[k]:.2g} {_UNITS[k]}")
    print(f"  open-loop fit:   RMS {rep['rms_error_deg']:.4f} deg, max {rep['max_error_deg']:.4f}"
          f" deg over {rep['n_samples']} samples")
    print(f"  firmware re-run: RMS {rep['closed_loop_rms_error_deg']:.4f} deg, max "
          f"{rep['closed_loop_max_error_deg']:.4f} deg")
    if "plot" in rep:
        print(f"wrote {rep['plot']}")
    return 0
