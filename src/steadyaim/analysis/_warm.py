"""Imported by the local cluster's fork server (:mod:`steadyaim.analysis._dask`): load the
modules and compiled kernels the tasks use once, so each worker process forks warm
instead of importing and loading its kernels again. Tiny inputs only: no thread pool
of a parallel kernel may be running when the server forks. Anywhere else (a doctest
collection, a plain import) importing it does nothing: the fork server is started
with ``STEADYAIM_WARM_FORKSERVER`` set to what to warm: ``all`` (or ``1``), or one sweep
pipeline (``closed_loop``, ``open_loop``: a sweep's workers need only its runs' kernels, and
the fork server's warm-up is on the path to a sweep's first result)."""

from __future__ import annotations

import os

_SWEEP_PIPELINES = ("closed_loop", "open_loop")  # steadyaim.analysis.sweep.PIPELINES


def warm_sweep(pipeline: str) -> None:
    """Load what a sweep's runs of ``pipeline`` use (a tiny run of each of its filters)."""
    from steadyaim.analysis import sweep

    data = sweep.parse_sweep_spec({"base": "strong", "seeds": 1,
                                   "axes": {"filter": ["paper"]}}).base_data
    data["simulation"].update(lead_in_s=0.3, duration_s=0.2)
    for filt in sweep.FILTERS[pipeline]:
        sweep.run_one(sweep.RunTask(data, pipeline, 0, {"filter": filt}, 0))


def warm() -> None:
    from steadyaim.analysis import fleet, reproduce, sweep  # noqa: F401
    from steadyaim.analysis.closed_loop import compare_pipelines
    from steadyaim.sim import preset_scenario, simulate_flight

    sc = preset_scenario("strong").replace(lead_in=0.3, duration=0.2)
    fl = simulate_flight(sc, seed=0)
    compare_pipelines(fl, control_rate_hz=500.0)
    reproduce.pointing_errors(fl, static_flight=fl)
    reproduce.table2_run(fl)
    data = sweep.parse_sweep_spec({"base": "strong", "seeds": 1,
                                   "axes": {"filter": ["paper"]}}).base_data
    data["simulation"].update(lead_in_s=0.3, duration_s=0.2)
    for pipeline, filt in (("closed_loop", "paper"), ("closed_loop", "none"),
                           ("open_loop", "cv"), ("open_loop", "adaptive")):
        sweep.run_one(sweep.RunTask(data, pipeline, 0, {"filter": filt}, 0))
    # the fast DataFlash reader's compiled scan and gather (a fleet task's first log)
    import numpy as np

    from steadyaim.io.logs import dataflash_fast as dff

    raw = np.zeros(600, dtype=np.uint8)
    offs = dff._scan(raw, dff.FMT_LEN, dff.QUIET_TAIL)[0]
    dff._gather(raw, offs, dff.FMT_LEN - 3)


_WHAT = os.environ.get("STEADYAIM_WARM_FORKSERVER")
if _WHAT in ("1", "all", *_SWEEP_PIPELINES):
    try:
        warm() if _WHAT in ("1", "all") else warm_sweep(_WHAT)
    except Exception:  # noqa: BLE001 - a cold worker is slower, never wrong
        pass
