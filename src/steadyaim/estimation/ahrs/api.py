"""Batch entry points over a whole recording: :func:`run` and :func:`estimate`, any method.

``method="mekf_offline"`` goes to the two-filter smoother
(:func:`steadyaim.estimation.ahrs.offline.smooth`), every other method to one forward
pass of :class:`~steadyaim.estimation.ahrs.filters.AhrsFilter`. Quaternions are
**wxyz**, ``q_geo_from_sensor`` with geo = **ENU** (see
:mod:`steadyaim.estimation.ahrs.filters`).
"""

from __future__ import annotations

import numpy as np

from .filters import AhrsFilter, AhrsResult, check_inputs, check_method, mag_usable
from .offline import smooth

__all__ = ["run", "estimate"]


def run(gyr, acc, mag=None, *, rate_hz: float, method: str = "mekf", params=None,
        keep_cov: bool = False, **overrides) -> AhrsResult:
    """Batch estimate with flags (see :class:`AhrsResult`). ``method="mekf_offline"``
    runs the MEKF forward and backward in time and fuses the two by their covariances
    (a two-filter smoother); it needs the whole recording."""
    check_method(method)
    if method == "mekf_offline":
        return smooth(gyr, acc, mag, rate_hz=rate_hz, params=params, **overrides)
    gyr, acc, mag, notes = check_inputs(gyr, acc, mag, rate_hz=rate_hz)
    use_mag = mag is not None and mag_usable(mag)
    f = AhrsFilter(method, rate_hz=rate_hz, params=params, use_mag=use_mag, **overrides)
    return f._run(gyr, acc, mag if use_mag else None, keep_cov, notes)


def estimate(gyr, acc, mag=None, *, rate_hz: float, method: str = "mekf", params=None,
             **overrides) -> np.ndarray:
    """Orientation of the sensor in ENU, (N, 4) wxyz ``q_geo_from_sensor``.

    ``gyr`` (N, 3) rad/s, ``acc`` (N, 3) m/s², ``mag`` (N, 3) any unit or None (6D:
    the heading is then free, relative to the start). NaN samples are dropouts.
    ``method``: "mekf" (default), "mekf_offline", "madgwick", "mahony"; keyword
    parameters override the method's Params fields.
    """
    return run(gyr, acc, mag, rate_hz=rate_hz, method=method, params=params, **overrides).q
