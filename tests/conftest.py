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
