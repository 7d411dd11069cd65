"""Attitude -> set-point on the wire for two source trees and the bare forwarder, interleaved.

``python benchmarks/live_latency_before_after.py BEFORE_SRC [ROUNDS] [--seconds S]``: in
ROUNDS rounds (default 2; the order of the two trees alternates per round) ``steadyaim
serve`` at its defaults from BEFORE_SRC and from this checkout's ``src`` (``PYTHONPATH``),
then the bare pymavlink forwarder, each measured exactly as ``benchmarks/run.py live``
does (``bench_live._wire_latency``: a 1 s warm-up stream, then S s, default 20, of
attitude at 50 Hz, kernel time stamps on ``lo``; this process at SCHED_FIFO 5 where
allowed). Prints each run and the pooled median / p99 per case with the load average,
and writes them (with the machine, as run.py does) to
``benchmarks/results/<date>-live-latency-before-after.json``. Needs CAP_NET_RAW.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "src"))

import bench_live as B  # noqa: E402
import numpy as np  # noqa: E402
from run import _loadavg, _machine  # noqa: E402


def _serve_run(src: str, secs: float):
    os.environ["PYTHONPATH"] = src  # the serve process's tree
    dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.bind(("127.0.0.1", 0))
    proc, ap = B._serve(["--gimbal", f"udpout:127.0.0.1:{dev.getsockname()[1]}"])
    try:
        B._wire_latency(ap, dev, 1.0, 50.0, 284)  # warm up, the autopilot believed
        return B._wire_latency(ap, dev, secs, 50.0, 284)
    finally:
        proc.terminate()
        proc.wait(5)
        dev.close()


def _bare_run(secs: float):
    dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.bind(("127.0.0.1", 0))
    fw = subprocess.Popen([sys.executable, "-c", B._FORWARDER, str(dev.getsockname()[1])],
                          stdout=subprocess.PIPE)
    try:
        ap = int(fw.stdout.readline())
        B._wire_latency(ap, dev, 1.0, 50.0, 31, device_heartbeat=False)
        return B._wire_latency(ap, dev, secs, 50.0, 31, device_heartbeat=False)
    finally:
        fw.terminate()
        fw.wait(5)
        dev.close()


def _summary(x) -> dict:
    return {"samples": int(x.size), "median_s": float(np.median(x)),
            "p99_s": float(np.percentile(x, 99)), "max_s": float(x.max()),
            "over_1ms": int((x > 1e-3).sum())}


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before_src")
    ap.add_argument("rounds", nargs="?", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args(argv)
    machine = _machine()
    trees = {"before": str(Path(args.before_src).resolve()), "after": str(HERE.parent / "src")}
    if B._can_realtime():
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
    runs: dict = {"serve before": [], "serve after": [], "bare forwarder": []}
    pooled: dict = {k: [] for k in runs}
    print(f"load average {machine['load_average_before']}")
    for r in range(args.rounds):
        order = ["before", "after"] if r % 2 == 0 else ["after", "before"]
        cases = [(f"serve {t}", lambda t=t: _serve_run(trees[t], args.seconds)) for t in order]
        for name, fn in cases + [("bare forwarder", lambda: _bare_run(args.seconds))]:
            x, info = fn()
            s = _summary(x) | info | {"round": r, "load_average": _loadavg()}
            runs[name].append(s)
            pooled[name].append(x)
            print(f"  round {r} {name:15s} median {1e3 * s['median_s']:.3f} ms, p99 "
                  f"{1e3 * s['p99_s']:6.3f} ms, max {1e3 * s['max_s']:6.2f} ms, over 1 ms "
                  f"{s['over_1ms']}, timer stand-ins {s['stand_ins']}", flush=True)
    summary = {k: _summary(np.concatenate(v)) for k, v in pooled.items()}
    for k, s in summary.items():
        print(f"{k:15s} pooled: median {1e3 * s['median_s']:.3f} ms, p99 "
              f"{1e3 * s['p99_s']:.3f} ms, over 1 ms {s['over_1ms']} of {s['samples']}")
    out = HERE / "results" / f"{machine['date'][:10]}-live-latency-before-after.json"
    out.write_text(json.dumps({"machine": machine, "load_average_after": _loadavg(),
                               "command": " ".join(["python", *sys.argv]), "trees": trees,
                               "pooled": summary, "runs": runs}, indent=2) + "\n")
    print(f"wrote {out.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
