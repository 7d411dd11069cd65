"""serve's line of sight to a point (:func:`steadyaim.live.pointing.los_to`) against
pymap3d's ``geodetic2enu`` (the oracle), with and without the velocities it extrapolates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from steadyaim.live.pointing import Position, los_to

pymap3d = pytest.importorskip("pymap3d")


def test_los_to_is_pymap3d_geodetic2enu_normalised():
    rng = np.random.default_rng(7)
    for _ in range(300):
        lat0, lon0 = rng.uniform(-80, 80), rng.uniform(-180, 180)
        veh = Position(lat0, lon0, rng.uniform(0, 3000))
        # a target a few m to 50 km away; the same target against several vehicle
        # positions and the same vehicle against several targets (what the cache sees)
        tgt = (lat0 + rng.uniform(-0.4, 0.4), lon0 + rng.uniform(-0.4, 0.4),
               rng.uniform(-100, 3000))
        for v in (veh, Position(veh.lat + 1e-6, veh.lon, veh.alt), veh):
            e, n, u = pymap3d.geodetic2enu(*tgt, v.lat, v.lon, v.alt)
            r = math.sqrt(e * e + n * n + u * u)
            np.testing.assert_allclose(los_to(*tgt, v, 0.0), [e / r, n / r, u / r],
                                       rtol=0, atol=1e-15)
    # velocities: the vehicle 1 s on at 10 m/s north, the target still: the ENU vector
    # from the moved vehicle
    veh = Position(47.0, 8.0, 500.0, (10.0, 0.0, 0.0), 0.0)
    e, n, u = pymap3d.geodetic2enu(47.001, 8.0, 500.0, 47.0, 8.0, 500.0)
    n -= 10.0
    r = math.sqrt(e * e + n * n + u * u)
    np.testing.assert_allclose(los_to(47.001, 8.0, 500.0, veh, 1.0), [e / r, n / r, u / r],
                               rtol=0, atol=1e-15)
    assert los_to(math.nan, 8.0, 500.0, veh, 0.0) is None
    assert los_to(47.0, 8.0, 500.0, Position(), 0.0) is None
