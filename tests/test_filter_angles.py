"""filter_angles' output options (issue 16.6): estimates wrapped in the compiled loop
(``wrap=True``), written in place (``out=``), without the 1σ pass, and the one-pass
time-stamp checks of the per-step models.

Oracles: the step-by-step :class:`KalmanFilter` (its ``step``, the same compiled step
as the batch) followed by numpy's :func:`wrap_angle`; the default output of the same
call; and the documented error messages.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from steadyaim.estimation.kalman import (
    KalmanFilter,
    KalmanState,
    adaptive_params,
    cv_params,
    filter_angles,
    paper_params,
    wrap_angle,
)

Q, R, P0, P0_RATE, ACCEL, DT = 2e-5, 4e-4, 1e-3, 0.5, 3.0, 0.02


def _crossing_data(seed: int, N: int = 300) -> np.ndarray:
    """(N, 2) wrapped angles: column 0 turns through ±π several times, column 1 does not;
    NaN dropouts in both."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    az = 3.0 + 4.0 * np.sin(0.7 * t) + rng.normal(0, 0.02, N)  # crosses +π and -π
    el = -0.3 + 0.1 * np.sin(1.3 * t) + rng.normal(0, 0.02, N)
    z = np.c_[wrap_angle(az), el]
    z[rng.random(N) < 0.05, 0] = np.nan
    z[rng.random(N) < 0.05, 1] = np.nan
    assert np.any(np.abs(np.diff(z[np.isfinite(z[:, 0]), 0])) > np.pi)
    return z


def _stepper(model: str, x0: np.ndarray) -> tuple[KalmanFilter, np.ndarray]:
    """The filter filter_angles builds for ``model`` with the module's parameters, and the
    state index of each angle."""
    k = x0.shape[0]
    if model == "paper":
        return KalmanFilter(paper_params(k, q=Q, r=R), KalmanState(x0, P0 * np.eye(k))), \
            np.arange(k)
    if model == "adaptive":
        return KalmanFilter(adaptive_params(k, q=Q, r=R),
                            KalmanState(x0, P0 * np.eye(k))), np.arange(k)
    xs = np.zeros(2 * k)
    xs[0::2] = x0
    return KalmanFilter(cv_params(DT, accel_psd=ACCEL, r=R, k=k),
                        KalmanState(xs, np.diag(np.tile([P0, P0_RATE], k)))), 2 * np.arange(k)


def _kw(model: str) -> dict:
    if model == "cv":
        return dict(model="cv", dt=DT, accel_psd=ACCEL, r=R, p0=P0, p0_rate=P0_RATE)
    return dict(model=model, q=Q, r=R, p0=P0)


@pytest.mark.parametrize("model", ["paper", "cv", "adaptive"])
@pytest.mark.parametrize("seed", [0, 1])
def test_wrapped_output_is_the_wrapped_stepwise_state_bit_for_bit(model, seed):
    z = _crossing_data(seed)
    x0 = np.array([z[np.isfinite(z[:, j]), j][0] for j in range(2)])
    kf, cols = _stepper(model, x0)
    X = np.array([kf.step(row) for row in z])[:, cols]
    est = filter_angles(z, wrap=True, **_kw(model))
    np.testing.assert_array_equal(est, wrap_angle(X))
    assert np.all(est > -np.pi) and np.all(est <= np.pi)
    # the default (measurement's branch) is the same angle, the continuous state the same
    np.testing.assert_allclose(wrap_angle(filter_angles(z, **_kw(model)) - est), 0, atol=1e-12)
    np.testing.assert_array_equal(filter_angles(z, unwrap=True, **_kw(model)), X)


@pytest.mark.parametrize("model", ["paper", "cv", "adaptive"])
def test_wrapped_input_filters_like_the_unwrapped_one(model):
    """Every model's kernel wraps angle innovations: feeding the angle wrapped or unwrapped
    gives the same filter (to rounding) — what replay's filter stage relies on."""
    z = _crossing_data(2)
    zu = z.copy()
    ok = np.isfinite(z[:, 0])
    zu[ok, 0] = np.unwrap(z[ok, 0])
    assert np.abs(zu[:, 0][ok]).max() > 2 * np.pi  # really a different branch
    a = filter_angles(z, wrap=True, **_kw(model))
    b = filter_angles(zu, **_kw(model))
    # (the adaptive window sums both axes' NIS: rounding of one reaches the other)
    np.testing.assert_allclose(wrap_angle(a - b), 0, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), model=st.sampled_from(["paper", "cv", "adaptive"]),
       wrap=st.booleans(), unwrap=st.booleans(), degrees=st.booleans())
def test_in_place_and_without_std_equal_the_default_call(seed, model, wrap, unwrap, degrees):
    if wrap and unwrap:
        return
    z = _crossing_data(seed % 1000, N=60)
    if degrees:
        z = np.degrees(z)
    kw = dict(_kw(model), wrap=wrap, unwrap=unwrap, degrees=degrees)
    if degrees:  # the noise parameters are in degrees too
        kw.update({k: v * (180 / math.pi) ** 2 for k, v in kw.items()
                   if k in ("q", "r", "p0", "p0_rate", "accel_psd")})
    ref, std = filter_angles(z, return_std=True, **kw)
    assert np.all(np.isfinite(std))
    np.testing.assert_array_equal(filter_angles(z, **kw), ref)
    buf = np.full_like(z, 7.0)
    got = filter_angles(z, out=buf, **kw)
    assert got is buf
    np.testing.assert_array_equal(buf, ref)
    zz = z.copy()
    filter_angles(zz, out=zz, **kw)  # in place: each row is read before it is written
    np.testing.assert_array_equal(zz, ref)
    one = z[:, 0].copy()
    col = np.empty(60)
    np.testing.assert_array_equal(filter_angles(one, out=col, **kw), filter_angles(one, **kw))


def test_smoothed_output_wraps_too():
    z = _crossing_data(3)
    kw = _kw("cv")
    sm = filter_angles(z, smooth=True, unwrap=True, **kw)
    np.testing.assert_array_equal(filter_angles(z, smooth=True, wrap=True, **kw), wrap_angle(sm))


@pytest.mark.parametrize(
    "kw,msg",
    [
        (dict(wrap=True, unwrap=True), "^unwrap and wrap exclude each other"),
        (dict(out=np.empty((5, 3))), r"^out must have shape \(5, 2\)"),
        (dict(out=np.empty((5, 2), dtype=np.float32)), "^out must be a writeable C-contig"),
        (dict(out=np.empty((2, 5)).T), "^out must be a writeable C-contiguous"),
        (dict(out=[[0.0, 0.0]] * 5), "^out must be a writeable C-contiguous"),
    ],
)
def test_bad_output_options_raise_naming_them(kw, msg):
    with pytest.raises(ValueError, match=msg):
        filter_angles(np.zeros((5, 2)), **kw)


@pytest.mark.parametrize("model", ["paper", "adaptive", "cv"])
@pytest.mark.parametrize(
    "t,msg",
    [
        ([0.0, 0.2, 0.1, 0.3], r"^t must not decrease \(row 2: 0.1 after 0.2\)"),
        ([0.0, 0.1, np.nan, 0.3], "^t must be finite"),
        ([0.0, 0.2, 0.1, np.inf], "^t must be finite"),  # finiteness is named first
        ([np.nan, 0.1], "^t must be finite"),  # ... also before the shape
        ([-1e308, 1e308, 1e308, 1e308], "^t spans more than a float can hold"),
        ([0.0, 0.1], r"^t must have shape \(4,\)"),
    ],
)
def test_every_model_checks_time_stamps_with_the_same_messages(model, t, msg):
    kw = dict(model=model)
    with pytest.raises(ValueError, match=msg):
        filter_angles(np.zeros((4, 2)), t=np.array(t), **kw)
