"""Figures of the pipeline comparison (:func:`steadyaim.analysis.closed_loop.compare_pipelines`)."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_pipelines"]


def plot_pipelines(results: dict, out_dir, *, title: str = "") -> list:
    """PNG plots: LOS error over time, and joint angles over time. Returns the paths."""
    from pathlib import Path

    from steadyaim.report._figures import pyplot, save_figure

    plt = pyplot()

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(10, 5))
    for name, r in results.items():
        w = r.window
        ax.semilogy(r.t[w], np.maximum(r.los_error[w] * 1e3, 1e-4), lw=0.8, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("line-of-sight error [mrad]")
    ax.set_title(f"line-of-sight error {title}".strip())
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    p = out_dir / "los_error.png"
    save_figure(fig, p, 120)
    paths.append(p)

    fig, ax = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for name, r in results.items():
        w = r.window
        ax[0].plot(r.t[w], np.degrees(r.azimuth[w]), lw=0.8, label=name)
        ax[1].plot(r.t[w], np.degrees(r.pitch[w]), lw=0.8, label=name)
    ax[0].set_ylabel("azimuth joint [deg]")
    ax[1].set_ylabel("pitch joint [deg]")
    ax[1].set_xlabel("time [s]")
    ax[0].set_title(f"joint angles {title}".strip())
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend()
    fig.tight_layout()
    p = out_dir / "joint_angles.png"
    save_figure(fig, p, 120)
    paths.append(p)
    return paths
