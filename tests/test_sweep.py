"""``steadyaim sweep``: SPEC validation, one run == the stabilize pipeline, serial == Dask bit
for bit on a real LocalCluster (127.0.0.1), a worker killed mid-run loses nothing, resume,
errors recorded."""

from __future__ import annotations

import json
import math
import os
import signal
import statistics

import numpy as np
import pyarrow.parquet as pq
import pytest

from steadyaim.analysis import sweep as sw
from steadyaim.cli import main

# a short flight: 2 s lead-in, 0.6 s window, so a closed-loop run costs ~0.05 s
SPEC = """
base = "strong"
duration_s = 0.6
seeds = {seeds}
pipeline = "{pipeline}"
[axes]
filter = {filters}
mount_error_deg = [0.0, 0.5]
"simulation.lead_in_s" = [2.0]
"""


def _spec(tmp_path, *, seeds=2, pipeline="closed_loop", filters='["cv", "none"]', name="s.toml"):
    p = tmp_path / name
    p.write_text(SPEC.format(seeds=seeds, pipeline=pipeline, filters=filters))
    return p


def _rows(path):
    t = pq.read_table(path)
    return sorted(t.drop(["runtime_s"]).to_pylist(), key=lambda r: (r["cell"], r["seed"]))


# ---------------------------------------------------------------------------- validation


@pytest.mark.parametrize("text, needle", [
    ('seeds = 2\n[axes]\nfilter = ["cv"]', "missing field 'base'"),
    ('base = "strong"\nseeds = 2\nsede = 1\n[axes]\nfilter = ["cv"]', "unknown field 'sede'"),
    ('base = "storm"\nseeds = 2\n[axes]\nfilter = ["cv"]', "base must be 'weak' or 'strong'"),
    ('base = "strong"\nseeds = 0\n[axes]\nfilter = ["cv"]', "seeds must be an integer"),
    ('base = "strong"\nseeds = 2\npipeline = "fast"\n[axes]\nfilter = ["cv"]',
     "pipeline must be one of"),
    ('base = "strong"\nseeds = 2\n[axes]\nfilter = ["adaptive"]',
     "axes.filter must be one of 'cv', 'paper', 'none' for pipeline 'closed_loop'"),
    ('base = "strong"\nseeds = 2\n[axes]\nfilter = []', "axes.filter must be a non-empty list"),
    ('base = "strong"\nseeds = 2\n[axes]\nfilter = ["cv", "cv"]', "lists a value twice"),
    ('base = "strong"\nseeds = 2\n[axes]\nwind_speed = [1.0]', "axes.wind_speed: unknown setting"),
    ('base = "strong"\nseeds = 2\n[axes]\n"wind.w20_mps" = [5.0, -1.0]',
     "axes.wind.w20_mps[1]: wind.w20_mps must be >= 0; got -1.0"),
    ('base = "strong"\nseeds = 2\n[axes.wind]\nw20_mps = [5.0, "x"]',
     "axes.wind.w20_mps[1]: wind.w20_mps must be a number"),
    ('base = "strong"\nseeds = 2\n[axes]\nmount_error_deg = [200.0]', "within ±180"),
    ('base = "strong"\nseeds = 2\npipeline = "open_loop"\n[axes]\ncontrol_rate_hz = [500.0]',
     "applies to pipeline 'closed_loop' only"),
    ('base = "strong"\nseeds = 2\nduration_s = -1\n[axes]\nfilter = ["cv"]', "duration_s must"),
    ('base = "strong"\nseeds = 2\n[axes]\n"scenario.name" = ["x"]', "unknown setting"),
])
def test_bad_spec_names_the_field(tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match="sweep spec bad.toml") as e:
        sw.load_sweep_spec(p)
    assert needle in str(e.value)


def test_bad_spec_cli_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('base = "strong"\nseeds = 2\n[axes]\nfilter = ["kalman"]')
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--scheduler", "none"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("steadyaim: error: sweep spec bad.toml: axes.filter")
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--scheduler", "tcp:/x"]) == 2
    assert "--scheduler must be" in capsys.readouterr().err


def test_grid_is_the_product_of_the_axes(tmp_path):
    spec = sw.load_sweep_spec(_spec(tmp_path, seeds=3))
    cells = spec.cells()
    assert len(cells) == 2 * 2 * 1
    assert {(c["filter"], c["mount_error_deg"]) for c in cells} == {
        ("cv", 0.0), ("cv", 0.5), ("none", 0.0), ("none", 0.5)}
    assert len(spec.runs()) == 12
    assert {s for _, _, s in spec.runs()} == {0, 1, 2}


# ---------------------------------------------------------------------------- one run


def test_one_run_is_the_stabilize_pipeline(tmp_path):
    """Oracle: the row's metrics are those of simulate_closed_loop on the same flight, with the
    assumed mount built independently (yaw error added to the true mount)."""
    from steadyaim.analysis.closed_loop import simulate_closed_loop
    from steadyaim.geometry.rotations import mount_matrix
    from steadyaim.sim import preset_scenario, simulate_flight

    spec = sw.load_sweep_spec(_spec(tmp_path))
    cell = {"filter": "cv", "mount_error_deg": 0.5, "simulation.lead_in_s": 2.0}
    row = sw.run_one(sw.RunTask(spec.base_data, "closed_loop", 1, cell, 1))
    assert row["error"] is None
    sc = preset_scenario("strong").replace(lead_in=2.0, duration=0.6)
    fl = simulate_flight(sc, seed=1)
    mount = mount_matrix(np.degrees(sc.mount) + [0.5, 0, 0], sequence=sc.mount_sequence,
                         degrees=True)
    ref = simulate_closed_loop(fl, mount=mount).metrics()
    for k in sw.METRICS:
        assert row[k] == ref[k]
    # the mount error shows: a 0.5 deg rotation moves the line of sight by at most 8.727 mrad
    # (triangle inequality on top of the run without it)
    row0 = sw.run_one(sw.RunTask(spec.base_data, "closed_loop", 0, {**cell, "mount_error_deg":
                                                                   0.0}, 1))
    assert 5 * row0["los_error_rms_mrad"] < row["los_error_rms_mrad"]
    assert row["los_error_max_mrad"] <= math.radians(0.5) * 1e3 + row0["los_error_max_mrad"]


def test_open_loop_paper_is_paper_open_loop(tmp_path):
    from steadyaim.analysis.closed_loop import paper_open_loop
    from steadyaim.sim import preset_scenario, simulate_flight

    spec = sw.load_sweep_spec(_spec(tmp_path, pipeline="open_loop", filters='["paper"]'))
    cell = {"filter": "paper", "mount_error_deg": 0.0, "simulation.lead_in_s": 2.0}
    row = sw.run_one(sw.RunTask(spec.base_data, "open_loop", 0, cell, 3))
    fl = simulate_flight(preset_scenario("strong").replace(lead_in=2.0, duration=0.6), seed=3)
    m = paper_open_loop(fl).metrics()
    assert row["los_error_rms_mrad"] == m["los_error_rms_mrad"]
    assert math.isnan(row["torque_saturation_fraction"])


def test_a_run_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    import steadyaim.sim.flight as flight_mod

    real = flight_mod.simulate_flight

    def flaky(sc, *, seed, duration=None):
        if seed == 1:
            raise RuntimeError("boom on seed 1")
        return real(sc, seed=seed, duration=duration)

    monkeypatch.setattr(flight_mod, "simulate_flight", flaky)
    spec = sw.load_sweep_spec(_spec(tmp_path, filters='["none"]'))
    res = sw.run_sweep(spec, tmp_path / "o", scheduler="none")
    assert res["runs"] == 4 and res["failed"] == 2
    rows = _rows(tmp_path / "o" / "results.parquet")
    for r in rows:
        if r["seed"] == 1:
            assert r["error"] == "RuntimeError: boom on seed 1"
            assert math.isnan(r["los_error_rms_mrad"])
        else:
            assert r["error"] is None and r["los_error_rms_mrad"] > 0
    # resume: the failed rows are run again (now they succeed), the others are skipped
    monkeypatch.setattr(flight_mod, "simulate_flight", real)
    res = sw.run_sweep(spec, tmp_path / "o", scheduler="none")
    assert (res["ran"], res["skipped"], res["failed"]) == (2, 2, 0)


def test_resume_skips_finished_rows_and_matches_a_fresh_run(tmp_path):
    d = tmp_path / "o"
    r1 = sw.run_sweep(sw.load_sweep_spec(_spec(tmp_path, seeds=1, filters='["none"]')), d,
                      scheduler="none")
    assert (r1["ran"], r1["skipped"]) == (2, 0)
    # the same sweep with one more seed and one more filter: only the new rows run
    spec2 = sw.load_sweep_spec(_spec(tmp_path, seeds=2, filters='["none", "cv"]'))
    r2 = sw.run_sweep(spec2, d, scheduler="none")
    assert (r2["ran"], r2["skipped"], r2["runs"]) == (6, 2, 8)
    fresh = sw.run_sweep(spec2, tmp_path / "fresh", scheduler="none")
    assert fresh["ran"] == 8
    assert _rows(d / "results.parquet") == _rows(tmp_path / "fresh" / "results.parquet")
    # another base is refused, not mixed in
    other = tmp_path / "w.toml"
    other.write_text(SPEC.format(seeds=1, pipeline="closed_loop", filters='["none"]')
                     .replace('"strong"', '"weak"'))
    with pytest.raises(ValueError, match="holds a sweep with another base"):
        sw.run_sweep(sw.load_sweep_spec(other), d, scheduler="none")


def test_cli_outputs_and_summary_statistics(tmp_path, capsys, saved_figures):
    spec = _spec(tmp_path, seeds=3, pipeline="open_loop", filters='["paper", "cv"]')
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "none", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert (res["runs"], res["cells"], res["failed"]) == (12, 4, 0)
    t = pq.read_table(out / "results.parquet")
    assert set(t.column_names) >= {"filter", "mount_error_deg", "simulation.lead_in_s", "seed",
                                   "los_error_rms_mrad", "los_error_p95_mrad",
                                   "los_error_max_mrad", "torque_saturation_fraction",
                                   "runtime_s", "error"}
    rows = t.to_pylist()
    import csv

    summ = list(csv.DictReader((out / "summary.csv").open()))
    assert len(summ) == 4
    from scipy.stats import t as student

    for s in summ:
        v = [r["los_error_rms_mrad"] for r in rows
             if r["filter"] == s["filter"] and r["mount_error_deg"] == float(s["mount_error_deg"])]
        assert len(v) == 3 == int(s["n"])
        m, sd = statistics.fmean(v), statistics.stdev(v)
        assert float(s["los_error_rms_mrad_mean"]) == pytest.approx(m, rel=1e-12)
        assert float(s["los_error_rms_mrad_std"]) == pytest.approx(sd, rel=1e-12)
        half = student.ppf(0.975, 2) * sd / math.sqrt(3)  # 4.303 sd / sqrt(3)
        assert float(s["los_error_rms_mrad_ci95_hi"]) == pytest.approx(m + half, rel=1e-12)
        assert float(s["los_error_rms_mrad_ci95_lo"]) == pytest.approx(m - half, rel=1e-12)
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # one heat-map panel (plus its colour bar) per pair of the three axes; with one lead-in
    # value the filter x mount panel's cells are summary.csv's means, and every panel
    # averages the same balanced cells
    fig = saved_figures["sweep.png"]
    heat = {(a.get_xlabel(), a.get_ylabel()): a for a in fig.axes if a.images}
    assert set(heat) == {("filter", "mount_error_deg"), ("filter", "simulation.lead_in_s"),
                         ("mount_error_deg", "simulation.lead_in_s")}
    means = [float(s["los_error_rms_mrad_mean"]) for s in summ]
    grid = np.asarray(heat[("filter", "mount_error_deg")].images[0].get_array())
    assert grid.shape == (2, 2)
    assert sorted(grid.ravel().tolist()) == pytest.approx(sorted(means), rel=1e-12)
    for ax in heat.values():
        g = np.asarray(ax.images[0].get_array(), dtype=float)
        assert np.nanmean(g) == pytest.approx(statistics.fmean(means), rel=1e-12)
    assert sum(a.get_ylabel() == "los_error_rms_mrad (mean)" for a in fig.axes) == 3  # bars
    # a second run into the same directory skips every row
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "none", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert (res["ran"], res["skipped"]) == (0, 12)


def test_a_small_local_sweep_runs_serially_and_says_so_in_one_line(tmp_path, capsys):
    spec = _spec(tmp_path, seeds=2)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "l"), "--scheduler", "local",
                 "--no-figures", "--json"]) == 0
    cap = capsys.readouterr()
    res = json.loads(cap.out)
    assert res["scheduler_used"] == "none" and res["failed"] == 0
    assert len(cap.err.splitlines()) == 1 and "serially" in cap.err
    assert main(["sweep", str(spec), "--out", str(tmp_path / "n"), "--scheduler", "none",
                 "--no-figures", "--json"]) == 0
    assert "serially" not in capsys.readouterr().err
    assert _rows(tmp_path / "l" / "results.parquet") == _rows(tmp_path / "n" / "results.parquet")


@pytest.mark.parametrize("run_s", [0.003, 0.3, 3.0])
def test_local_is_chosen_when_it_pays_and_runs_are_batched_into_balanced_tasks(
        tmp_path, monkeypatch, run_s):
    """The choice and the task size follow from the estimate: serial when the work is below
    LOCAL_START_S * W / (W - 1); else tasks of ~TASK_S, at least 4 per worker."""
    from steadyaim.analysis import _dask

    spec = sw.load_sweep_spec(_spec(tmp_path, seeds=25))  # 100 runs, 2.6 s simulated each
    monkeypatch.setattr(sw, "RUN_S_PER_SIM_S", run_s / 2.6)
    seen = {}
    real = _dask.run_tasks

    def fake(fn, items, *, scheduler, batch, **kw):
        seen.update(scheduler=scheduler, batch=batch)
        return real(fn, items, scheduler="none", **kw)

    monkeypatch.setattr(_dask, "run_tasks", fake)
    monkeypatch.setattr(_dask, "default_workers", lambda: 2)
    res = sw.run_sweep(spec, tmp_path / "o", scheduler="local")
    est = 100 * run_s
    assert (seen["scheduler"] == "none") == (est <= 2 * sw.LOCAL_START_S)
    assert res["scheduler_used"] == seen["scheduler"] and res["runs_per_task"] == seen["batch"]
    assert (res["note"] is not None) == (seen["scheduler"] == "none")
    n_tasks = math.ceil(100 / seen["batch"])
    assert n_tasks >= 4 * 2
    assert seen["batch"] == 1 or seen["batch"] * run_s <= 1.5 * sw.TASK_S


# ---------------------------------------------------------------------------- on Dask


@pytest.fixture(scope="module")
def client():
    """A real 2-process LocalCluster on 127.0.0.1, closed (workers ended) after the tests."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=50,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _pid_square(x):
    import time

    time.sleep(0.1)
    return os.getpid(), x * x


def _fresh(code: str, timeout: float = 300.0):
    """The JSON ``code`` prints, run in a new interpreter with this folder on its path: the
    forked path runs only in a process with no other thread, which a pytest worker (Dask
    clients, servers of other tests) need not be; ``threading.active_count() == 1`` there is
    checked first so that the test cannot pass on the cluster fallback."""
    import subprocess
    import sys
    from pathlib import Path

    here = str(Path(__file__).parent)
    pre = (f"import json, os, sys, threading\nsys.path.insert(0, {here!r})\n"
           "assert threading.active_count() == 1\n")
    r = subprocess.run([sys.executable, "-c", pre + code], capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("batch", [1, 3])
def test_forked_runs_here_and_on_a_forked_child(batch):
    """run_tasks(forked=True) on "local": this process and a child forked from it share the
    items; every result in item order, each exactly once, both processes used."""
    got = _fresh(f"""
from test_sweep import _pid_square
from steadyaim.analysis._dask import run_tasks
seen = []
out = run_tasks(_pid_square, range(60), scheduler="local", workers=2, batch={batch},
                forked=True, on_result=lambda i, r: seen.append(i))
print(json.dumps({{"pid": os.getpid(), "out": out, "seen": seen}}))
""")
    out = got["out"]
    assert [r[1] for r in out] == [x * x for x in range(60)]
    assert sorted(got["seen"]) == list(range(60))
    pids = {pid for pid, _ in out}
    assert got["pid"] in pids and len(pids) == 2


def _kill_child_at(x, *, parent, marker, always):
    """x * x; but item 0 (the first a child gets) kills the forked process running it: once
    (``marker`` is written first) or every time."""
    if x == 0 and os.getpid() != parent and (always or not os.path.exists(marker)):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return x * x


def test_forked_child_killed_mid_batch_loses_nothing(tmp_path):
    """A child SIGKILLed mid-batch: a new one is forked and the batch runs again, every
    result as serial; an item that kills every child it runs on is a TaskFailed after
    ALLOWED_FAILURES re-runs, the others are results."""
    from steadyaim.analysis import _dask

    got = _fresh(f"""
import functools
from test_sweep import _kill_child_at
from steadyaim.analysis import _dask
once = functools.partial(_kill_child_at, parent=os.getpid(), marker={str(tmp_path / "m")!r},
                         always=False)
a = _dask.run_tasks(once, range(40), scheduler="local", workers=2, batch=3, forked=True)
always = functools.partial(_kill_child_at, parent=os.getpid(), marker={str(tmp_path / "m2")!r},
                           always=True)
b = _dask.run_tasks(always, range(40), scheduler="local", workers=3, batch=1, forked=True)
err = b[0].error if isinstance(b[0], _dask.TaskFailed) else None
print(json.dumps({{"a": a, "b_err": err, "b_rest": b[1:]}}))
""")
    assert (tmp_path / "m").exists() and got["a"] == [x * x for x in range(40)]
    assert got["b_err"] is not None and "KilledWorker" in got["b_err"]
    assert f"died {_dask.ALLOWED_FAILURES + 1} times" in got["b_err"]
    assert got["b_rest"] == [x * x for x in range(1, 40)]


def test_run_sweep_on_local_forked_equals_serial(tmp_path):
    spec = sw.load_sweep_spec(_spec(tmp_path, seeds=25))
    ref = sw.run_sweep(spec, tmp_path / "serial", scheduler="none")
    res = _fresh(f"""
from steadyaim.analysis import sweep as sw
spec = sw.load_sweep_spec({str(tmp_path / "s.toml")!r})
res = sw.run_sweep(spec, {str(tmp_path / "local")!r}, scheduler="local", workers=2)
out = {{k: res[k] for k in ("scheduler_used", "note", "runs", "failed")}}
print(json.dumps({{**out, "dask": "distributed" in sys.modules}}))
""")
    assert not res["dask"]  # the forked path, not the cluster fallback
    assert res["scheduler_used"] == "local" and res["note"] is None
    assert (res["runs"], res["failed"]) == (ref["runs"], 0) == (100, 0)
    assert _rows(tmp_path / "local" / "results.parquet") == _rows(
        tmp_path / "serial" / "results.parquet")


def test_local_cluster_equals_serial_bit_for_bit_and_survives_a_killed_worker(tmp_path, client):
    spec = sw.load_sweep_spec(_spec(tmp_path, seeds=4))
    ref = sw.run_sweep(spec, tmp_path / "serial", scheduler="none")
    assert ref["failed"] == 0
    killed = []

    def kill_a_busy_worker(row):
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys]
        if not busy:
            return
        pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    res = sw.run_sweep(spec, tmp_path / "dask", scheduler=client,
                       on_row=kill_a_busy_worker)
    assert killed, "no worker was busy when the first row arrived"
    assert (res["runs"], res["ran"], res["failed"]) == (16, 16, 0)
    assert _rows(tmp_path / "dask" / "results.parquet") == _rows(
        tmp_path / "serial" / "results.parquet")
    # the nanny restarted the killed worker: two live workers, neither the killed pid
    client.wait_for_workers(2, timeout=30)
    assert killed[0] not in client.run(os.getpid).values()


def test_reproduce_and_stabilize_on_the_cluster_equal_serial(client, tmp_path, capsys):
    from steadyaim.analysis.closed_loop import compare_pipelines, compare_pipelines_on
    from steadyaim.analysis.reproduce import run_reproduction
    from steadyaim.sim import preset_scenario, simulate_flight

    a = run_reproduction(runs=2, scheduler="none")
    # by address, as `--scheduler tcp://HOST:PORT` connects to a running scheduler
    address = client.scheduler.address
    assert address.startswith("tcp://127.0.0.1:")
    b = run_reproduction(runs=2, scheduler=address)
    assert a.table2 == b.table2 and a.pointing == b.pointing
    for w in a.flights:
        assert np.array_equal(a.flights[w].attitude_ins, b.flights[w].attitude_ins)
        for k, v in a.pointing_single[w].items():
            assert np.array_equal(v, b.pointing_single[w][k])
    sc = preset_scenario("weak").replace(lead_in=1.0)
    ref = compare_pipelines(simulate_flight(sc, seed=4, duration=0.5), control_rate_hz=500.0)
    got = compare_pipelines_on(sc, seed=4, duration=0.5, scheduler=client,
                               control_rate_hz=500.0)
    assert got["metrics"] == ref["metrics"] and got["floors"] == ref["floors"]
    assert np.array_equal(got["results"]["closed_loop"].torque,
                          ref["results"]["closed_loop"].torque)
    for cmd in (["reproduce", "--runs", "2", "--out", str(tmp_path / "r")],
                ["stabilize", "--duration", "1"]):
        assert main([*cmd, "--scheduler", "tcp//nowhere"]) == 2
        assert "--scheduler must be 'none', 'local' or tcp://HOST:PORT" in capsys.readouterr().err


@pytest.mark.parametrize("base", ["/dev/zero", "."])
def test_base_and_spec_paths_follow_the_shared_input_rules(tmp_path, base):
    """A base scenario that is a device or a folder is refused by name before it is read
    (``/dev/zero`` was read until memory ran out), and so is a spec path that is one."""
    p = tmp_path / "s.toml"
    p.write_text(f'base = "{base}"\nseeds = 1\n[axes]\nfilter = ["cv"]\n')
    with pytest.raises(ValueError, match="base scenario .*(device|directory)"):
        sw.load_sweep_spec(p)
    with pytest.raises(ValueError, match="sweep spec .*(device|directory)"):
        sw.load_sweep_spec("/dev/zero" if base == "/dev/zero" else tmp_path)
