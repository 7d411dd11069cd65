r"""The pointing-error budget: what each error source adds, by switching it off in turn.

:func:`error_budget` simulates the same seeds with every source on, then once per source of
:data:`CONTRIBUTIONS` off (:func:`switch_off`), and reports each source's variance
``v_c = RMS_all² − RMS_without_c²``, the remainder ``interaction`` and the ``floor`` with
all off (docs/simulation.md#error-budget-steadyaim-budget). Each flight component has its
own random stream (:mod:`steadyaim.sim.sensors`), so with the same seed switching one source
off leaves every other draw bit-identical.
"""

from __future__ import annotations

import math

import numpy as np

from steadyaim.analysis._progress import Progress, check_progress

__all__ = ["CONTRIBUTIONS", "error_budget", "switch_off", "latency_table", "pipeline_error"]

CONTRIBUTIONS = ("attitude_noise", "attitude_bias", "gyro", "mount", "latency", "position",
                 "servo", "wind")
_Z3 = (0.0, 0.0, 0.0)


def switch_off(scenario, sources) -> tuple:
    """``(scenario, ideal_servo)`` with the error ``sources`` (names of
    :data:`CONTRIBUTIONS`) switched off. The scenario always carries a ``[sensors]``
    model (the legacy ``[ins]`` table converted)."""
    m = scenario.error_model
    ideal = False
    for s in sources:
        if s == "attitude_noise":
            taus = m.attitude_gm_tau
            gm = tuple(0.0 if t == 0.0 else g for g, t in zip(m.attitude_gm_std, taus))
            m = m.replace(attitude_white_std=_Z3, attitude_gm_std=gm)
        elif s == "attitude_bias":
            gm = tuple(g if t == 0.0 else 0.0 for g, t in zip(m.attitude_gm_std,
                                                              m.attitude_gm_tau))
            m = m.replace(attitude_gm_std=gm, attitude_misalignment_std=_Z3)
        elif s == "gyro":
            m = m.replace(gyro_noise_density=0.0, gyro_bias_std=0.0, gyro_scale_factor_std=0.0)
        elif s == "mount":
            m = m.replace(mount_knowledge_std=_Z3)
        elif s == "latency":
            m = m.replace(attitude_latency=0.0, attitude_latency_jitter=0.0, gyro_latency=0.0,
                          gyro_latency_jitter=0.0)
        elif s == "position":
            m = m.replace(position_std=_Z3)
        elif s == "servo":
            ideal = True
        elif s == "wind":
            scenario = scenario.replace(turbulence=False, gust_amplitude=_Z3)
        else:
            raise ValueError(f"unknown error source {s!r}; one of {', '.join(CONTRIBUTIONS)}")
    return scenario.with_sensors(m), ideal


def _ideal_servo(flight, *, kalman, control_rate_hz, latency_compensation):
    """The stepper's reference taken as the joint angles (an ideal servo)."""
    from steadyaim.analysis.closed_loop import known_target, los_error
    from steadyaim.control.stepper import StabilizationStepper

    m = max(1, int(round(control_rate_hz * flight.dt)))
    st = StabilizationStepper(flight.C_turntable_from_body_known, dt=flight.dt / m,
                              kalman=kalman, latency_compensation=latency_compensation)
    taz, tel = known_target(flight)
    per = bool(np.ndim(taz))
    n = len(flight)
    q = np.empty((n, 2))  # (azimuth, pitch) reference per sample
    for k in range(n):
        tgt = (float(taz[k]), float(tel[k])) if per else (taz, tel)
        out = st.step(flight.t[k], *flight.attitude_ins[k], gyro=flight.gyro_body[k],
                      target=tgt, attitude_time=float(flight.attitude_time[k]),
                      gyro_time=float(flight.gyro_time[k]))
        q[k] = out[0], out[1]
    return los_error(flight, q[:, 0], q[:, 1])


def pipeline_error(flight, *, pipeline: str = "closed_loop", ideal_servo: bool = False,
                   latency_compensation: bool = True, control_rate_hz: float = 1000.0):
    """Pointing error (rad, (N,)) of ``pipeline`` on ``flight``.

    ``"closed_loop"``: :func:`~steadyaim.analysis.closed_loop.simulate_closed_loop`
    (or, with ``ideal_servo``, the same stepper with the joints on its reference);
    ``"open_loop"``: the cv+gyro filter with latency compensation and an ideal servo
    (:func:`~steadyaim.analysis.uncertainty.open_loop_uncertainty`; fast, no servo).
    """
    from steadyaim.analysis.closed_loop import default_kalman, simulate_closed_loop

    if pipeline == "closed_loop":
        if ideal_servo:
            return _ideal_servo(flight, kalman=default_kalman(flight),
                                control_rate_hz=control_rate_hz,
                                latency_compensation=latency_compensation)
        return simulate_closed_loop(flight, control_rate_hz=control_rate_hz,
                                    latency_compensation=latency_compensation).los_error
    if pipeline == "open_loop":
        from steadyaim.analysis.uncertainty import open_loop_uncertainty

        e = open_loop_uncertainty(flight, latency_compensation=latency_compensation,
                                  process="model")["error"]
        return np.hypot(e[:, 0], e[:, 1])
    raise ValueError(f"pipeline must be 'closed_loop' or 'open_loop'; got {pipeline!r}")


def _rms(errs) -> float:
    e = np.concatenate(errs)
    return float(np.sqrt(np.mean(e * e)))


def error_budget(scenario, *, seeds=(0, 1, 2), duration: float | None = None,
                 pipeline: str = "closed_loop", latency_compensation: bool = True,
                 control_rate_hz: float = 1000.0, progress: Progress | None = None) -> dict:
    """RMS pointing error and its breakdown (see the module docstring) of ``scenario``
    (a :class:`~steadyaim.sim.Scenario` or a preset name, ``"weak"``).

    Returns
    -------
    dict (JSON-ready)
        ``rms_mrad`` (all on), ``floor_mrad`` (all off), ``without_mrad`` {source: RMS with
        that source off}, ``variance_mrad2`` {source: v_c}, ``contribution_mrad``
        {source: sign(v_c) √|v_c|}, ``interaction_mrad2``, ``error_model``, ``seeds``,
        ``pipeline``, ``duration_s``, ``latency_compensation``.
    """
    from steadyaim.sim.flight import simulate_flight
    from steadyaim.sim.scenario import as_scenario

    scenario = as_scenario(scenario)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")

    cases = [("all", ())] + [(c, (c,)) for c in CONTRIBUTIONS] + [("none", CONTRIBUTIONS)]
    if pipeline == "open_loop":
        cases = [c for c in cases if c[0] != "servo"]
    progress = check_progress(progress)
    total_flights, flights_done = len(cases) * len(seeds), 0
    rms: dict[str, float] = {}
    for name, off in cases:
        scn, ideal = switch_off(scenario, off)
        errs = []
        for sd in seeds:
            fl = simulate_flight(scn, seed=sd, duration=duration)
            e = pipeline_error(fl, pipeline=pipeline, ideal_servo=ideal,
                               latency_compensation=latency_compensation,
                               control_rate_hz=control_rate_hz)
            errs.append(e[fl.window])
            flights_done += 1
            if progress is not None:
                progress(flights_done, total_flights)
        rms[name] = _rms(errs) * 1e3
    total = rms["all"]
    var = {c: total**2 - rms[c] ** 2 for c in CONTRIBUTIONS if c in rms}
    contrib = {c: math.copysign(math.sqrt(abs(v)), v) for c, v in var.items()}
    win = scenario.duration if duration is None else float(duration)
    return {
        "scenario": scenario.name,
        "error_model": scenario.error_model_name,
        "sensors": scenario.error_model.to_dict(),
        "pipeline": pipeline,
        "latency_compensation": bool(latency_compensation),
        "seeds": seeds,
        "duration_s": win,
        "rms_mrad": total,
        "floor_mrad": rms["none"],
        "without_mrad": {c: rms[c] for c in var},
        "variance_mrad2": var,
        "contribution_mrad": contrib,
        "interaction_mrad2": total**2 - sum(var.values()),
    }


def latency_table(scenario, latencies_ms, *, seeds=(0, 1, 2), duration: float | None = None,
                  control_rate_hz: float = 1000.0, progress: Progress | None = None) -> dict:
    """Pointing RMS (mrad) of ``closed_loop`` and ``paper_open_loop`` with and without
    latency compensation, for each attitude latency (ms; the model's jitter kept).

    Returns ``{"latency_ms": [...], "rows": [{latency_ms, closed_loop_on, closed_loop_off,
    paper_open_loop_on, paper_open_loop_off, sensor_floor}], ...}``.
    """
    from steadyaim.analysis.closed_loop import paper_open_loop, sensor_floor, simulate_closed_loop
    from steadyaim.sim.flight import simulate_flight
    from steadyaim.sim.scenario import as_scenario

    scenario = as_scenario(scenario)
    base = scenario.error_model
    rows = []
    progress = check_progress(progress)
    total_flights, flights_done = len(latencies_ms) * len(seeds), 0
    for L in latencies_ms:
        scn = scenario.with_sensors(base.replace(attitude_latency=float(L) * 1e-3))
        acc: dict[str, list] = {k: [] for k in ("closed_loop_on", "closed_loop_off",
                                                "paper_open_loop_on", "paper_open_loop_off",
                                                "sensor_floor")}
        for sd in seeds:
            fl = simulate_flight(scn, seed=int(sd), duration=duration)
            w = fl.window
            for comp in (True, False):
                sfx = "on" if comp else "off"
                acc[f"closed_loop_{sfx}"].append(simulate_closed_loop(
                    fl, control_rate_hz=control_rate_hz,
                    latency_compensation=comp).los_error[w])
                acc[f"paper_open_loop_{sfx}"].append(
                    paper_open_loop(fl, latency_compensation=comp).los_error[w])
            fl_raw = sensor_floor(fl)["sensor_floor"]["los_error_rms_mrad"]
            acc["sensor_floor"].append(np.array([fl_raw * 1e-3]))
            flights_done += 1
            if progress is not None:
                progress(flights_done, total_flights)
        row = {"latency_ms": float(L)}
        for k, v in acc.items():
            row[k] = _rms(v) * 1e3
        rows.append(row)
    return {"scenario": scenario.name, "error_model": base.name, "seeds": [int(s) for s in seeds],
            "duration_s": scenario.duration if duration is None else float(duration),
            "jitter_ms": base.attitude_latency_jitter * 1e3, "rows": rows}
