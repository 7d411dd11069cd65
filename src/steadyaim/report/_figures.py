"""How a report draws a PNG: matplotlib on the Agg backend (no display), saved, closed."""

from __future__ import annotations


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (headless: works without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int) -> None:
    """Write ``fig`` to ``path`` at ``dpi`` and close it (also when the write fails)."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
