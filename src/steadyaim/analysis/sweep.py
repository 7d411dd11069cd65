"""Parameter sweeps: seeded simulated runs over a grid of scenario and stabilisation settings.

A sweep SPEC (TOML: ``base``, ``duration_s``, ``seeds``, ``pipeline``, ``[axes]``) is
validated field by field like the scenario files (:func:`parse_sweep_spec`). One run,
:func:`run_one`, is a pure function of (cell, seed): the base scenario with the cell's keys
replaced, :func:`steadyaim.sim.simulate_flight` with that seed, then
:func:`~steadyaim.analysis.closed_loop.simulate_closed_loop` or the open-loop chain, scored
by :meth:`~steadyaim.analysis.closed_loop.PipelineResult.metrics`. :func:`run_sweep` runs
them on a scheduler (:mod:`steadyaim.analysis._dask`) into a
:class:`steadyaim.io.results.SweepStore`, skipping the rows that finished. The SPEC, the
axes (:data:`RUN_SETTINGS`) and the outputs: docs/scaling.md#steadyaim-sweep-spectoml---out-dir.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import sys
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np

from steadyaim._validate import MAX_CONFIG_BYTES
from steadyaim.analysis._dask import _CAN_FORK
from steadyaim.analysis._progress import Progress, check_progress
from steadyaim.io.files import read_toml
from steadyaim.sim.scenario import PRESETS, _preset_file, parse_scenario

__all__ = ["SweepSpec", "load_sweep_spec", "parse_sweep_spec", "run_one", "run_sweep",
           "METRICS", "PIPELINES", "RUN_SETTINGS", "summarize", "canonical"]

PIPELINES = ("closed_loop", "open_loop")
#: Filters per pipeline (first = default).
FILTERS = {"closed_loop": ("cv", "paper", "none"),
           "open_loop": ("paper", "cv", "adaptive", "none")}
#: Columns of results.parquet that come from a run.
METRICS = ("los_error_rms_mrad", "los_error_p95_mrad", "los_error_max_mrad",
           "torque_saturation_fraction")
#: Stabilisation settings that may be axes: name -> description.
RUN_SETTINGS = {
    "filter": "attitude filter (closed_loop: cv, paper, none; open_loop: paper, cv, adaptive, "
              "none)",
    "mount_error_deg": "yaw error of the mount the aiming assumes, deg",
    "control_rate_hz": "control loop rate (closed_loop), Hz",
    "use_gyro": "gyro given to the stepper (closed_loop), true/false",
    "accel_psd_deg2s3": "cv filter angular-acceleration spectral density, deg²/s³",
}
_TOP = ("base", "duration_s", "seeds", "pipeline", "axes")
_MAX_RUNS = 1_000_000
#: Serial seconds of a closed-loop run per simulated second (lead-in + window) on the
#: 2-core machine of benchmarks/results/2026-12-22-sweep-small.json (0.27 s for 15 + 8 s):
#: an estimate, used only to choose the task size and whether a local cluster pays.
RUN_S_PER_SIM_S = 0.012
#: Wall seconds ``--scheduler local`` costs before and after its runs. Where this process can
#: fork (``_dask._CAN_FORK``) it forks its W - 1 workers (``_dask._run_here_and_forked``):
#: a fork, and each child loads the compiled kernels from numba's cache as this process
#: does (~0.5 s); elsewhere a LocalCluster starts (its fork server's imports and kernel
#: loads, the scheduler and workers, their shutdown: ~3.5 s in
#: benchmarks/results/2026-12-22-sweep-small.json). Below ``LOCAL_START_S * W / (W - 1)``
#: seconds of estimated serial work, W workers cannot win it back, and the sweep runs serially.
LOCAL_START_S = 0.5 if _CAN_FORK else 3.5
#: Wall seconds of work per task (per batch a forked child gets) the batching aims at
#: (few tasks, still balanced).
TASK_S = 1.0


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (see the module docstring)."""

    base: str
    base_data: dict
    duration_s: float | None
    seeds: int
    pipeline: str
    axes: dict  # name -> tuple of values, in file order
    source: str = ""

    def cells(self) -> list[dict]:
        """Every cell of the grid (product of the axes, first axis slowest)."""
        names = list(self.axes)
        return [dict(zip(names, vals)) for vals in itertools.product(*self.axes.values())]

    def runs(self) -> list[tuple[int, dict, int]]:
        """``(cell_index, cell, seed)`` for every run."""
        return [(i, c, s) for i, c in enumerate(self.cells()) for s in range(self.seeds)]

    def fingerprint(self) -> dict:
        """What must match for a directory's rows to be reused (everything but the axes)."""
        h = hashlib.sha256(json.dumps(self.base_data, sort_keys=True).encode()).hexdigest()
        return {"base": self.base, "base_sha256": h, "duration_s": self.duration_s,
                "pipeline": self.pipeline}


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _set(data: dict, key: str, value) -> None:
    node = data
    parts = key.split(".")
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value


def _base_data(base: str, where: str, spec_dir: Path | None) -> tuple[str, dict]:
    if base in PRESETS:
        return base, tomllib.loads(resources.files("steadyaim").joinpath(_preset_file(base))
                                   .read_text())
    p = Path(base)
    if not p.is_absolute() and spec_dir is not None:
        p = spec_dir / p
    if not p.exists():
        raise ValueError(f"{where}: base must be {' or '.join(map(repr, PRESETS))} or a "
                         f"scenario file; {p} not found")
    # regular, bounded, UTF-8 TOML, as a scenario file given to any command
    data = read_toml(p, f"{where}: base scenario", max_bytes=MAX_CONFIG_BYTES)
    parse_scenario(data, where=f"{where}: base scenario {p.name}")
    return str(p), data


def _check_run_value(name: str, v, pipeline: str, where: str):
    def bad(msg):
        return ValueError(f"{where}: {msg}; got {v!r}")

    if name == "filter":
        if not isinstance(v, str) or v not in FILTERS[pipeline]:
            raise bad(f"axes.filter must be one of {', '.join(map(repr, FILTERS[pipeline]))} "
                      f"for pipeline {pipeline!r}")
        return v
    if name == "use_gyro":
        if not isinstance(v, bool):
            raise bad("axes.use_gyro must be true or false")
        if pipeline != "closed_loop":
            raise ValueError(f"{where}: axes.use_gyro applies to pipeline 'closed_loop' only")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise bad(f"axes.{name} must be a finite number")
    v = float(v)
    if name == "mount_error_deg" and not -180.0 <= v <= 180.0:
        raise bad("axes.mount_error_deg must be within ±180")
    if name == "control_rate_hz":
        if pipeline != "closed_loop":
            raise ValueError(f"{where}: axes.control_rate_hz applies to pipeline 'closed_loop' "
                             "only")
        if not 0 < v <= 1e5:
            raise bad("axes.control_rate_hz must be in (0, 1e5]")
    if name == "accel_psd_deg2s3" and not 0 < v <= 1e8:
        raise bad("axes.accel_psd_deg2s3 must be in (0, 1e8]")
    return v


def parse_sweep_spec(data: dict, *, where: str = "sweep spec",
                     spec_dir: Path | None = None) -> SweepSpec:
    """A :class:`SweepSpec` from parsed TOML; ValueError naming the first bad field."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: must be a TOML table")
    for k in data:
        if k not in _TOP:
            raise ValueError(f"{where}: unknown field {k!r} (the fields are "
                             f"{', '.join(_TOP)})")
    for k in ("base", "seeds", "axes"):
        if k not in data:
            raise ValueError(f"{where}: missing field {k!r}")
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise ValueError(f"{where}: base must be a preset name or a scenario file; got {base!r}")
    base, base_data = _base_data(base, where, spec_dir)
    pipeline = data.get("pipeline", "closed_loop")
    if pipeline not in PIPELINES:
        raise ValueError(f"{where}: pipeline must be one of {', '.join(map(repr, PIPELINES))}; "
                         f"got {pipeline!r}")
    seeds = data["seeds"]
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 100_000:
        raise ValueError(f"{where}: seeds must be an integer within 1..100000; got {seeds!r}")
    duration = data.get("duration_s")
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) \
                or not 0 < duration <= 3600:
            raise ValueError(f"{where}: duration_s must be a number in (0, 3600] s; "
                             f"got {duration!r}")
        duration = float(duration)
        base_data = copy.deepcopy(base_data)
        base_data["simulation"]["duration_s"] = duration
    axes_in = data["axes"]
    if not isinstance(axes_in, dict):
        raise ValueError(f"{where}: axes must be a table of lists")
    flat = _flatten(axes_in)
    if not flat:
        raise ValueError(f"{where}: axes must name at least one setting")
    scenario_keys = set(_flatten(base_data))
    axes: dict = {}
    n_cells = 1
    for name, values in flat.items():
        w = f"{where}: axes.{name}"
        if not isinstance(values, list) or not values:
            raise ValueError(f"{w} must be a non-empty list of values; got {values!r}")
        if name in RUN_SETTINGS:
            vals = [_check_run_value(name, v, pipeline, where) for v in values]
        elif name in scenario_keys and not name.startswith("scenario."):
            vals = []
            for i, v in enumerate(values):
                trial = copy.deepcopy(base_data)
                _set(trial, name, v)
                try:
                    parse_scenario(trial, where=f"{w}[{i}]")
                except ValueError as e:
                    # "...: axes.wind.w20_mps[1]: wind.w20_mps must be >= 0; got -1"
                    raise ValueError(str(e)) from None
                vals.append(v)
        else:
            raise ValueError(
                f"{w}: unknown setting (an axis is one of {', '.join(RUN_SETTINGS)} or a "
                "scenario key such as 'wind.w20_mps', see docs/simulation.md)")
        keys = [json.dumps(canonical(v)) for v in vals]
        if len(set(keys)) != len(keys):
            raise ValueError(f"{w} lists a value twice; got {values!r}")
        axes[name] = tuple(vals)
        n_cells *= len(vals)
    if n_cells * seeds > _MAX_RUNS:
        raise ValueError(f"{where}: {n_cells} cells x {seeds} seeds = {n_cells * seeds} runs; "
                         f"at most {_MAX_RUNS}")
    return SweepSpec(base=base, base_data=base_data, duration_s=duration, seeds=seeds,
                     pipeline=pipeline, axes=axes, source=where)


def load_sweep_spec(path) -> SweepSpec:
    """Read and validate a sweep SPEC file (ValueError naming the file and the field)."""
    data = read_toml(path, "sweep spec", max_bytes=MAX_CONFIG_BYTES)  # the shared input rules
    p = Path(path)
    return parse_sweep_spec(data, where=f"sweep spec {p.name}", spec_dir=p.parent)


# ----------------------------------------------------------------------------------------
# one run


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (small and picklable)."""

    base_data: dict
    pipeline: str
    cell_index: int
    cell: dict
    seed: int


def _scenario(base_data: dict, cell: dict):
    data = copy.deepcopy(base_data)
    for k, v in cell.items():
        if k not in RUN_SETTINGS:
            _set(data, k, v)
    return parse_scenario(data, where="sweep cell")


def _open_loop(flight, filt: str, mount, accel_psd):
    from steadyaim.analysis.closed_loop import ideal_servo_pipeline, paper_open_loop
    from steadyaim.estimation.kalman import filter_angles

    if filt == "paper":
        r = paper_open_loop(flight, mount=mount)
    elif filt == "cv":
        x = filter_angles(flight.attitude_ins, model="cv", dt=flight.dt, accel_psd=accel_psd,
                          r=float(np.mean(np.asarray(flight.scenario.ins_noise_std) ** 2)
                                  + flight.scenario.ins_error_std ** 2))
        r = ideal_servo_pipeline("open_loop", flight, x, mount)
    elif filt == "adaptive":
        r = ideal_servo_pipeline("open_loop", flight,
                                 filter_angles(flight.attitude_ins, model="adaptive"), mount)
    else:
        r = ideal_servo_pipeline("open_loop", flight, flight.attitude_ins, mount)
    return r.metrics()


def _closed_loop(flight, filt: str, mount, accel_psd, control_rate_hz, use_gyro):
    from steadyaim.analysis.closed_loop import default_kalman, paper_kalman, simulate_closed_loop

    if filt == "cv":
        kalman = default_kalman(flight, accel_psd=accel_psd)
    elif filt == "paper":
        kalman = paper_kalman(flight.scenario)
    else:
        kalman = None
    r = simulate_closed_loop(flight, kalman=kalman, control_rate_hz=control_rate_hz,
                             use_gyro=use_gyro, mount=mount)
    return r.metrics()


def run_one(task: RunTask) -> dict:
    """One sweep run: a row of results.parquet (its ``error`` set, metrics NaN, if it raised)."""
    from steadyaim.geometry.rotations import mount_matrix
    from steadyaim.sim.flight import simulate_flight

    t0 = time.perf_counter()
    try:
        sc = _scenario(task.base_data, task.cell)
        cell = task.cell
        filt = cell.get("filter", FILTERS[task.pipeline][0])
        mount = None
        if "mount_error_deg" in cell:
            a = np.asarray(sc.mount, dtype=float).copy()
            a[0] += math.radians(cell["mount_error_deg"])
            mount = mount_matrix(a, sequence=sc.mount_sequence)
        default_psd = 1e-3 if task.pipeline == "closed_loop" else 30.0 * (math.pi / 180) ** 2
        psd = (cell["accel_psd_deg2s3"] * (math.pi / 180) ** 2 if "accel_psd_deg2s3" in cell
               else default_psd)
        flight = simulate_flight(sc, seed=task.seed)
        if task.pipeline == "closed_loop":
            m = _closed_loop(flight, filt, mount, psd, cell.get("control_rate_hz", 1000.0),
                             cell.get("use_gyro", True))
        else:
            m = _open_loop(flight, filt, mount, psd)
        row = _row(task, None, **{k: float(m.get(k, math.nan)) for k in METRICS})
    except Exception as e:  # noqa: BLE001 - recorded in the row, the sweep goes on
        from steadyaim.analysis._dask import describe_error

        row = _row(task, describe_error(e))
    row["runtime_s"] = time.perf_counter() - t0
    return row


def _row(task: RunTask, error, **metrics) -> dict:
    """A row of results.parquet: the run's cell and seed, ``metrics`` (NaN when missing),
    ``runtime_s`` (NaN until set) and ``error``."""
    return {"cell": task.cell_index, **task.cell, "seed": task.seed,
            **{m: metrics.get(m, math.nan) for m in METRICS}, "runtime_s": math.nan,
            "error": error}


# ----------------------------------------------------------------------------------------
# the sweep


def canonical(v):
    """A value as it survives a round trip through Parquet (ints and floats alike)."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    return [canonical(x) for x in v]


def _row_key(row: dict, names) -> str:
    return json.dumps([canonical(row[n]) for n in names] + [int(row["seed"])])


def columns(names) -> list[str]:
    """The columns of a sweep's tables: ``cell``, the axes, ``seed``, :data:`METRICS`,
    ``runtime_s`` and ``error``."""
    return ["cell", *names, "seed", *METRICS, "runtime_s", "error"]


def run_sweep(spec: SweepSpec, out, *, scheduler="local", workers: int | None = None,
              progress: Progress | None = None, on_row=None) -> dict:
    """Run every (cell, seed) of ``spec`` not yet finished in ``out``; save the rows there.

    Parameters
    ----------
    spec : SweepSpec
    out : path or steadyaim.io.results.SweepStore
        Where the rows are kept (a path: the store's directory, docs/scaling.md). Rows
        the store already holds without an error are not run again.
    scheduler : "none", "local", "tcp://HOST:PORT" or a distributed.Client
    workers : int, optional
        Local cluster size (default one per core).
    progress : callable(done, total), optional
        Runs finished out of the runs to do (:data:`steadyaim.analysis.Progress`).
    on_row : callable(dict), optional
        Called with every new row as it arrives (in this process).

    Returns
    -------
    dict
        ``runs``, ``ran``, ``skipped``, ``failed``, ``cells``, ``elapsed_s``, ``files``,
        ``errors`` (up to 10 distinct), ``summary`` (:func:`summarize`).
    """
    from steadyaim.analysis._dask import TaskFailed, check_scheduler, default_workers, run_tasks
    from steadyaim.io.results import SweepStore

    check_scheduler(scheduler)
    progress = check_progress(progress)
    store = out if isinstance(out, SweepStore) else SweepStore(out)
    store.begin(spec.fingerprint(), spec.axes, spec.seeds)
    names = list(spec.axes)
    cols = columns(names)
    done: dict[str, dict] = {}
    for r in store.finished_rows():
        if all(n in r for n in names) and r.get("error") is None:
            done[_row_key(r, names)] = r
    todo, keep = [], []
    for ci, cell, seed in spec.runs():
        key = _row_key({**cell, "seed": seed}, names)
        if key in done:
            r = dict(done[key])
            r["cell"] = ci
            keep.append(r)
        else:
            todo.append(RunTask(spec.base_data, spec.pipeline, ci, cell, seed))

    est = sum(estimate_run_s(t.base_data, t.cell) for t in todo)
    n_workers = workers or default_workers()
    note = None
    if scheduler == "local" and workers is None and todo and (
            n_workers < 2 or est <= LOCAL_START_S * n_workers / (n_workers - 1)):
        note = (f"sweep: {len(todo)} runs of ~{est:.1f} s serial work in all, below what "
                f"{n_workers} local workers cost to start (~{LOCAL_START_S:g} s): running "
                "them serially (--scheduler none)")
        scheduler = "none"
    # runs batched into tasks of ~TASK_S (the cost per task stays small against short runs)
    # with at least 4 tasks per worker, so the last ones still spread over the workers
    batch = 1
    if todo and est > 0:
        batch = max(1, min(32, round(TASK_S * len(todo) / est), len(todo) // (4 * n_workers)))

    t0 = time.perf_counter()
    new: list[dict] = []
    buf: list[dict] = []
    last = [time.monotonic()]

    def flush():
        if buf:
            store.save_part(buf, cols)
            buf.clear()
        last[0] = time.monotonic()

    def got(i, r):
        if isinstance(r, TaskFailed):  # the worker died too often: record it, go on
            r = _row(todo[i], r.error)
        new.append(r)
        buf.append(r)
        if on_row is not None:
            on_row(r)
        if len(buf) >= 256 or time.monotonic() - last[0] > 2.0:
            flush()

    try:
        run_tasks(run_one, todo, scheduler=scheduler, workers=workers, on_result=got,
                  progress=progress, key_prefix="sweep", batch=batch, warm=spec.pipeline,
                  forked=True)
    finally:
        flush()
    elapsed = time.perf_counter() - t0
    rows = sorted(keep + new, key=lambda r: (r["cell"], r["seed"]))
    files = [str(store.write_results(rows, cols))]
    summary = summarize(rows, names)
    failed = sum(1 for r in rows if r.get("error") is not None)
    return {"runs": len(rows), "ran": len(new), "skipped": len(keep), "failed": failed,
            "cells": len(spec.cells()), "elapsed_s": elapsed, "files": files,
            "errors": sorted({r["error"] for r in rows if r.get("error")})[:10],
            "scheduler_used": scheduler if isinstance(scheduler, str) else "client",
            "runs_per_task": batch, "note": note, "summary": summary}


def estimate_run_s(base_data: dict, cell: dict) -> float:
    """Estimated serial seconds of one run: :data:`RUN_S_PER_SIM_S` times its simulated
    seconds (lead-in + window, the cell's own when it is an axis)."""
    sim = base_data.get("simulation", {})
    lead = cell.get("simulation.lead_in_s", sim.get("lead_in_s", 0.0))
    dur = cell.get("simulation.duration_s", sim.get("duration_s", 0.0))
    return RUN_S_PER_SIM_S * (float(lead) + float(dur))


def summarize(rows: list[dict], names) -> list[dict]:
    """Per cell: the axis values, ``n`` (runs without error), ``failed``, and per metric
    ``mean``, ``std`` (ddof 1) and the 95 % confidence interval of the mean
    (``ci95_lo``, ``ci95_hi``: mean ∓ t(0.975, n−1) std / √n, Student's t)."""
    from scipy.stats import t as student_t

    cells: dict[int, list[dict]] = {}
    for r in rows:
        cells.setdefault(int(r["cell"]), []).append(r)
    out = []
    for ci in sorted(cells):
        rs = cells[ci]
        ok = [r for r in rs if r.get("error") is None]
        s: dict = {"cell": ci, **{n: rs[0][n] for n in names}, "n": len(ok),
                   "failed": len(rs) - len(ok)}
        for m in METRICS:
            v = np.array([r[m] for r in ok], dtype=float)
            v = v[np.isfinite(v)]
            if v.size == 0:
                mean = std = lo = hi = math.nan
            else:
                mean = float(np.mean(v))
                std = float(np.std(v, ddof=1)) if v.size > 1 else math.nan
                half = (float(student_t.ppf(0.975, v.size - 1)) * std / math.sqrt(v.size)
                        if v.size > 1 else math.nan)
                lo, hi = mean - half, mean + half
            s.update({f"{m}_mean": mean, f"{m}_std": std, f"{m}_ci95_lo": lo,
                      f"{m}_ci95_hi": hi})
        out.append(s)
    return out
