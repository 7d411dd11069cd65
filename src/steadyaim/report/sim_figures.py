"""PNG figures of the simulation and of the reproduction (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from steadyaim.report._figures import pyplot as _plt
from steadyaim.report._figures import save_figure

__all__ = ["paper_figures", "plot_flight", "plot_pointing", "FIGURES"]


#: Paper figure number -> (wind, kind, angle, what).
FIGURES: dict[int, tuple[str, str, str, str]] = {}
_n = 2
for _wind in ("weak", "strong"):
    for _kind in ("before", "after"):
        for _ang in ("azimuth", "pitch"):
            FIGURES[_n] = (_wind, _kind, _ang, "estimate")
            FIGURES[_n + 1] = (_wind, _kind, _ang, "deviation")
            _n += 2

_KIND_TEXT = {
    "before": "before coordinate transformation",
    "after": "after coordinate transformation",
}


def paper_figures(single: dict, out_dir, *, paper_dev: float = 0.002,
                  numbers=None) -> list[Path]:
    """Figs. 2-17: optimal estimates and deviation estimates, one PNG each.

    Parameters
    ----------
    single : dict
        wind -> :class:`~steadyaim.analysis.reproduce.Table2Run` of the seeded run.
    out_dir : path
    numbers : iterable of int, optional
        Only these figure numbers (default all of :data:`FIGURES`).

    Returns
    -------
    list of Path
        The files written (``fig02_weak_before_azimuth_estimate.png`` ...).
    """
    plt = _plt()
    out = Path(out_dir)
    files = []
    for num, (wind, kind, ang, what) in FIGURES.items():
        if wind not in single or (numbers is not None and num not in numbers):
            continue
        tr = single[wind]
        j = 0 if ang == "azimuth" else 1
        t = tr.t
        title = (
            f"Fig. {num}: {'optimal' if what == 'estimate' else 'deviation of'} {ang} "
            f"{'estimate' if what == 'estimate' else 'estimate'}, {_KIND_TEXT[kind]} ({wind} wind)"
        )
        if what == "estimate":
            fig, ax = plt.subplots(figsize=(7.5, 4.0))
            ax.plot(
                t,
                tr.z[kind][:, j],
                ".",
                ms=1.5,
                color="0.65",
                label="observation z (INS)" if kind == "before" else "observation z (transformed)",
            )
            ax.plot(t, tr.est[kind][:, j], color="C0", lw=1.4, label="optimal estimate x̂")
            ax.axhline(
                tr.target[j],
                color="C2",
                ls="--",
                lw=1.0,
                label=f"true line of sight {tr.target[j]:.0f}°",
            )
            ax.plot(
                [t[0]],
                [tr.x0[kind][j]],
                "o",
                color="C3",
                ms=5,
                label=f"initial estimate {tr.x0[kind][j]:.3f}°",
            )
            c = tr.compensation[kind][j]
            ax.set_title(title, fontsize=9)
            ax.text(
                0.99,
                0.02,
                f"compensation x̂0 − x̂N = {c:+.3f}°",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=8,
            )
            ax.set_ylabel(f"{ang} (deg)")
            lo = np.percentile(tr.z[kind][:, j], [0.5, 99.5])
            pad = 0.15 * (lo[1] - lo[0] + 1e-3)
            ymin = min(lo[0], tr.target[j], tr.x0[kind][j]) - pad
            ymax = max(lo[1], tr.target[j], tr.x0[kind][j]) + pad
            ax.set_ylim(ymin, ymax)
        else:
            fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.0), sharex=True)
            P = tr.std[kind][:, j] ** 2
            ax.semilogy(t, P, color="C0", lw=1.4, label="error covariance P (filter)")
            ax.axhline(paper_dev, color="C3", ls=":", lw=1.0, label=f"paper Table 2: {paper_dev}")
            ax.set_ylabel("P (deg²)")
            ax.set_title(title, fontsize=9)
            ax.legend(fontsize=7, loc="upper right")
            r = tr.z[kind][:, j] - tr.est[kind][:, j]
            ax2.plot(t, r, ".", ms=1.5, color="0.5", label="z − x̂")
            s = tr.std[kind][:, j]
            ax2.fill_between(t, -s, s, color="C0", alpha=0.3, label="±1σ of x̂ (√P)")
            ax2.set_ylabel("deviation (deg)")
            ax2.legend(fontsize=7, loc="upper right")
            ax = ax2
        ax.set_xlabel("time in the aiming window (s)")
        if what == "estimate":
            ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
        fig.subplots_adjust(
            left=0.13, right=0.98, top=0.92, bottom=0.12 if what == "estimate" else 0.1
        )
        f = out / f"fig{num:02d}_{wind}_{kind}_{ang}_{what}.png"
        save_figure(fig, f, 100)
        files.append(f)
    return files


def plot_flight(flight, path, *, title: str | None = None) -> Path:
    """Flight overview: attitude deviation (true and INS), body rates and wind, vs time."""
    plt = _plt()
    a0 = np.degrees(np.asarray(flight.scenario.attitude))
    t = flight.t
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    names = ("yaw", "pitch", "roll")
    for i in range(3):
        axs[0].plot(
            t, np.degrees(flight.attitude_ins[:, i]) - a0[i], ".", ms=0.8, color=f"C{i}", alpha=0.25
        )
        axs[0].plot(
            t,
            np.degrees(flight.attitude_true[:, i]) - a0[i],
            color=f"C{i}",
            lw=1.2,
            label=f"{names[i]} (true; dots: INS)",
        )
    axs[0].set_ylabel("attitude − set point (deg)")
    for i, n in enumerate(("x (pitch)", "y (roll)", "z (yaw)")):
        axs[1].plot(t, np.degrees(flight.rates_body_true[:, i]), lw=0.8, label=f"about {n}")
    axs[1].set_ylabel("body rate (deg/s)")
    for i, n in enumerate(("x lateral", "y longitudinal", "z vertical")):
        axs[2].plot(t, flight.wind[:, i], lw=0.8, label=n)
    axs[2].set_ylabel("gust velocity, body axes (m/s)")
    axs[2].set_xlabel("time (s)")
    for ax in axs:
        ax.axvline(flight.t[flight.window_start], color="k", ls=":", lw=0.8)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    s = flight.scenario
    axs[0].set_title(
        title
        or f"scenario {s.name}: seed {flight.seed}; dotted line = start of the "
        f"{s.duration:g} s aiming window",
        fontsize=9,
    )
    fig.subplots_adjust(left=0.1, right=0.98, top=0.95, bottom=0.07, hspace=0.12)
    save_figure(fig, path, 100)
    return Path(path)


def plot_pointing(pointing: dict, single: dict, flights: dict, path, *, labels: dict) -> Path:
    """Pointing error: Monte-Carlo RMS/p95/max with error bars, and the single run vs time."""
    plt = _plt()
    winds = list(pointing)
    names = [n for n in labels if n in pointing[winds[0]]]
    fig, axs = plt.subplots(1 + len(winds), 1, figsize=(9, 3.6 * (1 + len(winds))))
    ax = axs[0]
    width = 0.8 / (3 * len(winds))
    x = np.arange(len(names))
    k = 0
    for w in winds:
        for stat, hatch in (("rms", ""), ("p95", "//"), ("max", "..")):
            m = [pointing[w][n][stat]["mean_mrad"] for n in names]
            e = [pointing[w][n][stat]["std_mrad"] for n in names]
            ax.bar(
                x + (k - 1.5 * len(winds) + 0.5) * width,
                m,
                width,
                yerr=e,
                capsize=2,
                hatch=hatch,
                color="C0" if w == winds[0] else "C1",
                alpha=0.8,
                label=f"{w}: {stat}",
            )
            k += 1
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels(names, fontsize=8)
    ax.set_ylabel("pointing error (mrad)")
    ax.set_title("Pointing error over the flight, Monte-Carlo mean ± std", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, axis="y")
    for ax, w in zip(axs[1:], winds):
        t = flights[w].t
        for n in names:
            ax.semilogy(t, np.maximum(single[w][n] * 1e3, 1e-3), lw=0.8, label=n)
        ax.set_ylabel("pointing error (mrad)")
        ax.set_xlabel("time (s)")
        ax.set_title(f"{w} wind, single seeded run", fontsize=9)
        ax.legend(fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.96, bottom=0.06, hspace=0.35)
    save_figure(fig, path, 100)
    return Path(path)
