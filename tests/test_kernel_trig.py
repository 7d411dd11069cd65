"""The aiming kernels' own sin/cos and atan2 (steadyaim.geometry._kernels) against libm
(numpy's sin, cos, arctan2) within 2 ulp, signed zeros and NaN included; rows beyond
TRIG_MAX take libm's sin/cos; the vectorized batch equals the one-sample kernel bit for bit."""

import math

import numpy as np
import pytest
from numba import njit

from steadyaim.geometry import _kernels as k
from steadyaim.geometry import _scalar
from steadyaim.geometry.aiming import aim
from steadyaim.geometry.rotations import mount_matrix


@njit
def _sincos_all(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = k.sincos(x[i], False)


@njit
def _atan2_all(y, x, out):
    for i in range(y.shape[0]):
        out[i] = k.atan2(y[i], x[i])


def _ulps(got, ref):
    return np.abs(got - ref) / np.spacing(np.maximum(np.abs(ref), np.finfo(float).tiny))


def test_sincos_within_2_ulp_of_libm():
    rng = np.random.default_rng(0)
    mag = 10.0 ** rng.uniform(-12, np.log10(k.TRIG_MAX), 200_000)
    x = np.concatenate([mag * rng.choice([-1, 1], mag.size),
                        np.arange(-64, 65) * (np.pi / 4), [0.0, -0.0, k.TRIG_MAX, -k.TRIG_MAX]])
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_all(x, s, c)
    # 2 ulp of the result, or of 1 near a zero (the reduction's absolute error)
    assert np.all(np.abs(s - np.sin(x)) <= 2 * np.maximum(np.spacing(np.abs(np.sin(x))),
                                                           np.spacing(1.0) / 2))
    assert np.all(np.abs(c - np.cos(x)) <= 2 * np.maximum(np.spacing(np.abs(np.cos(x))),
                                                           np.spacing(1.0) / 2))
    assert math.copysign(1.0, s[-3]) < 0  # sin(-0) = -0


def test_atan2_within_2_ulp_of_libm_with_signed_zeros_and_nan():
    rng = np.random.default_rng(1)
    ang = rng.uniform(-np.pi, np.pi, 200_000)
    r = 10.0 ** rng.uniform(-10, 10, ang.size)
    y, x = r * np.sin(ang), r * np.cos(ang) * rng.uniform(0.1, 10.0, ang.size)
    out = np.empty_like(y)
    _atan2_all(y, x, out)
    assert _ulps(out, np.arctan2(y, x)).max() <= 2
    edge = [0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 2.0, 0.5]
    Y, X = (a.ravel() for a in np.meshgrid(edge, edge))
    out = np.empty_like(Y)
    _atan2_all(Y, X, out)
    ref = np.arctan2(Y, X)
    assert _ulps(out, ref).max() <= 2
    assert np.array_equal(np.signbit(out), np.signbit(ref))  # ±0 and ±π as libm
    _atan2_all(np.array([np.nan, 1.0, np.nan]), np.array([1.0, np.nan, np.nan]), out[:3])
    assert np.isnan(out[:3]).all()


@pytest.mark.parametrize("sequence", ["zxy", "paper"])
@pytest.mark.parametrize("n", [50, k.PARALLEL_MIN + 7])
def test_batch_equals_the_one_sample_kernel_bit_for_bit(sequence, n):
    # the vectorized loop (polynomial trig), its libm pass for the rows beyond TRIG_MAX,
    # and aim_one per sample (the stepper's and Aimer's kernel) give the same bits
    rng = np.random.default_rng(n)
    y, r, ta = (rng.uniform(-np.pi, np.pi, n) for _ in range(3))
    p, tp = rng.uniform(-1.5, 1.5, n), rng.uniform(-1.5, 1.5, n)
    big = rng.choice(n, 5, replace=False)
    y[big[:3]] = 3e6 * rng.uniform(-1, 1, 3)
    r[big[3:]] = -2e5
    L3 = mount_matrix((0.01, -0.02, 0.015))
    code = 0 if sequence == "zxy" else 1
    res = aim(y, p, r, ta, tp, mount=L3, sequence=sequence)
    one = np.array([k.aim_one(*v, L3, code) for v in zip(y, p, r, ta, tp)])
    assert np.array_equal(res[0], one[:, 0]) and np.array_equal(res[1], one[:, 1])
    # and the rows beyond TRIG_MAX are libm's chain (the plain-Python twin), to rounding
    for i in big:
        ref = _scalar.aim_one(y[i], p[i], r[i], ta[i], tp[i], L3.tolist(), code)
        assert np.allclose((res[0][i], res[1][i]), ref[:2], rtol=0, atol=1e-12)
