"""Sweeps and fleets on Dask: ``--scheduler local`` (2 worker processes) against ``none``.

* sweep: 200 closed-loop runs (4 cells x 50 seeds of the strong-wind scenario, a
  ``duration_s`` window after its 15 s lead-in: 20 s as in the issue's example SPEC,
  2 s with ``--quick``) through ``run_sweep``, serially
  in-process and on a fresh LocalCluster (its start and the workers' imports are
  inside the timed region: that is what a user waits for). Goal: >= 1.7x.
* small sweep: 100 closed-loop runs of 8 s windows (2 x 2 cells x 25 seeds), as a user
  types it: ``steadyaim sweep SPEC --out DIR --scheduler local|none``, whole fresh
  processes timed from outside (interpreter start, imports, the cluster's start and
  shutdown, results.parquet, summary.csv and sweep.png), interleaved, median of 3.
  Goal (issue 27): local >= 1.7x none on 2 cores. ``python benchmarks/bench_sweep.py
  small`` runs this row alone into benchmarks/results/<date>-sweep-small.json.
* fleet: 200 logs (hard links to the shared logs of every format, cycled, in a
  temporary folder made here) through ``run_fleet``: logs/s and MB/s, serial
  and local; and serially once more with the DataFlash logs read by pymavlink
  (``STEADYAIM_DATAFLASH_READER=pymavlink``, the loader before issue 14's fast
  reader) to show what the fast reader does for a fleet.
* per task: the scheduler's overhead per task (no-op tasks on a running
  cluster) and the memory of one sweep run (worker RSS growth over its first run).

Results differ from run to run on a shared machine; the ratios are measured in
the same run.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from _timing import row

ROOT = Path(__file__).resolve().parents[1]


def _spec(duration: float, seeds: int) -> dict:
    """The sweep SPEC (as parsed TOML): 4 cells x ``seeds``."""
    return {"base": "strong", "duration_s": duration, "seeds": seeds, "pipeline": "closed_loop",
            "axes": {"filter": ["cv", "none"], "mount_error_deg": [0.0, 0.5]}}


def _shared_logs() -> list[Path]:
    for d in (ROOT.parent / "shared" / "data", ROOT.parent.parent / "shared" / "data",
              ROOT / "tests" / "data"):
        if d.is_dir():
            found = sorted(p for p in d.glob("*/*")
                           if p.suffix in (".ulg", ".bin", ".tlog", ".csv") and p.is_file()
                           and p.parent.name in ("px4", "ardupilot", "dji"))
            if found:
                return found
    return []


def _noop(x):
    return x


def _rss_task(_):
    """Worker RSS (MB) before and after one sweep run (first run in a fresh worker)."""
    import resource

    from steadyaim.analysis import sweep as sw

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    spec = sw.parse_sweep_spec({"base": "strong", "duration_s": 10.0, "seeds": 1,
                                "axes": {"filter": ["cv"]}})
    sw.run_one(sw.RunTask(spec.base_data, "closed_loop", 0, {"filter": "cv"}, 0))
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return before, after


def _bench_sweep(tmp: Path, runs: int, duration: float, repeat: int) -> list[dict]:
    import statistics

    from steadyaim.analysis import sweep as sw

    seeds = runs // 4
    spec = sw.parse_sweep_spec(_spec(duration, seeds))
    # warm this process (imports, compiled kernels) so serial pays no start-up
    sw.run_one(sw.RunTask(spec.base_data, "closed_loop", 0, spec.cells()[0], 0))
    times: dict[str, list[float]] = {"none": [], "local": []}
    n = 0
    for k in range(repeat):  # interleaved, so a change of the machine's load hits both
        for sched in ("none", "local"):
            t0 = time.perf_counter()
            r = sw.run_sweep(spec, tmp / f"{sched}{k}", scheduler=sched,
                             workers=2 if sched == "local" else None)
            times[sched].append(time.perf_counter() - t0)
            assert r["failed"] == 0 and r["ran"] == r["runs"]
            n = r["runs"]
    t_none, t_local = statistics.median(times["none"]), statistics.median(times["local"])
    out = [
        row(f"sweep {n} closed-loop runs ({duration:g} s window), none", t_none, per="sweep",
            n=n, runs_per_s=n / t_none),
        row(f"sweep {n} closed-loop runs ({duration:g} s window), local x2", t_local,
            per="sweep", n=n, runs_per_s=n / t_local, ratio_vs_none=t_none / t_local),
    ]
    print(f"  sweep speed-up local(2) / none: {t_none / t_local:.2f}x (goal >= 1.7x); "
          f"none {[round(t, 1) for t in times['none']]} s, local "
          f"{[round(t, 1) for t in times['local']]} s")
    return out


SMALL_SPEC = """\
base = "strong"
duration_s = 8.0
seeds = 25
pipeline = "closed_loop"
[axes]
filter = ["cv", "none"]
mount_error_deg = [0.0, 0.5]
"""


def _bench_small_sweep(tmp: Path, repeat: int) -> list[dict]:
    """The issue's 100 x 8 s sweep, whole ``steadyaim sweep`` processes timed from outside
    (this tree's code: PYTHONPATH is its src), none and local interleaved."""
    import statistics
    import subprocess

    spec = tmp / "small.toml"
    spec.write_text(SMALL_SPEC)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    times: dict[str, list[float]] = {"none": [], "local": []}
    loads = []
    for k in range(repeat):
        for sched in ("local", "none"):
            loads.append(os.getloadavg()[0])
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "steadyaim", "sweep", str(spec), "--out",
                            str(tmp / f"small_{sched}{k}"), "--scheduler", sched],
                           check=True, stdout=subprocess.DEVNULL, env=env)
            times[sched].append(time.perf_counter() - t0)
    t_none, t_local = statistics.median(times["none"]), statistics.median(times["local"])
    print(f"  small sweep (100 x 8 s) local / none: {t_none / t_local:.2f}x (goal >= 1.7x); "
          f"none {[round(t, 1) for t in times['none']]} s, local "
          f"{[round(t, 1) for t in times['local']]} s; 1-min load before each "
          f"{[round(x, 1) for x in loads]}")
    cmd = "steadyaim sweep small.toml --out DIR --scheduler {}"
    return [row("sweep 100 closed-loop runs (8 s window), steadyaim sweep, none", t_none,
                per="command", n=100, runs=times["none"], command=cmd.format("none")),
            row("sweep 100 closed-loop runs (8 s window), steadyaim sweep, local", t_local,
                per="command", n=100, runs=times["local"], ratio_vs_none=t_none / t_local,
                command=cmd.format("local"), load_1min_before=loads, spec=SMALL_SPEC)]


def _bench_cpu(tmp: Path, runs: int, duration: float) -> list[dict]:
    """CPU seconds per run: this process serially, and the two workers' own CPU on a local
    cluster. Independent of how much of the machine other work leaves us (on a shared
    machine with the kernel's per-session CPU grouping, extra worker processes of one
    session get no more CPU in total than one process), this is the parallel efficiency."""
    from distributed import Client

    from steadyaim.analysis import sweep as sw
    from steadyaim.analysis._dask import _local_cluster

    spec = sw.parse_sweep_spec(_spec(duration, runs // 4))
    c0 = time.process_time()
    sw.run_sweep(spec, tmp / "cpu_none", scheduler="none")
    cpu_none = time.process_time() - c0
    t0 = time.perf_counter()
    cluster = _local_cluster(2)
    client = Client(cluster)
    client.wait_for_workers(2)
    t_start = time.perf_counter() - t0
    try:
        before = client.run(time.process_time)
        c0 = time.process_time()
        r = sw.run_sweep(spec, tmp / "cpu_local", scheduler=client)
        main_cpu = time.process_time() - c0
        after = client.run(time.process_time)
    finally:
        client.close()
        cluster.close()
    n = r["runs"]
    workers = sum(after[k] - before[k] for k in after)
    print(f"  CPU per run: serial {cpu_none / n * 1e3:.0f} ms, local workers "
          f"{workers / n * 1e3:.0f} ms (+ {main_cpu / n * 1e3:.1f} ms in the client); "
          f"parallel efficiency {cpu_none / workers:.2f}; cluster start {t_start:.1f} s wall")
    return [{"name": f"CPU per run, {n} runs ({duration:g} s window)",
             "cpu_per_run_none_s": cpu_none / n, "cpu_per_run_workers_s": workers / n,
             "cpu_per_run_client_s": main_cpu / n, "parallel_efficiency": cpu_none / workers,
             "cluster_start_s": t_start}]


def _bench_reproduce(tmp: Path, repeat: int) -> list[dict]:
    """``steadyaim reproduce`` with its defaults (200 Monte-Carlo runs per wind case, the
    19 figures), as a user runs it: a fresh process each, serial and ``--scheduler local``
    interleaved. Goal: local <= 12 s on this 2-core machine."""
    import statistics
    import subprocess

    exe = [sys.executable, "-m", "steadyaim"]
    times: dict[str, list[float]] = {"none": [], "local": []}
    for k in range(repeat):
        for sched in ("none", "local"):
            t0 = time.perf_counter()
            subprocess.run([*exe, "reproduce", "--out", str(tmp / f"rep_{sched}{k}"),
                            "--scheduler", sched, "--json"], check=True,
                           stdout=subprocess.DEVNULL)
            times[sched].append(time.perf_counter() - t0)
    t_none, t_local = statistics.median(times["none"]), statistics.median(times["local"])
    print(f"  steadyaim reproduce: none {[round(t, 1) for t in times['none']]} s, local "
          f"{[round(t, 1) for t in times['local']]} s; local {t_local:.1f} s (goal <= 12 s), "
          f"{t_none / t_local:.2f}x")
    return [row("steadyaim reproduce (defaults, figures), none", t_none, per="command"),
            row("steadyaim reproduce (defaults, figures), --scheduler local", t_local,
                per="command", ratio_vs_none=t_none / t_local)]


def _bench_fleet(tmp: Path, n_logs: int) -> list[dict]:
    from steadyaim.analysis.fleet import run_fleet

    src = _shared_logs()
    d = tmp / "fleet"
    d.mkdir()
    for i in range(n_logs):
        p = src[i % len(src)]
        dst = d / f"{i:04d}_{p.name}"
        try:
            os.link(p, dst)
        except OSError:
            shutil.copy(p, dst)
    target = (47.3977, 8.5456, 500.0)
    out = []
    res = {}
    for sched in ("none", "local"):
        t0 = time.perf_counter()
        r = run_fleet([d], tmp / f"fo_{sched}", target=target, scheduler=sched,
                      workers=2 if sched == "local" else None)
        t = time.perf_counter() - t0
        res[sched] = t
        mb = r["bytes"] / 1e6
        out.append(row(f"fleet {r['logs']} logs ({mb:.0f} MB), {sched}", t, per="fleet",
                       n=r["logs"], logs_per_s=r["logs"] / t, mb_per_s=mb / t,
                       **({"ratio_vs_none": res["none"] / t} if sched == "local" else {})))
    from steadyaim.io.logs.dataflash import READER_ENV

    n_df = sum(p.suffix == ".bin" for p in d.iterdir())
    old = os.environ.get(READER_ENV)
    os.environ[READER_ENV] = "pymavlink"
    try:
        t0 = time.perf_counter()
        r = run_fleet([d], tmp / "fo_pymavlink", target=target, scheduler="none")
        t = time.perf_counter() - t0
    finally:
        if old is None:
            os.environ.pop(READER_ENV, None)
        else:
            os.environ[READER_ENV] = old
    mb = r["bytes"] / 1e6
    out.append(row(f"fleet {r['logs']} logs, none, its {n_df} DataFlash logs by pymavlink", t,
                   per="fleet", n=r["logs"], logs_per_s=r["logs"] / t, mb_per_s=mb / t,
                   fast_reader_speedup=t / res["none"]))
    return out


def _bench_overhead() -> list[dict]:
    from distributed import Client

    from steadyaim.analysis._dask import _local_cluster

    cluster = _local_cluster(2)
    client = Client(cluster)
    try:
        client.gather(client.map(_noop, range(50)))  # warm
        n = 1000
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        t = time.perf_counter() - t0
        rss = client.gather(client.map(_rss_task, range(2), pure=False))
    finally:
        client.close()
        cluster.close()
    out = [row(f"per-task overhead ({n} no-op tasks, local x2)", t / n, per="task")]
    for before, after in rss:
        print(f"  worker RSS {before:.0f} MB before, {after:.0f} MB after one 10 s sweep run "
              f"(+{after - before:.0f} MB)")
    out.append({"name": "worker peak RSS after one sweep run", "rss_mb": [a for _, a in rss],
                "rss_growth_mb": [a - b for b, a in rss]})
    return out


def run(quick: bool = False) -> list[dict]:
    tmp = Path(tempfile.mkdtemp(prefix="steadyaim-bench-sweep-"))
    try:
        out = _bench_overhead()
        # full: the example SPEC window (duration_s = 20, after the 15 s lead-in);
        # --quick: a 2 s window, a smoke run of the same code (cluster start weighs more)
        out += _bench_sweep(tmp, 200, 2.0 if quick else 20.0, 1 if quick else 2)
        out += _bench_small_sweep(tmp, 1 if quick else 3)
        out += _bench_cpu(tmp, 200 if quick else 100, 2.0 if quick else 20.0)
        out += _bench_reproduce(tmp, 1 if quick else 2)
        out += _bench_fleet(tmp, 200)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _small_main() -> None:
    """``python benchmarks/bench_sweep.py small``: the small-sweep rows alone, written as
    run.py writes a section (machine, load before and after) to <date>-sweep-small.json."""
    import json

    import run as runner

    machine = runner._machine()
    tmp = Path(tempfile.mkdtemp(prefix="steadyaim-bench-sweep-"))
    try:
        rows = _bench_small_sweep(tmp, 3)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    record = {"machine": machine, "load_average_after": runner._loadavg(),
              "command": "python benchmarks/bench_sweep.py small", "results": {"sweep": rows}}
    out = ROOT / "benchmarks" / "results" / f"{machine['date'][:10]}-sweep-small.json"
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    if sys.argv[1:] == ["small"]:
        _small_main()
    else:
        run()
