"""The tlog loader of two source trees, per file, interleaved: issue 25's tlog row before/after.

``python benchmarks/tlog_before_after.py BEFORE_SRC [ROUNDS] [--out NAME]``: in ROUNDS rounds
(default 5; the order of the two trees alternates per round) one child process per tree
(``PYTHONPATH`` its ``src``) times, on every tlog of ``benchmarks/bench_logread._tlogs``
(tests/data, then the shared SITL ones), ``load_log(p)`` as a user calls it (the format
detected, ``reader="auto"``; after 15 warm-up calls per file, so a tree that switches to the
fast reader once a process has read enough small tlogs has done so) and
``load_tlog(p, reader="fast")``, the median of 15 calls each. Per file it prints the median
over the rounds of each tree in MB/s and after / before (and the least loaded round's), with
the load average, and writes
both trees' figures to ``benchmarks/results/<date>-NAME.json`` (default
``logread-tlog-before-after``). The machine is shared: compare the ratios.
"""

from __future__ import annotations

import datetime
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

_CHILD = r"""
import json, statistics, sys, time
from pathlib import Path
from steadyaim.io.logs import LogFormatError, load_log, load_tlog
files = [Path(p) for p in json.loads(sys.argv[1])]

def med(fn, n=15):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        try:
            fn()
        except LogFormatError:  # a tlog without vehicle attitude: timed all the same
            pass
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)

out = {}
for p in files:
    refused = None
    for _ in range(15):
        try:
            load_log(p)
        except LogFormatError as e:
            refused = str(e).split(": ", 1)[-1]
    out[str(p)] = {"load_log": med(lambda: load_log(p)),
                   "load_tlog_fast": med(lambda: load_tlog(p, reader="fast")),
                   "refused": refused}
print(json.dumps(out))
"""


def main(argv=None) -> int:
    import argparse

    from bench_logread import _tlogs

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before_src")
    ap.add_argument("rounds", nargs="?", type=int, default=5)
    ap.add_argument("--out", default="logread-tlog-before-after")
    a = ap.parse_args(argv)
    trees = {"before": str(Path(a.before_src).resolve()), "after": str(HERE.parent / "src")}
    files = [p for _, fs in _tlogs() for p in fs]
    print(f"{len(files)} tlogs; load average {os.getloadavg()[0]:.1f}")
    runs: dict[str, list[dict]] = {"before": [], "after": []}
    for k in range(a.rounds):
        for tree in (("before", "after") if k % 2 == 0 else ("after", "before")):
            env = dict(os.environ, PYTHONPATH=trees[tree])
            r = subprocess.run([sys.executable, "-c", _CHILD, json.dumps([str(p) for p in files])],
                               env=env, capture_output=True, text=True, check=True)
            runs[tree].append(json.loads(r.stdout.strip().splitlines()[-1]))
        print(f"  round {k + 1}/{a.rounds}, load average {os.getloadavg()[0]:.1f}")
    rows = []
    for p in files:
        mb = p.stat().st_size / 1e6
        r = {"file": os.path.relpath(p, HERE.parent), "mb": mb,
             "refused": runs["after"][0][str(p)]["refused"]}
        for key in ("load_log", "load_tlog_fast"):
            for tree in ("before", "after"):
                r[f"{key}_{tree}_s"] = statistics.median(x[str(p)][key] for x in runs[tree])
                r[f"{key}_{tree}_mb_per_s"] = mb / r[f"{key}_{tree}_s"]
                # the least loaded round's median: nearer what a quiet machine gives
                r[f"{key}_{tree}_best_round_mb_per_s"] = mb / min(x[str(p)][key]
                                                                  for x in runs[tree])
            r[f"{key}_after_vs_before"] = r[f"{key}_before_s"] / r[f"{key}_after_s"]
        rows.append(r)
        print(f"  {p.name:28s} {mb * 1e3:6.0f} kB  load_log {r['load_log_before_mb_per_s']:6.1f}"
              f" -> {r['load_log_after_mb_per_s']:6.1f} MB/s ({r['load_log_after_vs_before']:.1f}x)"
              f"   load_tlog(fast) {r['load_tlog_fast_before_mb_per_s']:6.1f} -> "
              f"{r['load_tlog_fast_after_mb_per_s']:6.1f} MB/s "
              f"({r['load_tlog_fast_after_vs_before']:.1f}x); best round load_log "
              f"{r['load_log_before_best_round_mb_per_s']:.1f} -> "
              f"{r['load_log_after_best_round_mb_per_s']:.1f} MB/s"
              + (f"  [refused: {r['refused']}]" if r["refused"] else ""))
    commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    record = {"date": date, "commit": commit, "before_src": trees["before"],
              "rounds": a.rounds, "load_average_after": list(os.getloadavg()), "files": rows,
              "command": " ".join(["python", "benchmarks/tlog_before_after.py",
                                   *(argv or sys.argv[1:])])}
    out = HERE / "results" / f"{date[:10]}-{a.out}.json"
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {out.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
