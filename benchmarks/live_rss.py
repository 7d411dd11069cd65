"""``steadyaim serve`` over a long run: RSS every 10 s and CPU, external device and sim.

``python benchmarks/live_rss.py [MINUTES [TAG]]`` (default 20, issue 22): two serve processes at
the default options (``--rate 50``), one with an external gimbal (``--gimbal
udpout:...``: this process is the device, sending its HEARTBEAT at 2 Hz), one with
``--gimbal sim``; this process is their autopilot (system 1/1: HEARTBEAT at 1 Hz,
ATTITUDE_QUATERNION at 50 Hz to each: ``bench_live._feed``). Every 10 s it reads each process' VmRSS
(``/proc/PID/status``) and user+system CPU time (``/proc/PID/stat``). Writes
``benchmarks/results/<date>-live-rss[-TAG].json`` with the machine (as ``run.py``): the RSS
series, its least-squares slope (KiB per hour, over the run after the first minute, when
the start-up allocations are done) and the CPU fraction of one core over the run.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from bench_live import _cpu_s, _feed, _serve  # noqa: E402
from run import _loadavg, _machine  # noqa: E402


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for {pid}")


def main(minutes: float) -> int:
    seconds = 60.0 * minutes
    machine = _machine()
    dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.bind(("127.0.0.1", 0))
    cases = {"external": ["--gimbal", f"udpout:127.0.0.1:{dev.getsockname()[1]}"],
             "sim": ["--gimbal", "sim"]}
    procs = {}
    try:
        for name, extra in cases.items():
            procs[name] = _serve([*extra, "--duration", str(seconds + 60)])
        ports = [port for _, port in procs.values()]
        setpoints = 0  # GIMBAL_DEVICE_SET_ATTITUDE frames the external device received
        series = {name: [] for name in procs}
        t0 = time.perf_counter()
        cpu0 = {name: _cpu_s(p.pid) for name, (p, _) in procs.items()}
        k = 0
        next_sample = 0.0
        while True:
            el = time.perf_counter() - t0
            if el >= next_sample:
                for name, (p, _) in procs.items():
                    series[name].append((round(el, 2), _rss_kib(p.pid), _cpu_s(p.pid)))
                print(f"{el:7.0f} s " + " ".join(f"{n}: {s[-1][1]} KiB"
                                                for n, s in series.items()), flush=True)
                next_sample += 10.0
                if el >= seconds:
                    break
            k, sp, _ = _feed(ports, dev, next_sample - el, k0=k)
            setpoints += sp
        wall = time.perf_counter() - t0
        out = {"external_device_setpoints_per_s": setpoints / wall}
        print(f"external device: {setpoints / wall:.1f} set-points/s")
        for name, s in series.items():
            t = np.array([x[0] for x in s])
            rss = np.array([x[1] for x in s], dtype=float)
            keep = t >= 60.0
            slope = float(np.polyfit(t[keep], rss[keep], 1)[0] * 3600.0) if keep.sum() > 2 \
                else float("nan")
            cpu = (s[-1][2] - cpu0[name]) / wall
            out[name] = {"args": cases[name], "rss_kib_first": int(rss[0]),
                         "rss_kib_last": int(rss[-1]), "rss_kib_max": int(rss.max()),
                         "rss_slope_kib_per_hour_after_1min": slope, "cpu_fraction": cpu,
                         "series_t_s_rss_kib": [[x[0], x[1]] for x in s]}
            print(f"{name}: RSS {rss[0]:.0f} -> {rss[-1]:.0f} KiB, slope {slope:+.1f} KiB/h "
                  f"after the first minute, CPU {100 * cpu:.2f} % of one core")
    finally:
        for p, _ in procs.values():
            p.terminate()
            p.wait(5)
        dev.close()
    record = {"machine": machine, "load_average_after": _loadavg(),
              "command": " ".join(["python", "benchmarks/live_rss.py", *sys.argv[1:]]),
              "minutes": minutes, "results": {"live-rss": out}}
    tag = f"-{sys.argv[2]}" if len(sys.argv) > 2 else ""
    dest = HERE / "results" / f"{machine['date'][:10]}-live-rss{tag}.json"
    dest.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {dest.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(float(sys.argv[1]) if len(sys.argv) > 1 else 20.0))
