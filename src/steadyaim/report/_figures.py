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
    from pathlib import Path

    import matplotlib.pyplot as plt

    from steadyaim.io.files import open_output

    try:
        with open_output(path, "wb", "figure") as fh:
            fig.savefig(fh, dpi=dpi, format=Path(path).suffix[1:].lower() or None)
    finally:
        plt.close(fig)
