"""The simulation's first-order IIR filter and controller canonical form against scipy.signal."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import BadCoefficients, lfilter, tf2ss

from steadyaim.sim._iir import lfilter1, tf2ss_strictly_proper
from steadyaim.sim.wind import dryden_low_altitude, dryden_transfer_functions

coef = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(coef, coef, st.floats(-0.999, 0.999), st.floats(0.5, 2.0), st.integers(1, 300),
       st.integers(1, 3), st.integers(0, 2**32 - 1))
def test_lfilter1_is_scipys_lfilter_bit_for_bit(b0, b1, a1, a0, n, k, seed):
    x = np.random.default_rng(seed).standard_normal((n, k)) * 10.0
    for b in ([b0], [b0, b1]):
        ref = lfilter(b, [a0, a1], x, axis=0)
        got = lfilter1(b, [a0, a1], x)
        assert got.shape == x.shape and np.array_equal(got, ref)
    assert np.array_equal(lfilter1([b0], [a0, a1], x[:, 0]), lfilter([b0], [a0, a1], x[:, 0]))


def test_lfilter1_refuses_other_orders():
    with pytest.raises(ValueError, match="first-order"):
        lfilter1([1.0], [1.0, 0.5, 0.1], np.zeros(3))
    with pytest.raises(ValueError, match="first-order"):
        lfilter1([1.0], [0.0, 0.5], np.zeros(3))


@pytest.mark.parametrize("alt", [10.0, 100.0, 300.0])
def test_tf2ss_equals_scipy_on_the_dryden_filters(alt):
    p = dryden_low_altitude(alt, 25.0, 15.4)
    tfs = dryden_transfer_functions(p)
    assert len(tfs) == 3
    for num, den in tfs:
        for got, ref in zip(tf2ss_strictly_proper(num, den), tf2ss(num, den), strict=True):
            np.testing.assert_array_equal(got, ref)


# scipy's normalize takes a coefficient within 1e-14 of zero for a zero (with a
# BadCoefficients warning); ours keeps it: compare away from that corner
ncoef = st.one_of(st.just(0.0), st.floats(0.01, 3.0), st.floats(-3.0, -0.01))


@given(st.lists(ncoef, min_size=1, max_size=3), st.lists(coef, min_size=2, max_size=4))
def test_tf2ss_equals_scipy_on_strictly_proper_filters(num, den):
    if abs(den[0]) < 1e-3 or len(num) >= len(den) or not any(num):
        return
    with warnings.catch_warnings():  # a leading exact zero: scipy strips it and says so
        warnings.simplefilter("ignore", BadCoefficients)
        ref = tf2ss(num, den)
    if np.any(ref[3] != 0):
        return
    for got, r in zip(tf2ss_strictly_proper(num, den), ref, strict=True):
        assert got.shape == r.shape
        np.testing.assert_allclose(got, r, rtol=1e-15, atol=0.0)
    assert math.isfinite(float(np.sum(ref[0])))
