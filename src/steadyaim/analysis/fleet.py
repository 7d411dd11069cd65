"""Whole-fleet replay: every flight log under some folders replayed and scored, one row per log.

:func:`find_logs` lists every regular file under the paths (the format is detected from
the content by :func:`steadyaim.io.logs.load_log`); :func:`replay_one` loads and replays
one log against its target (:func:`target_for`, from
:func:`steadyaim.io.targets.read_targets`) and returns its row: a file that cannot be read,
is not a log, or has no usable attitude is a row with ``error`` set, never an exception.
:func:`run_fleet` maps it over the logs on a scheduler (:mod:`steadyaim.analysis._dask`)
into ``fleet.parquet`` (:func:`steadyaim.io.results.write_parquet`); its columns,
:data:`COLUMNS`, are described in docs/scaling.md.
"""

from __future__ import annotations

import math
import os
import stat
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from steadyaim._validate import InputError, regular_file
from steadyaim.analysis._progress import Progress

__all__ = ["COLUMNS", "FleetTask", "find_logs", "replay_one", "run_fleet", "target_for"]

COLUMNS = (
    "file", "size_bytes", "format", "sessions", "duration_s", "attitude_rate_hz",
    "attitude_samples", "gps_fixes", "gps_usable_fraction", "gps_sats_median", "rows",
    "rows_valid", "azimuth_rate_rms_deg_s", "azimuth_rate_max_deg_s", "pitch_rate_rms_deg_s",
    "pitch_rate_max_deg_s", "pitch_min_deg", "pitch_max_deg", "range_min_m", "range_max_m",
    "recorded_gimbal_error_deg", "warnings", "parse_s", "replay_s", "target_lat_deg",
    "target_lon_deg", "target_alt_m", "error",
)
_STRING = {"file", "format", "error"}  # the columns neither these nor _INT: float64
_INT = {"size_bytes", "sessions", "attitude_samples", "gps_fixes", "rows", "rows_valid",
        "warnings"}


@dataclass(frozen=True)
class FleetTask:
    """One log to replay (small and picklable)."""

    path: str
    target: tuple | None  # (lat_deg, lon_deg, alt_m); None: no target for this log
    mount: tuple = (0.0, 0.0, 0.0)  # C_turntable_from_body as zxy angles, rad
    filter: str = "none"
    html: str | None = None  # where the flight's HTML report goes (fleet --html), or None


def find_logs(paths) -> list[str]:
    """Every file under ``paths`` (files themselves, directories recursively), sorted
    within each directory.

    A path given by name must be a regular file or a directory: ValueError (an
    :class:`~steadyaim._validate.InputError`) naming it when it does not exist, is a
    device (``/dev/zero``), a FIFO or a socket, cannot be stat'ed, or is a directory
    that cannot be listed. Inside a directory every entry but a subdirectory is listed,
    FIFOs and dangling links included: :func:`replay_one` makes each a row with its error
    (the loaders refuse a non-regular file before reading it, so nothing blocks).
    """
    out: list[str] = []

    def unlistable(e: OSError):
        raise InputError(f"PATH {e.filename}: the directory cannot be listed "
                         f"({e.strerror or e})") from None

    for p in paths:
        p = os.fspath(p)
        if str(p).strip() == "":
            raise InputError("PATH: empty path")
        try:
            st = os.stat(p)
        except FileNotFoundError:
            raise InputError(f"no such file or directory: {p}") from None
        except PermissionError:  # a parent directory that cannot be searched
            raise InputError(f"PATH {p}: permission denied") from None
        except (OSError, ValueError) as e:  # ELOOP, ENAMETOOLONG, a NUL in the path...
            raise InputError(f"PATH {p}: cannot be read ({getattr(e, 'strerror', None) or e})"
                             ) from None
        if stat.S_ISDIR(st.st_mode):
            for root, dirs, files in os.walk(p, onerror=unlistable):
                dirs.sort()
                out.extend(os.path.join(root, f) for f in sorted(files))
        else:
            regular_file(p, "PATH")  # a device, FIFO or socket: says which, never reads it
            out.append(p)
    return out


def target_for(path: str, roots, targets: dict) -> tuple | None:
    """The target of log ``path`` from :func:`steadyaim.io.targets.read_targets` (exact,
    relative, base name, *)."""
    if path in targets:
        return targets[path]
    for r in roots:
        r = os.fspath(r)
        if os.path.isdir(r):
            rel = os.path.relpath(path, r)
            if rel in targets:
                return targets[rel]
    base = os.path.basename(path)
    if base in targets:
        return targets[base]
    return targets.get("*")


def _blank(task: FleetTask) -> dict:
    row: dict = dict.fromkeys(COLUMNS)
    row["file"] = task.path
    try:
        row["size_bytes"] = os.path.getsize(task.path)
    except OSError:
        pass
    if task.target is not None:
        row["target_lat_deg"], row["target_lon_deg"], row["target_alt_m"] = (
            float(x) for x in task.target)
    return row


def _fill(row: dict, log, res, parse_s: float, replay_s: float) -> None:
    row["format"] = log.format
    sessions = getattr(log, "sessions", None)
    row["sessions"] = len(sessions) if sessions else 1
    row["duration_s"] = float(log.duration)
    att = log.streams.get("attitude")
    row["attitude_rate_hz"] = float(att.rate_hz) if att is not None else None
    row["attitude_samples"] = len(log)
    if log.gps is not None:
        g = log.gps
        row["gps_fixes"] = int(g.time.shape[0])
        row["gps_usable_fraction"] = float(np.mean(g.usable)) if g.time.shape[0] else 0.0
        sats = g.n_sats[g.n_sats >= 0]
        row["gps_sats_median"] = float(np.median(sats)) if sats.size else None
    else:
        row["gps_fixes"] = 0
    s = res.summary()
    row["rows"] = s["rows"]
    row["rows_valid"] = s["valid_rows"]
    rates = s.get("angle_rates", {})
    for name in ("azimuth", "pitch"):
        if name in rates:
            row[f"{name}_rate_rms_deg_s"] = rates[name]["rms_deg_s"]
            row[f"{name}_rate_max_deg_s"] = rates[name]["max_abs_deg_s"]
    if "pitch_deg" in s:
        row["pitch_min_deg"], row["pitch_max_deg"] = s["pitch_deg"]["min"], s["pitch_deg"]["max"]
    if "range_m" in s:
        row["range_min_m"], row["range_max_m"] = s["range_m"]["min"], s["range_m"]["max"]
    ge = s.get("recorded_gimbal_error_deg")  # the replay result's, where the log has one
    if ge and ge.get("samples"):
        row["recorded_gimbal_error_deg"] = float(ge["rms"])
    row["warnings"] = len(log.warnings) + len(res.warnings)
    row["parse_s"] = parse_s
    row["replay_s"] = replay_s


def load_and_replay(task: FleetTask):
    """Load and replay one log: ``(row, log, result)``; on failure ``(row with its error,
    None, None)``, never an exception (junk files are rows, never an abort)."""
    from steadyaim.analysis._dask import describe_error
    from steadyaim.analysis.replay import replay
    from steadyaim.io.logs import load_log

    row = _blank(task)
    try:
        t0 = time.perf_counter()
        log = load_log(task.path)
        t1 = time.perf_counter()
        row["format"] = log.format
        if task.target is None:
            raise ValueError("no target for this log (not in --targets, and no '*' row)")
        res = replay(log, task.target, mount=np.asarray(task.mount, dtype=float),
                     filter=task.filter)
        _fill(row, log, res, t1 - t0, time.perf_counter() - t1)
    except Exception as e:  # noqa: BLE001 - junk files are rows, never an abort
        row["error"] = describe_error(e)
        return row, None, None
    return row, log, res


def replay_one(task: FleetTask) -> dict:
    """Load and replay one log: its row of ``fleet.parquet`` (``error`` set if it failed)."""
    return load_and_replay(task)[0]


def column_types() -> dict[str, str]:
    """The Arrow type of each column of ``fleet.parquet`` (:data:`COLUMNS`): nulls where a
    value is missing, so every column keeps its type."""
    return {c: "string" if c in _STRING else "int64" if c in _INT else "float64"
            for c in COLUMNS}


def run_fleet(paths, out_dir, *, target=None, targets: dict | None = None,
              mount=(0.0, 0.0, 0.0), filter: str = "none", scheduler="local",
              workers: int | None = None, progress: Progress | None = None, html_dir=None,
              task_fn=None) -> dict:
    """Replay every log under ``paths``; the rows go to ``out_dir/fleet.parquet``
    (:func:`steadyaim.io.results.write_parquet`).

    Parameters
    ----------
    paths : list of path
    out_dir : path
    target : (lat_deg, lon_deg, alt_m), optional
        One target for every log.
    targets : dict, optional
        Per-log targets (:func:`steadyaim.io.targets.read_targets`); exactly one of
        ``target`` / ``targets``.
    mount : (3,)
        ``C_turntable_from_body`` as zxy angles, rad.
    filter : str
        :func:`steadyaim.analysis.replay.replay` filter.
    scheduler, workers
        As :func:`steadyaim.analysis._dask.run_tasks`.
    progress : callable(done, total), optional
        Logs finished (:data:`steadyaim.analysis.Progress`).
    html_dir : path, optional
        Give each task the path of its flight's HTML report there (``FleetTask.html``,
        ``NNNN_<name>.html``); ``task_fn`` writes it.
    task_fn : callable, optional
        The function run per :class:`FleetTask` (default :func:`replay_one`), e.g.
        :func:`steadyaim.report.fleet_html.replay_one_with_report`.

    Returns
    -------
    dict
        ``logs``, ``failed``, ``bytes``, ``elapsed_s``, ``logs_per_s``, ``mb_per_s``, ``file``,
        ``errors`` (the first 20) and ``rows`` (one dict per log, as written).
    """
    from steadyaim.analysis._dask import TaskFailed, run_tasks
    from steadyaim.io.results import write_parquet

    if (target is None) == (targets is None):
        raise ValueError("give exactly one of target= and targets=")
    files = find_logs(paths)

    def target_of(f):
        if target is not None:
            return tuple(target)
        assert targets is not None  # exactly one of the two, checked above
        return target_for(f, paths, targets)

    tasks = [FleetTask(f, target_of(f),
                       tuple(float(x) for x in np.asarray(mount, dtype=float).ravel()[:3]),
                       filter,
                       None if html_dir is None else
                       str(Path(html_dir) / f"{i:04d}_{Path(f).name}.html"))
             for i, f in enumerate(files)]
    t0 = time.perf_counter()
    rows = run_tasks(task_fn or replay_one, tasks, scheduler=scheduler, workers=workers,
                     progress=progress, key_prefix="fleet")
    elapsed = time.perf_counter() - t0
    for i, r in enumerate(rows):
        if isinstance(r, TaskFailed):
            rows[i] = {**_blank(tasks[i]), "error": r.error}
    path = write_parquet(Path(out_dir) / "fleet.parquet", rows, COLUMNS, column_types())
    nbytes = sum(r.get("size_bytes") or 0 for r in rows)
    failed = sum(1 for r in rows if r.get("error"))
    return {"logs": len(rows), "failed": failed, "bytes": nbytes, "elapsed_s": elapsed,
            "logs_per_s": len(rows) / elapsed if elapsed > 0 else math.nan,
            "mb_per_s": nbytes / 1e6 / elapsed if elapsed > 0 else math.nan,
            "file": str(path),
            "errors": [f"{r['file']}: {r['error']}" for r in rows if r.get("error")][:20],
            "rows": rows}
