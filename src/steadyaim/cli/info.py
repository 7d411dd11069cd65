"""``steadyaim info LOG``: what a flight log holds (format, rates, gaps, GPS, gimbal)."""

from __future__ import annotations

import math
import os
import sys
import time
from typing import TextIO

from steadyaim.cli._common import print_json


def register(sub) -> None:
    p = sub.add_parser(
        "info",
        help="describe a flight log: format, stream rates, gaps, dropouts, GPS fixes, gimbal data",
        description="Describe a PX4 ULog, ArduPilot DataFlash .bin or text .log, MAVLink .tlog or "
        "DJI CSV "
        "flight log (format detected from the content).",
    )
    p.add_argument("log", metavar="LOG", help="flight log file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def progress_bar(enabled: bool, desc: str):
    """A ``progress(done, total)`` callback drawing a tqdm bar (percent) on stderr, or None.

    Drawn only when ``enabled`` and stderr is a terminal.
    """
    if not enabled or not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    # the loaders capture file descriptors 1 and 2 while the libraries parse (their prints
    # become warnings): draw the bar on a duplicate of the terminal's descriptor
    out: TextIO
    try:
        out = os.fdopen(os.dup(sys.stderr.fileno()), "w")
    except (AttributeError, OSError, ValueError):
        out = sys.stderr
    bar = tqdm(total=100, desc=desc, unit="%", leave=False, file=out)

    def cb(done: int, total: int) -> None:
        n = int(round(100 * min(max(done / total, 0.0), 1.0)))
        if n > bar.n:
            bar.update(n - bar.n)

    def close() -> None:
        bar.close()
        if out is not sys.stderr:
            out.close()

    return cb, close


def finite_json(o):
    """``o`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(o, dict):
        return {k: finite_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite_json(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def load_with_progress(path: str, quiet: bool):
    # the shared input layer: a regular file; parser prints become log warnings; a
    # parser failure on a damaged file is one line naming it (cli/_inputs.py)
    from steadyaim.cli._inputs import load_log_checked

    cb, close = progress_bar(not quiet, "parsing")
    t0 = time.perf_counter()
    try:
        log = load_log_checked(path, progress=cb)
    finally:
        close()
    return log, time.perf_counter() - t0


def run(args) -> int:
    from steadyaim.analysis.replay import describe_log

    log, parse_s = load_with_progress(args.log, args.json)
    d = describe_log(log)
    d["parse_time_s"] = parse_s
    if args.json:
        print_json(finite_json(d))
        return 0
    fmt = d["format"] + (f" ({d['dialect']}, {d['meta'].get('units')} units)" if d["dialect"]
                         else "")
    print(f"{d['path']}: {fmt}, {d['duration_s']:.1f} s, parsed in {parse_s:.2f} s")
    print(f"attitude: {d['attitude_samples']} samples from {d['attitude_source']}")
    for name, s in d["streams"].items():
        rate = f"{s['rate_hz']:.1f} Hz" if s["rate_hz"] else "-"
        line = (
            f"  {name:<9s} {s['source']:<34.34s} {s['count']:>7d} samples  {rate:>9s}  "
            f"{s['gaps']} gap(s)"
        )
        if s["gaps"]:
            line += f" (max {s['max_gap_s']:.3f} s)"
        if s["dropped_backwards"] or s["dropped_spikes"]:
            line += f", {s['dropped_backwards'] + s['dropped_spikes']} bad time stamp(s) dropped"
        print(line)
    dr = d["dropouts"]
    if dr["count"]:
        print(
            f"logger dropouts: {dr['count']}, total {dr['total_s']:.3f} s, max {dr['max_s']:.3f} s"
        )
    g = d["gps"]
    if g is None:
        print("GPS: none")
    else:
        fl = ", ".join(f"{k} {v}" for k, v in g["flags"].items() if v)
        sats = g.get("satellites")
        st = f"; satellites {sats['min']}-{sats['max']} (median {sats['median']:g})" if sats else ""
        print(f"GPS: {g['fixes']} fixes from {g['source']}, {g['usable']} usable ({fl}){st}")
    print(f"position on attitude samples: {d['position_valid_rows']} of {d['attitude_samples']}")
    alt = d["altitude"]
    print("altitude source: " + ", ".join(f"{k} {v} rows" for k, v in alt["rows"].items()))
    fu = alt.get("fused")
    if fu and "minus_gps_alt_m" in fu:
        dg = fu["minus_gps_alt_m"]
        print(
            f"  fused {fu['source']} minus GPS altitude: median {dg['median']:+.2f}"
            f" m over {dg['rows']} rows"
            + ("" if fu["accepted"] else " (not MSL: not used)")
        )
    ss = d["sessions"]
    print(f"boot sessions: {len(ss)}")
    if len(ss) > 1:
        for x in ss:
            print(
                f"  #{x['index']}: {x['attitude_samples']} attitude samples, "
                f"{x['start_s']:.3f}..{x['end_s']:.3f} s on the timeline "
                f"(boot clock {x['boot_start_s']:.3f}..{x['boot_end_s']:.3f} s, "
                f"placed by {x['placed_by']})"
            )
    gbs = d["gimbals"]
    if not gbs:
        print("gimbal: none")
    for gb in gbs:
        print(
            f"gimbal: {gb['samples']} samples from {gb['source']}, frame {gb['frame']}, "
            f"pitch {gb['pitch_deg']['min']:.1f}..{gb['pitch_deg']['max']:.1f} deg"
        )
    if d["gyro"]:
        print(f"gyro: {d['gyro']['samples']} samples from {d['gyro']['source']}")
    for w in d["warnings"]:
        print(f"warning: {w}")
    return 0
