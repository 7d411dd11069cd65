"""Imported by the local cluster's fork server when a command renders figures on the
cluster (``reproduce --scheduler local``, :func:`steadyaim.analysis._dask.prestart_local`):
matplotlib with the Agg backend, its fonts and text layout loaded once by one tiny
figure, so each worker forks with them instead of loading them on its first figure.
Anywhere else (a doctest collection, a plain import) importing it does nothing."""

from __future__ import annotations

import os


def warm() -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(2, 2))
    ax[0].plot([1.0, 2.0], [1.0, 2.0], ".", label="x̂ ±1σ")
    ax[1].semilogy([1.0, 2.0], [1e-3, 1.0])
    ax[1].bar([0, 1], [1.0, 2.0], yerr=[0.1, 0.1], hatch="//")
    ax[0].legend(fontsize=7)
    ax[0].set_title("P (deg²)", fontsize=9)
    fig.savefig(io.BytesIO(), format="png", dpi=30)
    plt.close(fig)


if os.environ.get("STEADYAIM_WARM_FORKSERVER") in ("1", "reproduce"):
    try:
        warm()
    except Exception:  # noqa: BLE001 - a cold worker is slower, never wrong
        pass
