"""Reproduction results (:class:`~steadyaim.analysis.reproduce.Reproduction`) as text,
``table2.json`` / ``table2.csv`` / ``pointing.json``, ``report.md`` and figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from steadyaim.analysis.reproduce import Reproduction
from steadyaim.io.files import open_output, write_output

__all__ = ["table2_rows", "format_table2", "format_pointing", "render_report", "write_outputs"]

_COL_TEXT = {
    "before_weak": "before CT, weak wind",
    "after_weak": "after CT, weak wind",
    "before_strong": "before CT, strong wind",
    "after_strong": "after CT, strong wind",
}


def _cells(table2: dict, suffix: str = "") -> list[tuple]:
    """``(column, angle, entry)`` of every Table 2 cell (``suffix="_deviation"``: its
    deviation estimate)."""
    return [(col, ang, entry[ang + suffix]) for col, entry in table2.items()
            for ang in ("azimuth", "pitch")]


def table2_rows(table2: dict) -> list[dict]:
    """Flat rows (column, angle, quantity, paper, single_run, mc_mean, mc_std, ideal)."""
    keys = ("paper", "single_run", "mc_mean", "mc_std", "ideal")
    return [{"column": col, "angle": ang, "quantity": qty, **{k: e[k] for k in keys}}
            for col, entry in table2.items() for ang in ("azimuth", "pitch")
            for qty, e in (("compensation_deg", entry[ang]),
                           ("deviation_P_deg2", entry[f"{ang}_deviation"]))]


def format_table2(table2: dict, runs: int) -> str:
    """Table 2 side by side as text (degrees; deviation = final P in deg²)."""
    head = (
        f"{'Table 2 column':24s} {'angle':8s} {'paper':>8s} {'one run':>9s} "
        f"{'MC mean ± std (N=' + str(runs) + ')':>24s} {'ideal (ours)':>13s} {'ideal (paper)':>14s}"
    )
    lines = ["Error compensation x0 − x_N (deg):", head, "-" * len(head)]
    for col, ang, e in _cells(table2):
        mc = f"{e['mc_mean']:+.3f} ± {e['mc_std']:.3f}"
        lines.append(
            f"{_COL_TEXT[col]:24s} {ang:8s} {e['paper']:8.3f} {e['single_run']:+9.3f} "
            f"{mc:>24s} {e['ideal']:+13.3f} {e['paper_ideal']:14.1f}"
        )
    lines.append("")
    lines.append("Deviation estimate = final error covariance P_N of the paper filter (deg²):")
    for col, ang, e in _cells(table2, "_deviation"):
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
    for col, ang, e in _cells(table2):
        out.append(
            f"| {_COL_TEXT[col]} | {ang} | {e['paper']:.3f}° | {e['single_run']:+.3f}° | "
            f"{e['mc_mean']:+.3f}° ± {e['mc_std']:.3f}° | {e['ideal']:+.3f}° "
            f"(± {e['ideal_mc_std']:.3f}) | {e['paper_ideal']:g}° |"
        )
    out.append("")
    out.append("| Table 2 column | angle | deviation, paper | deviation P_N, ours (deg²) |")
    out.append("|---|---|---:|---:|")
    for col, ang, e in _cells(table2, "_deviation"):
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
  `steadyaim.estimation.kalman.filter_angles(model="paper")`, one step per INS sample.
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


def _figure_job(job) -> str:
    """Render one PNG of :func:`write_outputs` (a task: runs on a worker); its file name."""
    from steadyaim.report.sim_figures import paper_figures, plot_flight, plot_pointing

    kind, *args = job
    if kind == "pointing":
        pointing, single, flights, out, labels = args
        return plot_pointing(pointing, single, flights, out / "pointing_error.png",
                             labels=labels).name
    if kind == "paper":
        single, num, out = args
        return paper_figures(single, out, numbers=(num,))[0].name
    fl, w, out = args
    return plot_flight(fl, out / f"flight_{w}.png").name


def write_outputs(rep: Reproduction, out_dir, *, figures: bool = True,
                  scheduler="none") -> dict[str, list[str]]:
    """Write ``table2.json``, ``table2.csv``, ``pointing.json``, ``report.md`` and the PNGs.

    ``scheduler`` ("none", or the Client of :func:`steadyaim.analysis._dask.scheduler_session`)
    is where the PNGs are rendered; the files are the same either way."""
    import csv
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_output(out / "table2.json",
                 json.dumps({"table2": rep.table2, "meta": rep.meta}, indent=2))
    rows = table2_rows(rep.table2)
    with open_output(out / "table2.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        for r in rows:
            wr.writerow({k: ("" if v is None else v) for k, v in r.items()})
    write_output(out / "pointing.json", json.dumps(rep.pointing, indent=2))
    figs: list[str] = []
    if figures:
        from steadyaim.analysis._dask import TaskFailed, run_tasks
        from steadyaim.report.sim_figures import FIGURES

        # one task per PNG, the slowest first: on a cluster (``scheduler``, as the
        # simulation's) the figures render in parallel, as ``none`` they render here
        labels = dict(rep.meta["pipelines"])
        jobs: list[tuple] = [("pointing", rep.pointing, rep.pointing_single, rep.flights, out,
                              labels)]
        jobs += [("paper", {w: rep.single[w]}, num, out)
                 for num, (w, *_rest) in FIGURES.items() if w in rep.single]
        jobs += [("flight", fl, w, out) for w, fl in rep.flights.items()]
        done = run_tasks(_figure_job, jobs, scheduler=scheduler, key_prefix="reproduce-figure")
        for job, res in zip(jobs, done):
            if isinstance(res, TaskFailed):
                raise RuntimeError(f"figure {job[0]} failed: {res.error}")
        # the report lists them in the paper's order, then the flights, then pointing
        figs = [*done[1:], done[0]]
    write_output(out / "report.md", render_report(rep, figs))
    files = ["table2.json", "table2.csv", "pointing.json", "report.md", *figs]
    return {"dir": [str(out)], "files": files}
