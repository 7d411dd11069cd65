from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

DATA = Path(__file__).parent / "data"

settings.register_profile(
    "steadyaim",
    derandomize=True,
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("steadyaim")


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


@pytest.fixture
def data_dir() -> Path:
    return DATA


@pytest.fixture
def saved_figures(monkeypatch):
    """Every matplotlib Figure saved while the test runs, as ``{file name: Figure}``.

    Plot tests inspect what was drawn (axis labels and units, lines, data) on the
    same Figure objects the code wrote to disk, whichever function or CLI command
    wrote them.
    """
    from matplotlib.figure import Figure

    saved: dict = {}
    original = Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        # a path, or the file steadyaim.io.files.open_output opened for it
        saved[Path(getattr(fname, "name", fname)).name] = self
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return saved
