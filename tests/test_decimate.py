"""The reports' one decimation (``steadyaim.report._decimate.minmax_indices``): no peak lost.

Properties on random walks with spikes and NaN gaps, against a plain loop over the raw
samples (the oracle): each bucket's drawn min and max are the raw ones, a bucket with a gap
draws a gap, no drawn line joins two buckets across a gap, and a short series is kept whole.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from steadyaim.report._decimate import DISPLAY_POINTS, minmax_indices


@st.composite
def signals(draw):
    n = draw(st.integers(2, 6_000))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.standard_normal(n))
    for i in rng.integers(0, n, draw(st.integers(0, 20))):  # one-sample spikes, both ways
        y[i] += rng.choice([-1.0, 1.0]) * rng.uniform(50.0, 500.0)
    for _ in range(draw(st.integers(0, 6))):  # NaN gaps, from one sample to long runs
        a = int(rng.integers(0, n))
        y[a:a + int(rng.integers(1, max(2, n // 4)))] = np.nan
    return y, draw(st.integers(2, 700))


@given(signals())
def test_every_buckets_extremes_and_gaps_survive(sig):
    y, max_points = sig
    n = y.size
    idx, size = minmax_indices(y, max_points)
    assert np.all(np.diff(idx) > 0) and idx[0] >= 0 and idx[-1] < n
    if n <= max_points:
        assert size == 1 and np.array_equal(idx, np.arange(n))
        return
    assert size == math.ceil(n / (max_points // 2))
    kept = np.zeros(n, bool)
    kept[idx] = True
    n_gap_buckets = 0
    for a in range(0, n, size):  # the oracle: each bucket of raw samples, one by one
        raw, drawn = y[a:a + size], y[a:a + size][kept[a:a + size]]
        assert drawn.size >= 1
        if np.isnan(raw).all():
            assert np.isnan(drawn).all()
        else:
            assert np.nanmax(drawn) == np.nanmax(raw) and np.nanmin(drawn) == np.nanmin(raw)
        if np.isnan(raw).any():
            n_gap_buckets += 1
            assert np.isnan(drawn).any()  # the line breaks in this bucket too
    assert idx.size <= 2 * math.ceil(n / size) + 2 * n_gap_buckets
    # two consecutive drawn samples in different buckets are joined only where the raw
    # samples between them hold no gap
    nan_before = np.r_[0, np.cumsum(np.isnan(y))]
    for p, q in zip(idx[:-1], idx[1:]):
        if p // size != q // size and np.isfinite(y[p]) and np.isfinite(y[q]):
            assert nan_before[q] - nan_before[p + 1] == 0


def test_a_spike_of_one_sample_in_a_long_flight_is_drawn():
    """1,440,000 samples (1 h at 400 Hz): the one-sample spikes are among the drawn points."""
    y = np.sin(np.arange(1_440_000) / 4000.0)
    spikes = np.array([7, 400_001, 1_439_999])
    y[spikes] = [30.0, -40.0, 50.0]
    idx, size = minmax_indices(y)
    assert idx.size <= DISPLAY_POINTS and size == 720
    assert set(spikes) <= set(idx.tolist())


def test_max_points_is_checked():
    with pytest.raises(ValueError, match="max_points"):
        minmax_indices(np.zeros(10), 1)
