"""Reproduction of the paper's Section IV (Table 2, Figs. 2-17), and pointing errors beyond it.

Table 2 per wind case and column: the paper's filter (eqs. 24-30, Table 1) on the INS yaw
and pitch (**before** the coordinate transformation) or on the geographic angles of the
boresight the turntable points along when commanded by eqs. 14-19 (**after**); the error
compensation ``x̂_0 − x̂_N``, the ideal compensation ``x̂_0 − target`` and the deviation
estimate ``P_N`` (definitions: docs/reproduction.md#what-is-computed-definitions). Beyond
the paper, the pointing error of the pipelines of :data:`PIPELINES` over the whole flight.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from steadyaim.analysis._progress import Progress
from steadyaim.estimation.kalman import filter_angles
from steadyaim.geometry.aiming import aim, los_error, los_vector, turntable_angles
from steadyaim.geometry.rotations import mount_matrix, wrap_angle
from steadyaim.sim.flight import Flight, simulate_flight
from steadyaim.sim.scenario import preset_scenario

__all__ = [
    "PAPER_TABLE2",
    "PIPELINES",
    "COLUMNS",
    "assumed_mount",
    "boresight_geo",
    "commanded_angles",
    "table2_run",
    "pointing_errors",
    "run_reproduction",
    "Reproduction",
    "Table2Run",
    "CV_ACCEL_PSD",
]

#: Table 2 of the paper: error compensation (deg) and deviation estimate per column.
PAPER_TABLE2 = {
    "before_weak": {"azimuth": 0.003, "pitch": 0.005, "azimuth_dev": 0.002, "pitch_dev": 0.002},
    "after_weak": {"azimuth": 0.165, "pitch": 0.083, "azimuth_dev": 0.002, "pitch_dev": 0.002},
    "before_strong": {"azimuth": 0.015, "pitch": 0.008, "azimuth_dev": 0.002, "pitch_dev": 0.002},
    "after_strong": {"azimuth": 0.455, "pitch": 0.357, "azimuth_dev": 0.002, "pitch_dev": 0.002},
}
#: The paper's ideal compensation (text of Sec. IV.A), deg, magnitudes as printed.
PAPER_IDEAL = {
    "before_weak": (2.0, 3.0),
    "after_weak": (0.2, 0.1),
    "before_strong": (4.0, 6.0),
    "after_strong": (0.5, 0.4),
}
COLUMNS = ("before_weak", "after_weak", "before_strong", "after_strong")

#: Pointing pipelines: name -> description.
PIPELINES = {
    "body_fixed": "no stabilisation: turntable held at its undisturbed command",
    "raw": "transformation (zxy) of the raw INS angles, no filter",
    "paper": "paper's method: eq. 14 literal order + paper filter (Table 1)",
    "paper_zxy": "corrected order (zxy) + paper filter (Table 1)",
    "cv": "steadyaim: zxy + constant-velocity filter (filter_angles model='cv', q = 30 deg²/s³)",
    "adaptive": "steadyaim: zxy + innovation-adaptive filter (model='adaptive')",
}
#: Angular-acceleration spectral density of the ``cv`` pipeline, rad²/s³ (30 deg²/s³):
#: the best of a sweep 1e1 .. 1e4 deg²/s³ over 5 flights per wind case (docs/reproduction.md).
CV_ACCEL_PSD = 30.0 * (math.pi / 180.0) ** 2
#: The pipelines that are steadyaim's candidates for "best".
BEST_CANDIDATES = ("cv", "adaptive")


def assumed_mount(flight: Flight, mount=None) -> np.ndarray:
    """The ``C_turntable_from_body`` (3, 3) the aiming assumes: ``mount``, or the flight's true one.

    Parameters
    ----------
    flight : Flight
    mount : array_like, shape (3,) or (3, 3), optional
        (yaw, pitch, roll) of the turntable relative to the body in rad, sequence
        ``"zxy"``, or the matrix itself (checked to be a rotation). None: the true
        mount ``flight.C_turntable_from_body`` (the scenario's ``[mount]``), or, when the
        scenario's ``[sensors]`` model has a mount-knowledge error, the mount the aiming
        knows (``flight.C_turntable_from_body_known``).
    """
    if mount is None:
        known = getattr(flight, "C_turntable_from_body_known", None)
        return flight.C_turntable_from_body if known is None else known
    L3 = mount_matrix(mount)
    if L3.shape != (3, 3):
        raise ValueError(f"mount must be one mount (3 angles or a 3x3 matrix); got {L3.shape}")
    return L3


def commanded_angles(flight: Flight, *, sequence: str = "zxy", attitude=None, mount=None):
    """Turntable command (azimuth, pitch), rad, from the INS attitude by eqs. 14-19.

    Parameters
    ----------
    flight : Flight
    sequence : {"zxy", "paper"}
        How the three INS angles are turned into ``C_body_from_geo``.
    attitude : ndarray, shape (N, 3), optional
        Attitude to use instead of ``flight.attitude_ins``.
    mount : array_like, shape (3,) or (3, 3), optional
        The mount L3 the aiming *assumes* (see :func:`assumed_mount`); default the
        flight's true mount. The turntable physically sits on the true mount
        (:func:`boresight_geo`), so a wrong ``mount`` shows as pointing error.

    Returns
    -------
    ndarray, shape (N, 2)
    """
    a = flight.attitude_ins if attitude is None else attitude
    res = aim(
        a[:, 0],
        a[:, 1],
        a[:, 2],
        flight.target_azimuth,
        flight.target_pitch,
        mount=assumed_mount(flight, mount),
        sequence=sequence,
    )
    return np.stack([np.asarray(res[0]), np.asarray(res[1])], axis=-1)


def boresight_geo(flight: Flight, command, *, rows=None) -> np.ndarray:
    """Geographic unit vector (N, 3) the turntable points along for a command (N, 2), rad.

    ``b_geo = C_body_from_geo_trueᵀ L3ᵀ I(az, el)``, with the true attitude (of the flight's
    samples ``rows`` when given: one per command row).
    """
    cmd = np.asarray(command, dtype=float)
    b_tt = los_vector(cmd[..., 0], cmd[..., 1])
    b_body = b_tt @ flight.C_turntable_from_body  # L3ᵀ b  (row-vector form)
    C = flight.C_body_from_geo_true if rows is None else flight.C_body_from_geo_true[rows]
    return np.matmul(b_body[:, None, :], C)[:, 0, :]  # C_body_from_geo_trueᵀ b_body


@dataclass(frozen=True)
class Table2Run:
    """One flight's Table 2 quantities (degrees; arrays over the window for the figures)."""

    t: np.ndarray  # (M,) s, window time from its start
    z: dict  # column kind ("before"/"after") -> (M, 2) observations, deg
    est: dict  # -> (M, 2) filter estimates, deg
    std: dict  # -> (M, 2) filter 1σ, deg
    x0: dict  # -> (2,) initial estimate, deg
    compensation: dict  # -> (2,) x̂_0 − x̂_N, deg
    ideal: dict  # -> (2,) x̂_0 − target, deg
    deviation: dict  # -> (2,) P_N, deg²
    target: tuple  # (az, el) deg


def table2_run(flight: Flight) -> Table2Run:
    """Table 2 quantities of one flight (see the module docstring for the definitions)."""
    scn = flight.scenario
    w = flight.window
    tgt = np.degrees([flight.target_azimuth, flight.target_pitch])
    z_before = np.degrees(flight.attitude_ins[w, :2])
    cmd = commanded_angles(flight)
    ta = turntable_angles(boresight_geo(flight, cmd)[w])  # the boresight's geographic angles
    z_after = np.degrees(np.stack([np.asarray(ta.azimuth), np.asarray(ta.pitch)], axis=-1))
    ref = math.radians(tgt[0])  # azimuths on the 2π branch nearest the target's
    z_after[:, 0] = np.degrees(ref + wrap_angle(np.radians(z_after[:, 0]) - ref))
    z = {"before": z_before, "after": z_after}
    x0 = {"before": z_before[0].copy(), "after": np.degrees(scn.initial_estimate[:2])}
    est, std, comp, ideal, dev = {}, {}, {}, {}, {}
    for kind in ("before", "after"):
        e, s = filter_angles(z[kind], model="paper", x0=x0[kind], degrees=True, return_std=True,
                             q=scn.kalman_Q, r=scn.kalman_R, p0=scn.kalman_P0)
        est[kind], std[kind] = e, s
        comp[kind] = x0[kind] - e[-1]
        ideal[kind] = x0[kind] - tgt
        dev[kind] = s[-1] ** 2
    t = flight.t[w] - flight.t[flight.window_start]
    return Table2Run(t, z, est, std, x0, comp, ideal, dev, tuple(tgt))


def _filter_cmd(cmd, model: str, dt: float):
    if model == "paper":
        return np.radians(filter_angles(np.degrees(cmd), model="paper", degrees=True))
    if model == "cv":
        return filter_angles(cmd, model="cv", dt=dt, accel_psd=CV_ACCEL_PSD)
    if model == "adaptive":
        return filter_angles(cmd, model="adaptive")
    raise ValueError(f"model must be 'paper', 'cv' or 'adaptive'; got {model!r}")


def pointing_errors(
    flight: Flight, *, static_flight: Flight | None = None, mount=None
) -> dict[str, np.ndarray]:
    """Pointing error (rad, shape (N,)) of every pipeline over the whole flight.

    Parameters
    ----------
    flight : Flight
    static_flight : Flight, optional
        The same scenario without wind: its ``cv`` pipeline error is returned as
        ``"noise_floor"`` (what the filter leaves of the INS noise when the UAV
        does not move). The floor always uses the true mount: it is the sensor's.
    mount : array_like, shape (3,) or (3, 3), optional
        The mount L3 the aiming assumes (rad ``"zxy"`` angles or a matrix), used for
        every pipeline's command; default the flight's true mount. The boresight
        is always computed with the true mount, so the difference between the two
        shows as pointing error (about the misalignment angle for a line of sight
        perpendicular to its rotation axis).
    """
    los = los_vector(flight.target_azimuth, flight.target_pitch)
    out: dict[str, np.ndarray] = {}
    n = len(flight)
    L3 = assumed_mount(flight, mount)
    a0 = np.asarray(flight.scenario.attitude)

    def err(fl, cmd):  # angle_between(boresight_geo(fl, cmd), los), in one compiled pass
        return los_error(cmd[:, 0], cmd[:, 1], fl.C_turntable_from_body, fl.C_body_from_geo_true,
                         los)

    hold = commanded_angles(flight, attitude=np.broadcast_to(a0, (n, 3)), mount=L3)
    out["body_fixed"] = err(flight, hold)
    cmd = commanded_angles(flight, mount=L3)
    out["raw"] = err(flight, cmd)
    cmd_paper = commanded_angles(flight, sequence="paper", mount=L3)
    out["paper"] = err(flight, _filter_cmd(cmd_paper, "paper", flight.dt))
    for name, model in (("paper_zxy", "paper"), ("cv", "cv"), ("adaptive", "adaptive")):
        out[name] = err(flight, _filter_cmd(cmd, model, flight.dt))
    if static_flight is not None:
        c = commanded_angles(static_flight)
        out["noise_floor"] = err(static_flight, _filter_cmd(c, "cv", static_flight.dt))
    return out


def _stats(err: np.ndarray) -> dict[str, float]:
    return {
        "rms": float(np.sqrt(np.mean(err**2))),
        "p95": float(np.percentile(err, 95)),
        "max": float(np.max(err)),
    }


@dataclass(frozen=True)
class Reproduction:
    """Everything ``steadyaim reproduce`` reports (plain dicts, JSON-ready)."""

    table2: dict
    pointing: dict
    meta: dict
    single: dict  # wind -> Table2Run of the seeded single run (for the figures)
    flights: dict  # wind -> Flight of the single run
    pointing_single: dict  # wind -> {pipeline: (N,) rad}


def _flight_task(task) -> dict:
    """One seeded flight of a wind case (a task of :func:`run_reproduction`): the Table 2
    quantities and the pointing statistics; the single run also keeps its full series."""
    w, s, single = task
    scn = preset_scenario(w)
    fl = simulate_flight(scn, seed=s)
    tr = table2_run(fl)
    static = simulate_flight(scn.replace(turbulence=False, gust_amplitude=(0.0, 0.0, 0.0)),
                             seed=s)  # the same flight without wind
    pe = pointing_errors(fl, static_flight=static)
    out: dict = {"wind": w, "seed": s}
    if single:
        out.update(table2=tr, flight=fl, pointing=pe)
    else:
        out.update(compensation=tr.compensation, ideal=tr.ideal, deviation=tr.deviation,
                   stats={name: _stats(err) for name, err in pe.items()})
    return out


def run_reproduction(
    *, runs: int = 100, seed: int = 0, progress: Progress | None = None,
    winds=("weak", "strong"),
    scheduler="none", workers: int | None = None,
) -> Reproduction:
    """Run Table 2 and the pointing errors: one seeded run plus ``runs`` Monte-Carlo runs.

    The single run uses ``seed``; Monte-Carlo run ``i`` uses ``seed + 1 + i`` (so
    the single run is not one of them), for both wind cases.

    Parameters
    ----------
    runs : int
        Monte-Carlo runs per wind case (>= 2).
    seed : int
    progress : callable(done, total), optional
        Called as flights finish (:data:`steadyaim.analysis.Progress`: flights done out
        of ``2 (runs + 1)`` for the two winds).
    scheduler : "none", "local", "tcp://HOST:PORT" or a distributed.Client
        Where the flights run (:func:`steadyaim.analysis._dask.run_tasks`); every
        flight is a function of its wind case and seed alone and the results are
        gathered in seed order, so the reproduction is the same on any scheduler.
    workers : int, optional
        Local cluster size (default one per core).
    """
    from steadyaim.analysis._dask import TaskFailed, run_tasks

    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 2:
        raise ValueError(f"runs must be an integer >= 2; got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer; got {seed!r}")
    scns = {w: preset_scenario(w) for w in winds}
    single, flights, p_single = {}, {}, {}
    # quantity -> wind -> {"before" | "after": [(2,) ndarray per Monte-Carlo run]}
    mc = {q: {w: {"before": [], "after": []} for w in winds}
          for q in ("compensation", "ideal", "deviation")}
    pstats: dict = {w: {} for w in winds}
    tasks = [(w, seed if i == 0 else seed + i, i == 0) for w in winds for i in range(runs + 1)]
    # a few flights per task on a cluster: the per-task overhead stays small against the work
    results = run_tasks(_flight_task, tasks, scheduler=scheduler, workers=workers,
                        progress=progress, key_prefix="reproduce", batch=8)
    for t, r in zip(tasks, results):
        if isinstance(r, TaskFailed):
            raise RuntimeError(f"flight {t[:2]} failed: {r.error}")
        w = r["wind"]
        if "table2" in r:
            single[w], flights[w], p_single[w] = r["table2"], r["flight"], r["pointing"]
            continue
        for q, kind in itertools.product(mc, ("before", "after")):
            mc[q][w][kind].append(r[q][kind])
        for name, st in r["stats"].items():
            pstats[w].setdefault(name, []).append(st)

    table2: dict = {}
    for col in COLUMNS:
        kind, w = col.split("_")
        if w not in winds:
            continue
        c, idl, dv = (np.array(mc[q][w][kind]) for q in ("compensation", "ideal", "deviation"))
        entry: dict = {}
        for j, ang in enumerate(("azimuth", "pitch")):
            entry[ang] = {
                "paper": PAPER_TABLE2[col][ang],
                "single_run": float(single[w].compensation[kind][j]),
                "mc_mean": float(c[:, j].mean()),
                "mc_std": float(c[:, j].std(ddof=1)),
                "ideal": float(idl[:, j].mean()),
                "ideal_single_run": float(single[w].ideal[kind][j]),
                "ideal_mc_std": float(idl[:, j].std(ddof=1)),
                "paper_ideal": PAPER_IDEAL[col][j],
            }
            entry[f"{ang}_deviation"] = {
                "paper": PAPER_TABLE2[col][f"{ang}_dev"],
                "single_run": float(single[w].deviation[kind][j]),
                "mc_mean": float(dv[:, j].mean()),
                "mc_std": float(dv[:, j].std(ddof=1)),
                "ideal": None,
            }
        table2[col] = entry

    pointing: dict = {}
    for w in winds:
        pointing[w] = {}
        for name, lst in pstats[w].items():
            d = {}
            for stat in ("rms", "p95", "max"):
                v = np.array([x[stat] for x in lst])
                d[stat] = {
                    "mean_mrad": float(v.mean() * 1e3),
                    "std_mrad": float(v.std(ddof=1) * 1e3),
                    "mean_deg": float(np.degrees(v.mean())),
                    "std_deg": float(np.degrees(v.std(ddof=1))),
                    "single_run_mrad": float(_stats(p_single[w][name])[stat] * 1e3),
                }
            pointing[w][name] = d
        cands = [c for c in BEST_CANDIDATES if c in pointing[w]]
        pointing[w]["best"] = min(cands, key=lambda c: pointing[w][c]["rms"]["mean_mrad"])

    s0 = scns[winds[0]]
    meta = {
        "runs": int(runs),
        "seed": int(seed),
        "mc_seeds": f"{seed + 1}..{seed + runs}",
        "winds": list(winds),
        "rate_hz": s0.rate,
        "window_s": s0.duration,
        "lead_in_s": s0.lead_in,
        "samples_per_flight": len(flights[winds[0]]),
        "units": {"compensation": "deg", "deviation": "deg^2 (final P)", "pointing": "mrad, deg"},
        "definitions": {
            "compensation": "initial estimate minus final optimal estimate, x0 - x_N",
            "ideal": "initial estimate minus the true line of sight (target), x0 - (az, el)",
            "deviation": "final error covariance P_N of the paper filter",
        },
        "pipelines": dict(PIPELINES, noise_floor="cv pipeline on the same scenario without wind"),
        "error_model": {w: scns[w].error_model_name for w in winds},
        "sensors": {w: scns[w].error_model.to_dict() for w in winds},
    }
    return Reproduction(table2, pointing, meta, single, flights, p_single)


# ----------------------------------------------------------------------------------------
# outputs
