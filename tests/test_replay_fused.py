"""replay_angles (the filter on the attitude, both attitudes aimed in one aim_pair pass)
gives what its pieces give one by one: aim() of the raw attitude, filter_attitude() of the
stacked attitude, aim() of that — on random data with NaN attitudes, invalid lines of
sight and singular rows, serial and parallel sizes."""

import numpy as np
import pytest

from steadyaim.analysis.replay import replay_angles
from steadyaim.estimation.attitude import filter_attitude
from steadyaim.geometry._kernels import PARALLEL_MIN
from steadyaim.geometry.aiming import aim


def _reference(y, p, r, ta, tp, *, mount, filter, sequence, **kw):
    valid = np.isfinite(ta) & np.isfinite(tp)
    n = y.shape[0]
    out = [np.full(n, np.nan) for _ in range(4)] + [np.zeros(n, dtype=bool)]
    raw = aim(y[valid], p[valid], r[valid], ta[valid], tp[valid], mount=mount,
              sequence=sequence)
    out[0][valid], out[1][valid], out[4][valid] = raw[0], raw[1], raw.singular
    att = filter_attitude(np.stack([y, p, r], axis=1), model=filter, sequence=sequence, **kw)
    fil = aim(att[valid, 0], att[valid, 1], att[valid, 2], ta[valid], tp[valid], mount=mount,
              sequence=sequence)
    out[2][valid], out[3][valid] = fil[0], fil[1]
    return out


@pytest.mark.parametrize("filter, kw", [("paper", {}), ("cv", {"dt": 0.01}), ("cv", {"t": 1}),
                                        ("adaptive", {})])
@pytest.mark.parametrize("sequence", ["zxy", "paper"])
@pytest.mark.parametrize("mount", [(0.0, 0.0, 0.0), (0.01, -0.02, 0.015)])
def test_replay_angles_equal_their_pieces(filter, kw, sequence, mount):
    rng = np.random.default_rng(len(filter) + len(sequence))
    n = PARALLEL_MIN + 500  # the parallel kernels
    y = np.angle(np.exp(1j * np.cumsum(rng.normal(0.0, 0.05, n))))
    p = np.clip(np.cumsum(rng.normal(0.0, 0.01, n)), -1.2, 1.2)
    r = rng.uniform(-np.pi, np.pi, n)
    ta, tp = rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n)
    bad = rng.choice(n, n // 10, replace=False)
    ta[bad[::2]] = np.nan  # invalid lines of sight
    tp[bad[1::2]] = np.nan
    y[bad[::5]] = p[bad[1::5]] = np.nan  # attitude dropouts (on invalid rows)
    s = np.setdiff1d(np.arange(n), bad)[:7]  # level, target at the zenith: singular
    y[s] = p[s] = r[s] = 0.0
    ta[s], tp[s] = 0.4, np.pi / 2
    if "t" in kw:
        kw = {"t": np.cumsum(rng.uniform(0.005, 0.02, n))}
    got = replay_angles(y, p, r, ta, tp, mount=mount, filter=filter, sequence=sequence, **kw)
    ref = _reference(y, p, r, ta, tp, mount=mount, filter=filter, sequence=sequence, **kw)
    for g, e in zip(got, ref):
        np.testing.assert_allclose(g, e, rtol=0, atol=1e-12)
        assert np.array_equal(np.isnan(g), np.isnan(e))
    if mount == (0.0, 0.0, 0.0):
        assert got[4][s].all()
