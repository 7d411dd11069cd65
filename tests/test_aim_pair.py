"""aim_pair: two attitudes along one line of sight in one compiled pass equal two aim()
calls bit for bit (serial and parallel sizes, every sequence, singular rows, degrees)."""

import numpy as np
import pytest

from steadyaim.geometry import _kernels
from steadyaim.geometry.aiming import aim, aim_pair


def _inputs(rng, n):
    att = [rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-np.pi, np.pi, n)]
    Z = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n),
                  rng.uniform(-np.pi, np.pi, n)], axis=1)  # strided columns
    ta, tp = rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n)
    s = rng.choice(n, 5, replace=False)  # level attitude, target at the zenith: singular
    att[0][s] = att[1][s] = att[2][s] = 0.0
    tp[s] = np.pi / 2
    return att, [Z[:, 0], Z[:, 1], Z[:, 2]], ta, tp


def _same(res, ref):
    assert np.array_equal(res[0], ref[0]) and np.array_equal(res[1], ref[1])
    assert np.array_equal(res.singular, ref.singular)


@pytest.mark.parametrize("n", [9, _kernels.PARALLEL_MIN + 3])
@pytest.mark.parametrize("sequence", ["zxy", "paper", "ned-zyx"])
@pytest.mark.parametrize("mount", [(0.0, 0.0, 0.0), (0.01, -0.02, 0.015)])
def test_pair_equals_two_aims(n, sequence, mount):
    a, b, ta, tp = _inputs(np.random.default_rng(n), n)
    one, two = aim_pair(a, b, ta, tp, mount=mount, sequence=sequence)
    _same(one, aim(*a, ta, tp, mount=mount, sequence=sequence))
    _same(two, aim(*b, ta, tp, mount=mount, sequence=sequence))
    if mount == (0.0, 0.0, 0.0):
        assert one.singular.sum() >= 5


def test_pair_degrees_broadcast_and_matrix_mount():
    rng = np.random.default_rng(3)
    a, b, ta, tp = _inputs(rng, 40)
    L3 = aim.__globals__["mount_matrix"]((0.02, 0.01, -0.03))
    deg = [np.degrees(x) for x in a], [np.degrees(x) for x in b]
    one, two = aim_pair(*deg, np.degrees(ta), 10.0, mount=L3, degrees=True)
    _same(one, aim(*deg[0], np.degrees(ta), 10.0, mount=L3, degrees=True))
    _same(two, aim(*deg[1], np.degrees(ta), 10.0, mount=L3, degrees=True))


def test_pair_errors_name_the_argument():
    a, b, ta, tp = _inputs(np.random.default_rng(4), 20)
    b[1] = b[1].copy()
    b[1][7] = np.nan
    with pytest.raises(ValueError, match="^pitch2 must be finite"):
        aim_pair(a, b, ta, tp)
    b[1][7] = 2.0
    with pytest.raises(ValueError, match="^pitch2 must be within"):
        aim_pair(a, b, ta, tp)
    with pytest.raises(ValueError, match="^attitude2 must be"):
        aim_pair(a, b[:2], ta, tp)
    with pytest.raises(ValueError, match="do not broadcast"):
        aim_pair(a, [x[:3] for x in b], ta, tp)
