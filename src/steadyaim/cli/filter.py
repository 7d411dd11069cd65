"""``steadyaim filter IN.csv --model paper|cv|adaptive``: Kalman-filter angle columns.

IN.csv has a header row, a time column in seconds (``time`` unless
``--time-column``) and angle columns in degrees (all other columns unless
``--columns``); an empty cell or ``nan`` is a dropout. OUT.csv has the time
column, every angle column filtered, and ``<name>_std`` columns with the 1σ
from the covariance P (degrees).
"""

from __future__ import annotations

import csv
import math
import sys
import warnings as _warnings

from steadyaim._validate import check_time_stamps, name_list
from steadyaim.cli._common import CLIError, print_json
from steadyaim.cli._inputs import out_file, print_warnings

#: Relative spread of the sample interval above which the per-sample models (paper,
#: adaptive) warn; the cv model follows the time stamps.
IRREGULAR = 0.05
#: Largest |angle| (degrees) accepted in the input CSV.
MAX_ANGLE_DEG = 1.0e6


def register(sub) -> None:
    p = sub.add_parser(
        "filter",
        help="Kalman-filter angle columns of a CSV (paper eqs. 24-30, Table 1)",
        description="Kalman-filter the angle columns (degrees) of a CSV with a time column "
        "(seconds). Models: paper (Table 1: Q = 1e-4 deg², R = 0.09 deg², P0 = 1 deg² per "
        "sample), cv (per-axis angle + rate, white-noise acceleration), adaptive (the paper's "
        "model with innovation-adaptive Q). Writes the filtered columns and <name>_std (1σ).",
    )
    p.add_argument("input", metavar="IN.csv", help="CSV with a header; time in s, angles in deg")
    p.add_argument("--model", choices=("paper", "cv", "adaptive"), default="paper",
                   help="filter model (default paper)")
    p.add_argument("--out", metavar="OUT.csv", type=out_file,
                   help="output CSV (default: standard output)")
    p.add_argument("--plot", metavar="OUT.png", type=out_file,
                   help="plot measured vs filtered ±1σ")
    p.add_argument("--time-column", default="time", metavar="NAME",
                   help="name of the time column, seconds (default 'time')")
    p.add_argument("--columns", metavar="A,B,...",
                   help="angle columns to filter (default: all but the time column)")
    p.add_argument("--q", type=float, metavar="DEG2",
                   help="process variance per sample, deg² (paper/adaptive; default 1e-4)")
    p.add_argument("--r", type=float, metavar="DEG2",
                   help="measurement variance, deg² (default 0.09)")
    p.add_argument("--p0", type=float, metavar="DEG2", help="initial angle variance, deg²")
    p.add_argument("--accel-psd", type=float, metavar="DEG2/S3",
                   help="cv: angular-acceleration spectral density, deg²/s³ (default 1e3)")
    p.add_argument("--gate", type=float, metavar="CHI2",
                   help="reject samples whose NIS exceeds this chi-square threshold")
    p.add_argument("--adapt", choices=("Q", "R"),
                   help="adaptive: inflate Q (track changes, default) or R (ride out bursts)")
    p.add_argument("--window", type=int, metavar="N", help="adaptive: innovation window (10)")
    p.add_argument("--smooth", action="store_true",
                   help="RTS-smoothed estimates (offline) instead of filtered ones")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.set_defaults(func=run)


def read_angle_csv(path: str, time_column: str = "time", columns: list[str] | None = None):
    """``(names, t (N,), angles (N, k) deg)`` from a CSV; empty / ``nan`` cells are NaN.

    The file goes through the shared rules (:func:`steadyaim.io.files.read_csv`:
    a regular, bounded UTF-8 file, no duplicate header, short rows warned about);
    an angle beyond ±1e6° is refused (no float that large is a meaningful angle
    in degrees: its fraction of a turn is gone).
    """
    import numpy as np

    from steadyaim.io.files import read_csv

    tab = read_csv(path, "input file")
    header, rows = tab.header, tab.rows
    for w in tab.warnings:
        _warnings.warn(w, stacklevel=2)
    lower = [h.lower() for h in header]
    if time_column.lower() not in lower:
        raise CLIError(f"{path} has no time column {time_column!r} (columns: "
                       f"{', '.join(header[:12])}{'...' if len(header) > 12 else ''}); "
                       "use --time-column")
    it = lower.index(time_column.lower())
    if columns is None:
        # an unnamed column with no cells is the trailing comma of many exporters
        idx = [i for i in range(len(header)) if i != it and not (
            header[i] == "" and not any(r[i] for r in rows))]
        unnamed = [i for i in idx if header[i] == ""]
        if unnamed:  # data under no name: which angle is it? never output a "" column
            raise CLIError(f"{path}: column {unnamed[0] + 1} has an empty header name but "
                           "holds values; name it (or choose columns with --columns)")
    else:
        missing = [c for c in columns if c not in header]
        if missing:
            raise CLIError(f"--columns: {', '.join(missing)} not in {path}")
        idx = [header.index(c) for c in columns]
        if it in idx:
            raise CLIError(f"--columns: {header[it]!r} is the time column, not an angle")
    if not idx:
        raise CLIError(f"{path} has no angle column besides {header[it]!r}")
    if not rows:
        raise CLIError(f"{path} has no data rows")
    want = [it] + idx
    data = np.empty((len(rows), len(want)))
    for r, row in enumerate(rows):
        for j, i in enumerate(want):
            cell = row[i]  # stripped, and every row as long as the header (read_csv)
            if cell == "" or cell.lower() == "nan":
                data[r, j] = np.nan
                continue
            try:
                data[r, j] = float(cell)
            except ValueError:
                raise CLIError(f"{path} row {tab.lines[r]}, column {header[i]!r}: not a number: "
                               f"{cell!r}") from None
            if math.isinf(data[r, j]):
                raise CLIError(f"{path} line {tab.lines[r]}, column {header[i]!r}: infinite value")
            if j > 0 and abs(data[r, j]) > MAX_ANGLE_DEG:
                raise CLIError(f"{path} line {tab.lines[r]}, column {header[i]!r}: {cell[:30]} is "
                               f"not an angle in degrees (|value| > {MAX_ANGLE_DEG:g})")
    t = data[:, 0]
    if not np.all(np.isfinite(t)):
        raise CLIError(f"{path}: the time column {header[it]!r} has empty or NaN cells")
    check_time_stamps(f"{path}: the time column {header[it]!r}", t)  # the API's bound
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        bad = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise CLIError(f"{path}: time must increase strictly (line {tab.lines[bad + 1]}: "
                       f"{t[bad + 1]} after {t[bad]})")
    if len(t) > 1 and not np.all(np.isfinite(np.diff(t))):
        raise CLIError(f"{path}: the time column {header[it]!r} spans more than a float can "
                       f"hold ({t.min():g} .. {t.max():g} s)")
    return header[it], [header[i] for i in idx], t, data[:, 1:]


def run(args) -> int:
    import numpy as np

    from steadyaim.estimation.kalman.api import _filter_angles
    from steadyaim.geometry.rotations import wrap_angle

    # "" and "a,a" are errors, not "all columns" or one column twice (issue 28)
    cols = name_list(args.columns, "--columns") if args.columns is not None else None
    with _warnings.catch_warnings(record=True) as caught:
        _warnings.simplefilter("always")
        tname, names, t, z = read_angle_csv(args.input, args.time_column, cols)
    N = len(t)
    dt = None
    warnings = [str(w.message) for w in caught]
    if N > 1:
        d = np.diff(t)
        dt = float(np.median(d))
        spread = float(np.max(np.abs(d - dt)) / dt)
        # cv takes the time stamps (Φ(dt), Q(dt) per step); the paper and adaptive models
        # are per sample (Table 1's Q is a variance per sample), so a gap is one step
        if args.model != "cv" and spread > IRREGULAR:
            warnings.append(f"irregular sampling (interval {d.min():.4g}..{d.max():.4g} s): "
                            f"the {args.model} model is per sample, each row is one step "
                            "(use --model cv to follow the time stamps)")
    elif args.model == "cv":
        raise CLIError(f"{args.input} has one sample; the cv model needs at least two samples "
                       "(for the sample time)")
    params = {k: getattr(args, k) for k in ("q", "r", "p0", "gate") if getattr(args, k) is not None}
    if args.model != "cv" and args.accel_psd is not None:
        raise CLIError(f"--accel-psd applies to the cv model only (not {args.model})")
    if args.model == "paper" and args.window is not None:
        raise CLIError("--window applies to the adaptive model only")
    if args.model != "adaptive" and args.adapt is not None:
        raise CLIError(f"--adapt applies to the adaptive model only (not {args.model})")
    if args.model == "cv":
        if args.q is not None:
            raise CLIError("--q does not apply to the cv model (use --accel-psd)")
        if args.window is not None:
            raise CLIError("--window applies to the adaptive model only")
        if args.accel_psd is not None:
            params["accel_psd"] = args.accel_psd
    if args.model == "adaptive":
        params["adapt"] = args.adapt or "Q"
        if args.window is not None:
            if not 1 <= args.window <= N:  # a window beyond the data is meaningless
                raise CLIError(f"--window must be within 1..{N} (the samples of "
                               f"{args.input}); got {args.window}")
            params["window"] = args.window
    for c in range(z.shape[1]):
        if not np.any(np.isfinite(z[:, c])):
            raise CLIError(f"{args.input}: column {names[c]!r} has no value")
    try:
        # t alone: the interval before t[0] is the median, dt above (t and dt exclude each other)
        est, std, res = _filter_angles(z, model=args.model, t=t, x0=None, degrees=True,
                                       smooth=args.smooth, unwrap=False, diagnostics=True,
                                       **params)
    except ValueError as e:  # a noise parameter out of range: name its option
        name = str(e).split(" ", 1)[0]
        if name in params:
            raise CLIError(f"--{name.replace('_', '-')}: {e}") from None
        raise CLIError(f"{args.input}: {e}") from None
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(std))):  # never NaN with exit 0
        raise CLIError(f"{args.input}: the filter produced non-finite estimates (time steps or "
                       "noise parameters too extreme for a float)")
    rejected = res.rejected
    nrej = int(rejected.any(axis=1).sum())
    print_warnings(warnings)
    header = [tname, *names, *[f"{n}_std" for n in names]]
    table = np.column_stack([t, est, std])
    if args.out:
        from steadyaim.io.files import open_output

        with open_output(args.out, "w", "--out", newline="") as f:
            _write_csv(f, header, table)
    elif not args.json:
        try:
            _write_csv(sys.stdout, header, table)
            sys.stdout.flush()
        except BrokenPipeError:  # e.g. piped into `head`
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
    if args.plot:
        plot_filter(args.plot, t, z, est, std, names, model=args.model, smooth=args.smooth)
    if args.json:
        resid = wrap_angle(z - est, degrees=True)
        rms = np.sqrt(np.nanmean(resid**2, axis=0))
        out = {
            "model": args.model,
            "samples": N,
            "dt_s": dt,
            "columns": names,
            "smoothed": bool(args.smooth),
            "final_deg": {n: float(est[-1, i]) for i, n in enumerate(names)},
            "final_std_deg": {n: float(std[-1, i]) for i, n in enumerate(names)},
            "rms_residual_deg": {n: float(v) for n, v in zip(names, rms)},
            "dropouts": int(np.sum(~np.isfinite(z))),
            "rejected_by_gate": nrej,
            "adapted_samples": int(np.sum(res.scale > 1.0)),
            "warnings": warnings,
            "out": args.out,
            "plot": args.plot,
        }
        print_json(out)
    elif args.out:
        print(f"filtered {N} samples x {len(names)} columns ({args.model}) -> {args.out}",
              file=sys.stderr)
    return 0


def _write_csv(f, header, table) -> None:
    w = csv.writer(f, lineterminator="\n")
    w.writerow(header)
    for row in table:
        w.writerow(["" if not math.isfinite(v) else f"{v:.10g}" for v in row])


def plot_filter(path, t, z, est, std, names, *, model="paper", smooth=False) -> None:
    """PNG: per column, measured vs estimate ±1σ (deg vs s), and the residual panel below.

    The residual panel shows ``measured − estimate`` with the ±1σ band of the
    estimate around zero, where the band is visible at any angle scale.
    """
    from steadyaim.report._figures import pyplot, save_figure

    plt = pyplot()

    k = len(names)
    fig, axes = plt.subplots(2 * k, 1, figsize=(10, 3.3 * k + 0.6), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1.2] * k})
    label = "RTS-smoothed" if smooth else "filtered"
    for i in range(k):
        ax, axr = axes[2 * i, 0], axes[2 * i + 1, 0]
        ax.plot(t, z[:, i], ".", ms=2.5, color="0.55", label="measured", zorder=1)
        ax.fill_between(t, est[:, i] - std[:, i], est[:, i] + std[:, i], color="C0", alpha=0.3,
                        lw=0, label="±1σ", zorder=2)
        ax.plot(t, est[:, i], "-", color="C0", lw=1.2, label=f"{label} ({model})", zorder=3)
        ax.set_ylabel(f"{names[i]} (deg)")
        ax.grid(True, alpha=0.3)
        if i == 0:
            ax.legend(loc="best", fontsize=8, ncol=3)
        res = (z[:, i] - est[:, i] + 180.0) % 360.0 - 180.0
        axr.fill_between(t, -std[:, i], std[:, i], color="C0", alpha=0.3, lw=0)
        axr.plot(t, res, ".", ms=2, color="0.4")
        axr.axhline(0.0, color="C0", lw=0.8)
        axr.set_ylabel("meas − est\n(deg)", fontsize=8)
        axr.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"steadyaim filter: {model} model, measured vs {label} ±1σ")
    fig.tight_layout()
    save_figure(fig, path, 120)
