"""One command for every benchmark: ``python benchmarks/run.py [--quick] [SECTION ...]``.

Each section measures steadyaim and the libraries a user would pick instead in
the same run, and prints medians and ratios. Sections live in
``benchmarks/bench_<name>.py`` and expose ``run(quick: bool) -> list[dict]``;
each dict is one result row (``name``, ``median_s``, optional ``per``,
``ratio_vs``...). Every run writes its results with the machine it ran on (CPU,
cores, Python / numpy / numba / scipy versions, load average before and after, date)
to ``benchmarks/results/<date>-<name>.json`` (``name``: ``full``, or the sections
run, then ``-TAG`` for ``--tag TAG``, ``-quick`` for a smoke run) and to
``benchmarks/results/latest.json``; commit the dated file of a run whose figures you
quote, and point at it.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

#: Sections in the order they run.
SECTIONS: tuple[str, ...] = ("aim", "replay", "stepper", "kalman", "sim", "logread", "sweep",
                             "ahrs", "live", "startup", "reports", "sitl")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sections", nargs="*", help=f"subset of {', '.join(SECTIONS)}")
    ap.add_argument("--quick", action="store_true", help="fewer repeats (smoke run)")
    ap.add_argument("--tag", default="", help="appended to the result file's name "
                    "(e.g. 'wind': <date>-sitl-wind.json)")
    args = ap.parse_args(argv)
    chosen = args.sections or list(SECTIONS)
    unknown = set(chosen) - set(SECTIONS)
    if unknown:
        ap.error(f"unknown section(s): {', '.join(sorted(unknown))}")
    machine = _machine()
    print(
        f"steadyaim benchmarks on {machine['cpu']}, {machine['cores']} cores, "
        f"Python {machine['versions']['python']}, load average {machine['load_average_before']}"
    )
    results = {}
    for name in chosen:
        print(f"\n== {name} ==")
        t0 = time.perf_counter()
        results[name] = importlib.import_module(f"bench_{name}").run(args.quick)
        print(f"   ({time.perf_counter() - t0:.1f} s)")
    record = {"machine": machine, "load_average_after": _loadavg(),
              "command": " ".join(["python", "benchmarks/run.py", *(argv or sys.argv[1:])]),
              "results": results}
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    name = "full" if set(chosen) == set(SECTIONS) else "+".join(chosen)
    tag = f"-{args.tag}" if args.tag else ""
    dated = out / f"{machine['date'][:10]}-{name}{tag}{'-quick' if args.quick else ''}.json"
    for f in (dated, out / "latest.json"):
        f.write_text(json.dumps(record, indent=2) + "\n")
    print(f"\nwrote {dated.relative_to(HERE.parent)}")
    return 0


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _machine() -> dict:
    """What the figures depend on: CPU, cores, versions, how busy the machine was, when."""
    import datetime

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {"python": platform.python_version()}
    for mod in ("numpy", "numba", "scipy", "steadyaim"):
        try:
            versions[mod] = importlib.import_module(mod).__version__
        except Exception:  # a missing library is recorded, not fatal
            versions[mod] = None
    try:
        import subprocess

        commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "-C", str(HERE), "status", "--porcelain"],
                                    check=True, capture_output=True, text=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        commit, dirty = None, None
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "commit": commit,
        "uncommitted_changes": dirty,
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "versions": versions,
        "load_average_before": _loadavg(),
    }


if __name__ == "__main__":
    sys.exit(main())
