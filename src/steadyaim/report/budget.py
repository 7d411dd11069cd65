"""Text table and stacked-bar figure of an error budget (:mod:`steadyaim.analysis.budget`)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["format_budget", "plot_budget", "format_latency_table"]

_LABELS = {
    "attitude_noise": "attitude noise (white)",
    "attitude_bias": "attitude bias (coloured + misalignment)",
    "gyro": "gyro (noise, bias, scale)",
    "mount": "mount knowledge",
    "latency": "latency",
    "position": "own position",
    "servo": "servo tracking",
    "wind": "wind (turbulence + gust)",
}


def format_budget(b: dict) -> str:
    """The budget as a text table (mrad)."""
    lines = [
        f"error budget: scenario {b['scenario']}, error model {b['error_model']}, "
        f"pipeline {b['pipeline']}, latency compensation "
        f"{'on' if b['latency_compensation'] else 'off'}, seeds {b['seeds']}, "
        f"{b['duration_s']:g} s window",
        f"  RMS pointing error, everything on: {b['rms_mrad']:.3f} mrad "
        f"(everything off: {b['floor_mrad']:.3f} mrad)",
        f"  {'source switched off':<42s} {'RMS without':>12s} {'variance':>12s} "
        f"{'contribution':>13s} {'share':>7s}",
        f"  {'':<42s} {'[mrad]':>12s} {'[mrad²]':>12s} {'[mrad]':>13s} {'':>7s}",
    ]
    tot2 = b["rms_mrad"] ** 2
    for c, v in b["variance_mrad2"].items():
        share = 100.0 * v / tot2 if tot2 > 0 else 0.0
        lines.append(f"  {_LABELS.get(c, c):<42s} {b['without_mrad'][c]:12.3f} {v:12.4f} "
                     f"{b['contribution_mrad'][c]:13.3f} {share:6.1f}%")
    inter = b["interaction_mrad2"]
    lines.append(f"  {'interaction (RMS² − Σ variance)':<42s} {'':>12s} {inter:12.4f} "
                 f"{'':>13s} {100.0 * inter / tot2 if tot2 > 0 else 0.0:6.1f}%")
    return "\n".join(lines)


def format_latency_table(t: dict) -> str:
    """The latency sweep as a text table (mrad)."""
    lines = [f"latency sweep: scenario {t['scenario']}, error model {t['error_model']} "
             f"(jitter {t['jitter_ms']:g} ms), seeds {t['seeds']}, {t['duration_s']:g} s window",
             f"  {'latency':>8s} {'closed loop':>23s} {'paper open loop':>23s} {'raw INS':>9s}",
             f"  {'[ms]':>8s} {'compensated':>11s} {'not':>11s} {'compensated':>11s} "
             f"{'not':>11s} {'[mrad]':>9s}"]
    for r in t["rows"]:
        lines.append(f"  {r['latency_ms']:8g} {r['closed_loop_on']:11.3f} "
                     f"{r['closed_loop_off']:11.3f} {r['paper_open_loop_on']:11.3f} "
                     f"{r['paper_open_loop_off']:11.3f} {r['sensor_floor']:9.3f}")
    return "\n".join(lines)


def plot_budget(b: dict, path) -> Path:
    """Stacked bar of the variance contributions (mrad²), with the total and the floor."""
    from steadyaim.report._figures import pyplot, save_figure

    plt = pyplot()

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 5.5))
    bottom = 0.0
    items = [(c, v) for c, v in b["variance_mrad2"].items() if v > 0]
    cmap = plt.get_cmap("tab10")
    for i, (c, v) in enumerate(items):
        ax.bar(0, v, bottom=bottom, color=cmap(i % 10), width=0.5,
               label=f"{_LABELS.get(c, c)}: {b['contribution_mrad'][c]:.3g} mrad")
        bottom += v
    inter = b["interaction_mrad2"]
    neg = sum(v for v in b["variance_mrad2"].values() if v < 0)
    if inter + neg > 0:
        ax.bar(0, inter + neg, bottom=bottom, color="0.8", width=0.5,
               label=f"interaction / negative terms: {inter + neg:.3g} mrad²")
    tot2 = b["rms_mrad"] ** 2
    ax.axhline(tot2, color="k", lw=1, ls="--", label=f"total RMS² ({b['rms_mrad']:.3g} mrad)²")
    ax.axhline(b["floor_mrad"] ** 2, color="k", lw=1, ls=":",
               label=f"all sources off ({b['floor_mrad']:.3g} mrad)²")
    ax.set_xlim(-0.6, 2.4)
    ax.set_xticks([0])
    ax.set_xticklabels([f"{b['scenario']}\n{b['error_model']}"])
    ax.set_ylabel("pointing-error variance [mrad²]")
    ax.set_title(f"error budget ({b['pipeline']}, seeds {b['seeds']})")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    save_figure(fig, path, 120)
    return path
