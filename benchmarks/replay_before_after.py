"""Replay's aim + filter rows of two source trees, interleaved: the A/B of issue 21's replay row.

``python benchmarks/replay_before_after.py BEFORE_SRC [ROUNDS] [--quick]``: in ROUNDS rounds
(default 7; the order of the two trees alternates per round) one child process per tree
(``PYTHONPATH`` its ``src``) times ``bench_replay._chain`` — geodetic LOS, the attitude
filter, eqs. 15-19 of the raw and the filtered attitude, what ``replay()`` does after
parsing — with filter none / paper / cv at n = 10^4 and 10^6 (the DJI flight tiled, as
``benchmarks/run.py replay`` does), 3 timed calls after a warm-up per case. Per case it
prints the median over all rounds of each tree, the median of the per-round ratios
after / before with their quartiles, and the load average, and writes both trees' rows in
the format of ``benchmarks/run.py`` (``median_s`` the median over the rounds; the before
file's name ends ``-before-<commit>``). The machine is shared: re-run when the load
printed at the top is high.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CASES = [(n, f) for n in (10**4, 10**6) for f in ("none", "paper", "cv")]
REPEAT = 3

_CHILD = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from bench_replay import MOUNT, ROOT, _chain
from steadyaim.geometry.rotations import mount_matrix
from steadyaim.io.logs import load_log
base = load_log(ROOT / "tests/data/dji/phantom4pro_flight_part1.csv")
L3 = mount_matrix(MOUNT)
dt = float(np.median(np.diff(base.time)))
out = {}
for n, filt in json.loads(sys.argv[2]):
    reps = -(-n // len(base))
    cols = [np.ascontiguousarray(np.tile(a, reps)[:n])
            for a in (base.lat_deg, base.lon_deg, base.alt_m, base.yaw, base.pitch, base.roll)]
    number = 20 if n <= 10**4 else 1
    _chain(*cols, L3, dt, filt)
    ts = []
    for _ in range(int(sys.argv[3])):
        t0 = time.perf_counter()
        for _ in range(number):
            _chain(*cols, L3, dt, filt)
        ts.append((time.perf_counter() - t0) / number)
    out[f"{n}|{filt}"] = ts
print(json.dumps(out))
"""


def _child(src: str, cases) -> dict:
    env = dict(os.environ, PYTHONPATH=src)
    res = subprocess.run([sys.executable, "-c", _CHILD, str(HERE), json.dumps(cases),
                          str(REPEAT)], env=env, check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _commit(src: str) -> str:
    return subprocess.run(["git", "-C", src, "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()


def main(argv) -> int:
    sys.path.insert(0, str(HERE))
    from run import _loadavg, _machine

    quick = "--quick" in argv
    argv = [a for a in argv if a != "--quick"]
    before = str(Path(argv[0]).resolve())
    rounds = int(argv[1]) if len(argv) > 1 else 7
    after = str(HERE.parent / "src")
    cases = [c for c in CASES if not quick or c[0] <= 10**4]
    machine = _machine()
    print(f"before {before} ({_commit(before)[:7]}), after {after}; {rounds} rounds; load "
          f"{machine['load_average_before']}")
    times = {"before": {}, "after": {}}
    loads = []
    for r in range(rounds):
        order = ("before", "after") if r % 2 == 0 else ("after", "before")
        got = {side: _child(before if side == "before" else after, cases) for side in order}
        for side in order:
            for key, ts in got[side].items():
                times[side].setdefault(key, []).append(float(np.median(ts)))
        loads.append(_loadavg())
        print(f"  round {r + 1}/{rounds} load {loads[-1]}", flush=True)
    rows = {"before": [], "after": []}
    for n, filt in cases:
        key = f"{n}|{filt}"
        b, a = np.array(times["before"][key]), np.array(times["after"][key])
        q25, ratio, q75 = (float(x) for x in np.percentile(a / b, [25, 50, 75]))
        print(f"  aim+filter={filt:5s} n={n:<8d} before {np.median(b) * 1e3:8.2f} ms  after "
              f"{np.median(a) * 1e3:8.2f} ms  after/before {ratio:.2f} ({q25:.2f}-{q75:.2f})")
        for side, v in (("before", b), ("after", a)):
            extra = {"after_over_before": ratio, "after_over_before_q25": q25,
                     "after_over_before_q75": q75} if side == "after" else {}
            rows[side].append({"name": f"aim+filter={filt} n={n}", "median_s": float(np.median(v)),
                               "per": "call", "n": n, "samples_per_s": n / float(np.median(v)),
                               "rounds": rounds, "round_medians_s": [float(x) for x in v],
                               **extra})
    out = HERE / "results"
    tag = machine["date"][:10] + "-replay-ab" + ("-quick" if quick else "")
    argv_txt = " ".join(["python", "benchmarks/replay_before_after.py", *sys.argv[1:]])
    for side, path in (("after", out / f"{tag}.json"),
                       ("before", out / f"{tag}-before-{_commit(before)[:7]}.json")):
        m = dict(machine, commit=_commit(before if side == "before" else str(HERE.parent)))
        record = {"machine": m, "load_average_after": _loadavg(), "load_average_rounds": loads,
                  "command": argv_txt, "results": {"replay": rows[side]}}
        path.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {path.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
