"""Report of a sweep (:mod:`steadyaim.analysis.sweep`): ``summary.csv`` and ``sweep.png``."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import numpy as np

from steadyaim.analysis.sweep import SweepSpec, canonical
from steadyaim.io.files import open_output, write_output

__all__ = ["write_summary_csv", "plot_sweep"]


def write_summary_csv(path, summary: list[dict]) -> Path:
    """``summary.csv``: one row per cell (axis values, ``n``, ``failed``, and per metric its
    ``_mean``, ``_std``, ``_ci95_lo``, ``_ci95_hi``); empty fields for NaN."""
    path = Path(path)
    if not summary:
        write_output(path, "")
        return path
    cols = list(summary[0])
    with open_output(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for s in summary:
            w.writerow(["" if isinstance(s[c], float) and math.isnan(s[c]) else
                        (json.dumps(s[c]) if isinstance(s[c], (list, bool)) else s[c])
                        for c in cols])
    return path


def _label(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return json.dumps(v) if not isinstance(v, str) else v


def plot_sweep(summary: list[dict], spec: SweepSpec, path, *,
               metric: str = "los_error_rms_mrad") -> Path:
    """One panel per axis pair: the mean ``metric`` over seeds (and the other axes) as a
    heat map; a single axis gives one panel with the mean and its 95 % interval."""
    from steadyaim.report._figures import pyplot, save_figure

    plt = pyplot()
    path = Path(path)
    names = list(spec.axes)
    pairs = list(itertools.combinations(names, 2))
    if not pairs:
        fig, ax = plt.subplots(figsize=(6, 4))
        n = names[0]
        x = np.arange(len(spec.axes[n]))
        by = {json.dumps(canonical(s[n])): s for s in summary}
        mean, lo, hi = (np.array([by.get(json.dumps(canonical(v)), {}).get(f"{metric}_{q}",
                                                                          np.nan)
                                  for v in spec.axes[n]], dtype=float)
                        for q in ("mean", "ci95_lo", "ci95_hi"))
        ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], fmt="o-", capsize=4)
        ax.set_xticks(x, [_label(v) for v in spec.axes[n]])
        ax.set_xlabel(n)
        ax.set_ylabel(f"{metric} (mean, 95 % CI)")
        ax.grid(alpha=0.3)
    else:
        k = len(pairs)
        ncol = min(3, k)
        nrow = math.ceil(k / ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 4.2 * nrow), squeeze=False)
        for ax in axs.flat[k:]:
            ax.set_visible(False)
        for ax, (a, b) in zip(axs.flat, pairs):
            va, vb = spec.axes[a], spec.axes[b]
            ia = {json.dumps(canonical(v)): i for i, v in enumerate(va)}
            ib = {json.dumps(canonical(v)): i for i, v in enumerate(vb)}
            acc = np.zeros((len(vb), len(va)))
            cnt = np.zeros_like(acc)
            for s in summary:
                m = s.get(f"{metric}_mean", math.nan)
                if isinstance(m, float) and math.isfinite(m):
                    j, i = ib[json.dumps(canonical(s[b]))], ia[json.dumps(canonical(s[a]))]
                    acc[j, i] += m
                    cnt[j, i] += 1
            grid = np.where(cnt > 0, acc / np.maximum(cnt, 1), np.nan)
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            for j in range(grid.shape[0]):
                for i in range(grid.shape[1]):
                    if np.isfinite(grid[j, i]):
                        ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center",
                                color="w", fontsize=8)
            ax.set_xticks(range(len(va)), [_label(v) for v in va], rotation=30)
            ax.set_yticks(range(len(vb)), [_label(v) for v in vb])
            ax.set_xlabel(a)
            ax.set_ylabel(b)
            fig.colorbar(im, ax=ax, label=f"{metric} (mean)")
    fig.suptitle(f"sweep of {spec.base} ({spec.pipeline}, {spec.seeds} seeds per cell)")
    fig.tight_layout()
    save_figure(fig, path, 110)
    return path
