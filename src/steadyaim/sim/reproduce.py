"""Reproduction of the paper's Section IV (Table 2, Figs. 2-17), and pointing errors beyond it.

What is computed (``docs/reproduction.md`` says the same with the measured numbers):

Table 2, per wind case (weak, strong) and per column (before / after the
coordinate transformation), over the 60 s aiming window of a simulated flight:

* **before**: the observations are the INS's yaw and pitch (the body attitude
  "directly used for the control of the turntable"); the filter starts from the
  first observation.
* **after**: the observations are the azimuth and pitch, in the geographic frame,
  of the boresight the turntable actually points along when it is commanded by
  the coordinate transformation (eqs. 14-19, sequence ``"zxy"``, the scenario's
  mount L3) from the INS attitude; the filter starts from Table 1's initial
  estimate ((120.2°, 60.1°) weak, (120.5°, 60.4°) strong).
* filter: the paper's (eqs. 24-30, Table 1: P0 = 1, Q = 1e-4, R = 0.09 deg²),
  :func:`steadyaim.kalman.filter_angles` with ``model="paper"``, one step per
  INS sample.
* **error compensation** ``ε = x̂_0 − x̂_N``: the filter's initial estimate minus
  its final optimal estimate (the amount by which the filter corrected its
  starting value). **ideal compensation** ``x̂_0 − (target azimuth, pitch)``: the
  correction that would bring the initial estimate onto the true line of sight
  (120°, 60°).
* **deviation estimate**: the filter's final error covariance ``P_N`` (deg²),
  the quantity of the paper's Figs. 3, 5, 7, ... (data-independent).

Pointing error (beyond the paper): the angle between the true line of sight and
the boresight the turntable points along, over the whole flight (lead-in with
the sudden gust included), for the pipelines of :data:`PIPELINES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..aiming import aim, los_vector, turntable_angles
from ..kalman import filter_angles
from ..rotations import angle_between, mount_matrix
from .flight import Flight, simulate_flight
from .scenario import Scenario, preset_scenario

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
    "write_outputs",
    "render_report",
    "format_table2",
    "format_pointing",
    "table2_rows",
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
        mount ``flight.C_turntable_from_body`` (the scenario's ``[mount]``).
    """
    if mount is None:
        return flight.C_turntable_from_body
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


def boresight_geo(flight: Flight, command) -> np.ndarray:
    """Geographic unit vector (N, 3) the turntable points along for a command (N, 2), rad.

    ``b_geo = C_body_from_geo_trueᵀ L3ᵀ I(az, el)``, with the true attitude.
    """
    cmd = np.asarray(command, dtype=float)
    b_tt = los_vector(cmd[..., 0], cmd[..., 1])
    b_body = b_tt @ flight.C_turntable_from_body  # L3ᵀ b  (row-vector form)
    # C_body_from_geo_trueᵀ b_body, per sample
    return np.matmul(b_body[:, None, :], flight.C_body_from_geo_true)[:, 0, :]


def _geo_angles(v) -> np.ndarray:
    ta = turntable_angles(v)
    return np.stack([np.asarray(ta.azimuth), np.asarray(ta.pitch)], axis=-1)


def _unwrap_near(a, ref):
    """Put azimuths on the 2π branch nearest ``ref``."""
    return ref + (a - ref + np.pi) % (2 * np.pi) - np.pi


def _paper_filter(z_deg, x0_deg, scn: Scenario):
    est, std = filter_angles(
        z_deg,
        model="paper",
        x0=x0_deg,
        degrees=True,
        return_std=True,
        q=scn.kalman_Q,
        r=scn.kalman_R,
        p0=scn.kalman_P0,
    )
    return est, std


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
    z_after = np.degrees(_geo_angles(boresight_geo(flight, cmd)[w]))
    z_after[:, 0] = np.degrees(_unwrap_near(np.radians(z_after[:, 0]), math.radians(tgt[0])))
    z = {"before": z_before, "after": z_after}
    x0 = {"before": z_before[0].copy(), "after": np.degrees(scn.initial_estimate[:2])}
    est, std, comp, ideal, dev = {}, {}, {}, {}, {}
    for kind in ("before", "after"):
        e, s = _paper_filter(z[kind], x0[kind], scn)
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
    hold = commanded_angles(flight, attitude=np.broadcast_to(a0, (n, 3)), mount=L3)
    out["body_fixed"] = angle_between(boresight_geo(flight, hold), los)
    cmd = commanded_angles(flight, mount=L3)
    out["raw"] = angle_between(boresight_geo(flight, cmd), los)
    cmd_paper = commanded_angles(flight, sequence="paper", mount=L3)
    out["paper"] = angle_between(
        boresight_geo(flight, _filter_cmd(cmd_paper, "paper", flight.dt)), los
    )
    for name, model in (("paper_zxy", "paper"), ("cv", "cv"), ("adaptive", "adaptive")):
        out[name] = angle_between(boresight_geo(flight, _filter_cmd(cmd, model, flight.dt)), los)
    if static_flight is not None:
        c = commanded_angles(static_flight)
        out["noise_floor"] = angle_between(
            boresight_geo(static_flight, _filter_cmd(c, "cv", static_flight.dt)), los
        )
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


def _static(scn: Scenario) -> Scenario:
    return scn.replace(turbulence=False, gust_amplitude=(0.0, 0.0, 0.0))


def run_reproduction(
    *, runs: int = 100, seed: int = 0, progress: bool = False, winds=("weak", "strong")
) -> Reproduction:
    """Run Table 2 and the pointing errors: one seeded run plus ``runs`` Monte-Carlo runs.

    The single run uses ``seed``; Monte-Carlo run ``i`` uses ``seed + 1 + i`` (so
    the single run is not one of them), for both wind cases.

    Parameters
    ----------
    runs : int
        Monte-Carlo runs per wind case (>= 2).
    seed : int
    progress : bool
        Show a tqdm progress bar.
    """
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 2:
        raise ValueError(f"runs must be an integer >= 2; got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer; got {seed!r}")
    scns = {w: preset_scenario(w) for w in winds}
    single, flights, p_single = {}, {}, {}
    # wind -> {"before" | "after": [(2,) ndarray per Monte-Carlo run]}
    comp: dict[str, dict[str, list[np.ndarray]]] = {w: {"before": [], "after": []} for w in winds}
    ideal: dict[str, dict[str, list[np.ndarray]]] = {w: {"before": [], "after": []} for w in winds}
    devs: dict[str, dict[str, list[np.ndarray]]] = {w: {"before": [], "after": []} for w in winds}
    pstats: dict = {w: {} for w in winds}
    total = len(winds) * (runs + 1)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="reproduce (Monte-Carlo flights)", unit="flight")
    try:
        for w in winds:
            scn = scns[w]
            for i in range(runs + 1):
                s = seed if i == 0 else seed + i
                fl = simulate_flight(scn, seed=s)
                tr = table2_run(fl)
                static = simulate_flight(_static(scn), seed=s)
                pe = pointing_errors(fl, static_flight=static)
                if i == 0:
                    single[w], flights[w], p_single[w] = tr, fl, pe
                else:
                    for kind in ("before", "after"):
                        comp[w][kind].append(tr.compensation[kind])
                        ideal[w][kind].append(tr.ideal[kind])
                        devs[w][kind].append(tr.deviation[kind])
                    for name, err in pe.items():
                        pstats[w].setdefault(name, []).append(_stats(err))
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()

    table2: dict = {}
    for col in COLUMNS:
        kind, w = col.split("_")
        if w not in winds:
            continue
        c = np.array(comp[w][kind])
        idl = np.array(ideal[w][kind])
        dv = np.array(devs[w][kind])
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
    }
    return Reproduction(table2, pointing, meta, single, flights, p_single)


# ----------------------------------------------------------------------------------------
# outputs

_COL_TEXT = {
    "before_weak": "before CT, weak wind",
    "after_weak": "after CT, weak wind",
    "before_strong": "before CT, strong wind",
    "after_strong": "after CT, strong wind",
}


def table2_rows(table2: dict) -> list[dict]:
    """Flat rows (column, angle, quantity, paper, single_run, mc_mean, mc_std, ideal)."""
    rows = []
    for col, entry in table2.items():
        for ang in ("azimuth", "pitch"):
            for qty, key in (("compensation_deg", ang), ("deviation_P_deg2", f"{ang}_deviation")):
                e = entry[key]
                rows.append(
                    {
                        "column": col,
                        "angle": ang,
                        "quantity": qty,
                        "paper": e["paper"],
                        "single_run": e["single_run"],
                        "mc_mean": e["mc_mean"],
                        "mc_std": e["mc_std"],
                        "ideal": e["ideal"],
                    }
                )
    return rows


def format_table2(table2: dict, runs: int) -> str:
    """Table 2 side by side as text (degrees; deviation = final P in deg²)."""
    head = (
        f"{'Table 2 column':24s} {'angle':8s} {'paper':>8s} {'one run':>9s} "
        f"{'MC mean ± std (N=' + str(runs) + ')':>24s} {'ideal (ours)':>13s} {'ideal (paper)':>14s}"
    )
    lines = ["Error compensation x0 − x_N (deg):", head, "-" * len(head)]
    for col, entry in table2.items():
        for ang in ("azimuth", "pitch"):
            e = entry[ang]
            mc = f"{e['mc_mean']:+.3f} ± {e['mc_std']:.3f}"
            lines.append(
                f"{_COL_TEXT[col]:24s} {ang:8s} {e['paper']:8.3f} {e['single_run']:+9.3f} "
                f"{mc:>24s} {e['ideal']:+13.3f} {e['paper_ideal']:14.1f}"
            )
    lines.append("")
    lines.append("Deviation estimate = final error covariance P_N of the paper filter (deg²):")
    for col, entry in table2.items():
        for ang in ("azimuth", "pitch"):
            e = entry[f"{ang}_deviation"]
            lines.append(
                f"{_COL_TEXT[col]:24s} {ang:8s} paper {e['paper']:.3f}   ours "
                f"{e['mc_mean']:.5f} (identical in every run: P does not depend on the data)"
            )
    return "\n".join(lines)


def format_pointing(pointing: dict) -> str:
    """Pointing-error table as text (mrad and degrees, Monte-Carlo mean ± std)."""
    lines = []
    for w, d in pointing.items():
        lines.append(f"Pointing error, {w} wind (whole flight; Monte-Carlo mean ± std):")
        head = (
            f"  {'pipeline':12s} {'RMS mrad':>16s} {'p95 mrad':>16s} {'max mrad':>16s} "
            f"{'RMS deg':>9s}"
        )
        lines.append(head)
        for name, v in d.items():
            if name == "best":
                continue
            cells = [
                f"{v[s]['mean_mrad']:8.2f} ± {v[s]['std_mrad']:5.2f}" for s in ("rms", "p95", "max")
            ]
            lines.append(
                f"  {name:12s} "
                + " ".join(f"{c:>16s}" for c in cells)
                + f" {v['rms']['mean_deg']:9.4f}"
            )
        lines.append(f"  best steadyaim pipeline: {d['best']}")
        lines.append("")
    return "\n".join(lines)


def _md_table2(table2: dict, runs: int) -> str:
    out = [
        f"| Table 2 column | angle | paper | one run (seed) | MC mean ± std (N = {runs}) "
        "| ideal (ours, MC mean) | ideal (paper text) |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for col, entry in table2.items():
        for ang in ("azimuth", "pitch"):
            e = entry[ang]
            out.append(
                f"| {_COL_TEXT[col]} | {ang} | {e['paper']:.3f}° | {e['single_run']:+.3f}° | "
                f"{e['mc_mean']:+.3f}° ± {e['mc_std']:.3f}° | {e['ideal']:+.3f}° "
                f"(± {e['ideal_mc_std']:.3f}) | {e['paper_ideal']:g}° |"
            )
    out.append("")
    out.append("| Table 2 column | angle | deviation, paper | deviation P_N, ours (deg²) |")
    out.append("|---|---|---:|---:|")
    for col, entry in table2.items():
        for ang in ("azimuth", "pitch"):
            e = entry[f"{ang}_deviation"]
            out.append(f"| {_COL_TEXT[col]} | {ang} | {e['paper']:.3f} | {e['mc_mean']:.5f} |")
    return "\n".join(out)


def _md_pointing(pointing: dict) -> str:
    out = []
    for w, d in pointing.items():
        out.append(f"**{w} wind** (best steadyaim pipeline: `{d['best']}`)\n")
        out.append("| pipeline | RMS (mrad) | p95 (mrad) | max (mrad) | RMS (deg) | max (deg) |")
        out.append("|---|---:|---:|---:|---:|---:|")
        for name, v in d.items():
            if name == "best":
                continue
            cells = [
                f"{v[s]['mean_mrad']:.2f} ± {v[s]['std_mrad']:.2f}" for s in ("rms", "p95", "max")
            ]
            out.append(
                f"| `{name}` | "
                + " | ".join(cells)
                + f" | {v['rms']['mean_deg']:.4f} | {v['max']['mean_deg']:.4f} |"
            )
        out.append("")
    return "\n".join(out)


def render_report(rep: Reproduction, figures: list[str]) -> str:
    """``report.md``: the numbers of this run, with their definitions and the discussion."""
    m = rep.meta
    t2 = rep.table2
    winds = m["winds"]
    fl = rep.flights[winds[0]]
    s = fl.scenario
    dev_lines, wander = [], []
    for w in winds:
        f = rep.flights[w]
        dd = np.degrees(f.attitude_true[f.window] - np.asarray(f.scenario.attitude))
        d, sd = dd.mean(axis=0), dd.std(axis=0)
        dev_lines.append(f"{w}: ({d[0]:+.2f}°, {d[1]:+.2f}°, {d[2]:+.2f}°)")
        wander.append(f"({sd[0]:.1f}°, {sd[1]:.1f}°, {sd[2]:.1f}°) {w}")
    before = [t2[c][a]["mc_std"] for c in ("before_weak", "before_strong") if c in t2
              for a in ("azimuth", "pitch")]
    b_lo = min(before, default=float("nan"))
    b_hi = max(before, default=float("nan"))
    pw = rep.pointing
    best = {w: pw[w]["best"] for w in winds}
    after = [
        t2[c][a] for c in ("after_weak", "after_strong") if c in t2 for a in ("azimuth", "pitch")
    ]
    zmax = max((abs(e["paper"] - e["mc_mean"]) / e["mc_std"] for e in after), default=float("nan"))
    sd_lo = min((e["mc_std"] for e in after), default=float("nan"))
    sd_hi = max((e["mc_std"] for e in after), default=float("nan"))

    def rms(w, n):
        return pw[w][n]["rms"]["mean_mrad"]

    figs = "\n".join(f"- `{f}`" for f in figures)
    txt = f"""# steadyaim reproduction of the paper's Section IV (Table 2, Figs. 2–17)

Generated by `steadyaim reproduce --runs {m["runs"]} --seed {m["seed"]}`: one seeded run
(seed {m["seed"]}) and {m["runs"]} Monte-Carlo runs (seeds {m["mc_seeds"]}) per wind case.
Each flight: {m["lead_in_s"]:g} s lead-in (the "1 − cosine" gust hits at
t = {s.gust_onset:g} s) followed by the {m["window_s"]:g} s aiming window of Table 1,
INS at {m["rate_hz"]:g} Hz ({m["samples_per_flight"]} samples per flight). Scenario
files: `steadyaim/scenarios/weak.toml`, `strong.toml` (see `docs/simulation.md`).

Attitude deviation of the seeded run, mean over the window (yaw, pitch, roll) from
(120°, 60°, 80°): {"; ".join(dev_lines)} (the paper: (−2°, +3°, 0°) weak,
(−4°, +6°, 0°) strong; the turbulence moves the attitude around this quasi-steady
deviation with a within-window std (yaw, pitch, roll) of {"; ".join(wander)} in the seeded
run, see `flight_*.png`).

## What is compared

* **Observations, before the coordinate transformation (CT)**: the INS yaw and pitch
  (the body attitude "directly used for the control of the turntable"). The filter starts
  from the first observation.
* **Observations, after CT**: the azimuth and pitch, in the geographic frame, of the
  boresight the turntable really points along when it is commanded through eqs. 14–19
  (corrected rotation order `zxy`, the scenario's mount L3) from the INS attitude. The
  filter starts from Table 1's initial estimate ((120.2°, 60.1°) weak, (120.5°, 60.4°)
  strong).
* **Filter**: the paper's (eqs. 24–30; Table 1 P0 = 1, Q = 1e-4, R = 0.09, in deg²),
  `steadyaim.kalman.filter_angles(model="paper")`, one step per INS sample.
* **Error compensation** (the paper's term is ambiguous; this is our reading):
  `ε = x̂₀ − x̂_N`, the filter's **initial estimate minus its final optimal estimate**,
  i.e. how far the filter moved its starting value. The **ideal compensation** is
  `x̂₀ − (120°, 60°)`, the correction that would put the initial estimate on the true line
  of sight. (The paper prints magnitudes; ours are signed.)
* **Deviation estimate** (Table 2 rows 2 and 4, Figs. 3, 5, 7, …): the filter's final
  error covariance `P_N` in deg².

## Table 2 side by side

{_md_table2(t2, m["runs"])}

### Why the "before" columns are near zero

Before the transformation the filter's initial estimate and all its observations are
the *disturbed* body attitude: nothing the filter sees carries the information that the
target is at (120°, 60°). A filter can only smooth what it is given, so `x̂₀ − x̂_N` is just
the difference between the first observation and the smoothed last ones — zero on
average (Monte-Carlo mean near 0) — while the compensation actually needed (the "ideal"
column) is the wind deviation itself, about −2°/+3° (weak) and −4°/+6° (strong). In the
paper this difference is 0.003°–0.015° because its simulated attitude is constant; here
the Dryden turbulence keeps moving the UAV, so the single-run values scatter by the
Monte-Carlo std shown ({b_lo:.1f}°–{b_hi:.1f}°) — still with mean ≈ 0, and still nowhere
near the needed correction. This is the paper's point, reproduced: no amount of filtering of the
untransformed angles compensates the wind.

### After the transformation

The transformation uses the measured attitude to re-point the turntable, so the observed
boresight is on the target up to the INS error, and the filter, started at Table 1's
initial estimate, converges to it: the compensation is the ideal 0.2°/0.1° (0.5°/0.4°)
minus the filter's final estimation error. Our Monte-Carlo means
({t2["after_weak"]["azimuth"]["mc_mean"]:.3f}°, {t2["after_weak"]["pitch"]["mc_mean"]:.3f}°
weak; {t2["after_strong"]["azimuth"]["mc_mean"]:.3f}°,
{t2["after_strong"]["pitch"]["mc_mean"]:.3f}° strong) are the ideal to within the
final estimation error; the paper's 0.165°/0.083° and 0.455°/0.357° lie within
{zmax:.1f} Monte-Carlo standard deviations (± {sd_lo:.3f}° .. {sd_hi:.3f}°) of our means, so
each of them is a plausible single draw of this distribution. (All four of the paper's
values are below the ideal, by 0.017°–0.045°; under our model that happens by chance
once in 16 experiments, so the paper's filter may also have been slightly short of
convergence.)

### Where our numbers differ from the paper's, and why

1. **Before columns**: larger scatter than 0.003°–0.015° because of continuous turbulence
   (see above); the paper's simulation has none.
2. **Deviation estimate**: our `P_N` is {t2["after_weak"]["azimuth_deviation"]["mc_mean"]:.5f} deg²,
   the steady state of the Table 1 filter, `P∞ = (−Q + √(Q² + 4QR))/2 = 0.00295` deg²; it
   is the same in all four columns, as the paper's 0.002 is. It does not depend on the
   data. With 60 one-second steps it would be 0.00306 deg², so the paper's 0.002 is not
   P of this filter at any sample rate; it may be a rounding or a different quantity.
3. **Rotation order**: Table 2 uses the corrected order `zxy`. With eq. 14 taken literally
   (`Lz Lx Ly`) and an INS that reports the usual heading–pitch–roll angles, the
   transformation at (120°, 60°, 80°) points the turntable 149° away from the target
   (the `paper` pipeline below); the paper's own numbers can only come from a simulation in
   which the attitude is *defined* by eq. 14.
4. **Sample rate**: the paper does not give one; we use {m["rate_hz"]:g} Hz. The Table 1
   filter works per step, so its time constant is about 30 steps (0.3 s here).

## Beyond the paper: pointing error

Angle between the true line of sight to the target and the boresight the turntable
points along, over the whole flight (lead-in with the sudden gust included), Monte-Carlo
mean ± std of each run's statistic:

{_md_pointing(pw)}
Pipelines: {"; ".join(f"`{k}` — {v}" for k, v in m["pipelines"].items())}.

Reading: the wind moves an unstabilised boresight (`body_fixed`) by
{rms(winds[0], "body_fixed"):.0f} mrad RMS ({winds[0]}) and {rms(winds[-1], "body_fixed"):.0f} mrad
({winds[-1]}); the transformation of the raw INS angles (`raw`) brings that down to the INS
error, {rms(winds[0], "raw"):.2f} mrad RMS. The paper's method taken literally (`paper`) is
off by {pw[winds[0]]["paper"]["rms"]["mean_deg"]:.0f}° because of the rotation order. With the
order corrected, the paper's filter (`paper_zxy`) smooths the noise but lags the UAV's
motion: {rms(winds[0], "paper_zxy"):.2f} mrad RMS ({winds[0]}), {rms(winds[-1], "paper_zxy"):.2f}
mrad ({winds[-1]}). steadyaim's best (`{best[winds[-1]]}`) smooths the noise and follows the
motion: {rms(winds[0], best[winds[0]]):.2f} mrad ({winds[0]}), {rms(winds[-1], best[winds[-1]]):.2f}
mrad ({winds[-1]}), against a sensor-noise floor of {rms(winds[0], "noise_floor"):.2f} mrad (the
same filter on the same INS when the UAV does not move).

## Figures

PNG files in this directory (Figs. 2–17 of the paper from the seeded run, plus flight
overviews and the pointing-error plot):

{figs}
"""
    return txt


def write_outputs(rep: Reproduction, out_dir, *, figures: bool = True) -> dict[str, list[str]]:
    """Write ``table2.json``, ``table2.csv``, ``pointing.json``, ``report.md`` and the PNGs."""
    import csv
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table2.json").write_text(json.dumps({"table2": rep.table2, "meta": rep.meta}, indent=2))
    rows = table2_rows(rep.table2)
    with open(out / "table2.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        for r in rows:
            wr.writerow({k: ("" if v is None else v) for k, v in r.items()})
    (out / "pointing.json").write_text(json.dumps(rep.pointing, indent=2))
    figs: list[str] = []
    if figures:
        from .plots import paper_figures, plot_flight, plot_pointing

        figs += [p.name for p in paper_figures(rep.single, out)]
        for w, fl in rep.flights.items():
            figs.append(plot_flight(fl, out / f"flight_{w}.png").name)
        labels = dict(rep.meta["pipelines"])
        figs.append(
            plot_pointing(
                rep.pointing,
                rep.pointing_single,
                rep.flights,
                out / "pointing_error.png",
                labels=labels,
            ).name
        )
    (out / "report.md").write_text(render_report(rep, figs))
    files = ["table2.json", "table2.csv", "pointing.json", "report.md", *figs]
    return {"dir": [str(out)], "files": files}
