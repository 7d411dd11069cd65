"""The vehicle attitude as the manager and the simulated device both hear it (one home).

* :class:`BootClock` maps a sender's boot-time stamps (``time_boot_ms``) onto the local
  clock: the smallest offset of the last :data:`OFFSET_WINDOW` s (the least-delayed
  sample), so it follows a sender's clock that runs slower or faster than ours, restarting
  when the sender reboots.
* :class:`VehicleAttitude` keeps the last sample (optionally through the Kalman filter of
  :class:`steadyaim.estimation.attitude.AttitudeFilter`) at its own time stamp and gives
  the attitude at any later time, propagated with the sample's body rates
  (:func:`steadyaim.geometry.latency.predict_one`, constant-rate ``"zxy"`` steps).
* :func:`read_attitude` turns ATTITUDE_QUATERNION / ATTITUDE into angles and body rates.

Angles are the ``"zxy"`` (yaw, pitch, roll) of ``C_body_from_geo`` in radians; body rates
rad/s about x right, y forward, z up (MAVLink's FRD rates are converted here).
"""

from __future__ import annotations

import copy
import math
from collections import deque

import numpy as np

from ..estimation.attitude import AttitudeFilter, AttitudeFilterParams
from ..geometry.latency import predict_one
from ..geometry.rotations import attitude_from_quat, attitude_matrix, euler_from_matrix

__all__ = ["BootClock", "VehicleAttitude", "read_attitude", "PROPAGATE_MAX", "OFFSET_WINDOW"]

#: Longest propagation of a sample (s); an older sample is used as it is.
PROPAGATE_MAX = 0.2
#: The offset is the least of the samples of this many seconds of the sender's clock. A
#: sender whose clock runs slower than ours by a fraction r is followed to within r times
#: this: a simulator that does not keep real time (ArduCopter SITL on a loaded machine ran
#: 0.2-0.5 % slow for tens of seconds) is followed within 2-5 ms, where the former smallest
#: offset ever seen (drifting up at most 10 us a sample) took that lag for transport delay:
#: every sample looked about 50 ms older than it was and was propagated that much too far
#: (0.46 deg of heading at 12.6 deg/s of yaw; docs/live.md, "In wind").
OFFSET_WINDOW = 1.0


class BootClock:
    """Local time of a sender's boot-time stamps (the least offset of a sliding window; see
    the module docstring)."""

    __slots__ = ("offset", "last_boot", "_window")

    def __init__(self):
        self.offset = math.nan  # local time - boot time of the least-delayed recent sample
        self.last_boot = -math.inf
        self._window: deque = deque()  # (boot_s, offset), offsets increasing: its minimum first

    def local(self, boot_s: float, now: float) -> float:
        """The local time of a sample stamped ``boot_s`` (s since the sender's boot) that
        arrived at ``now``."""
        off = now - boot_s
        w = self._window
        if boot_s + 2.0 < self.last_boot:
            w.clear()  # the sender rebooted
        while w and w[-1][1] >= off:
            w.pop()
        w.append((boot_s, off))
        while w[0][0] < boot_s - OFFSET_WINDOW:
            w.popleft()
        self.offset = w[0][1]
        self.last_boot = boot_s
        return boot_s + self.offset


def read_attitude(msg):
    """``(angles (3,), rates (3,), boot_s, C)`` of an ATTITUDE_QUATERNION or ATTITUDE message
    (``C``: its ``C_body_from_geo``, or None for ATTITUDE).

    Raises ValueError for a non-finite attitude; non-finite rates read as zero.
    """
    C = None
    if msg.get_type() == "ATTITUDE_QUATERNION":
        q = (msg.q1, msg.q2, msg.q3, msg.q4)
        if not all(math.isfinite(x) for x in q) or q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + \
                q[3] * q[3] < 1e-6:
            raise ValueError("non-finite ATTITUDE_QUATERNION")
        C = attitude_from_quat(q, check=False)
        ang = np.array(euler_from_matrix(C, check=False), dtype=float)
    else:
        ang = np.array([msg.yaw, msg.pitch, msg.roll], dtype=float)
        if not all(math.isfinite(x) for x in ang):
            raise ValueError("non-finite ATTITUDE")
    w = (msg.pitchspeed, msg.rollspeed, -msg.yawspeed)  # FRD -> RFU
    w = np.array(w if all(math.isfinite(x) for x in w) else (0.0, 0.0, 0.0))
    return ang, w, msg.time_boot_ms * 1e-3, C


def _filter_params(kind: str, dt: float | None):
    from ..estimation.kalman import cv_params, paper_params

    if kind == "paper":
        return AttitudeFilterParams(kalman=paper_params(3), latency_compensation=False)
    return AttitudeFilterParams(kalman=cv_params(dt, accel_psd=1.0, r=math.radians(0.3) ** 2),
                                latency_compensation=False)


class VehicleAttitude:
    """The vehicle's attitude from its samples (see the module docstring).

    Parameters
    ----------
    filter : {"none", "paper", "cv"}
        ``paper``: the paper's random-walk Kalman filter (Table 1); ``cv``: constant
        velocity per axis, its sample time measured from the first 10 samples (unfiltered
        until then); ``none``: the samples as they come.
    """

    def __init__(self, filter: str = "none"):
        if filter not in ("none", "paper", "cv"):
            raise ValueError(f"filter must be none, paper or cv; got {filter!r}")
        self.kind = filter
        self.clock = BootClock()
        self._filter = None if filter != "paper" else AttitudeFilter(_filter_params("paper", None))
        self._times: list = []
        self.angles: np.ndarray | None = None  # (yaw, pitch, roll) at t_sample (filtered)
        self.raw_angles: np.ndarray | None = None  # the last sample as received
        self.rates = np.zeros(3)
        self.t_sample = -math.inf  # local time of the last sample
        self.t_arrival = -math.inf
        self.boot_s = 0.0  # the last sample's own time stamp
        self._C = None  # C_body_from_geo of self.angles (cached)

    @property
    def known(self) -> bool:
        return self.angles is not None

    @property
    def state(self) -> tuple:
        """A snapshot (copied) of everything that evolves; :meth:`restore` continues from it."""
        f = self._filter
        d = {k: copy.deepcopy(v) for k, v in vars(self).items() if k != "_filter"}
        return d, None if f is None else (f.params, f.state)

    def restore(self, state: tuple) -> None:
        d, f = state
        for k, v in d.items():
            setattr(self, k, copy.deepcopy(v))
        if f is None:
            self._filter = None
        else:
            self._filter = AttitudeFilter(f[0])
            self._filter.restore(f[1])

    def take(self, angles, rates, boot_s: float, now: float, C=None) -> float:
        """Take a sample stamped ``boot_s`` arriving at ``now`` (``C``: its matrix, when the
        caller has it); its local time."""
        ts = self.clock.local(boot_s, now)
        self.raw_angles = np.asarray(angles, dtype=float)
        a = self.raw_angles
        if self.kind == "cv" and self._filter is None:
            self._times.append(ts)
            if len(self._times) >= 10:
                dt = max(float(np.median(np.diff(self._times))), 1e-4)
                self._filter = AttitudeFilter(_filter_params("cv", dt))
        if self._filter is not None:
            a = self._filter.update(a).copy()
            C = None
        self.angles = a
        self._C = C
        self.rates = np.asarray(rates, dtype=float)
        self.t_sample, self.t_arrival, self.boot_s = ts, now, boot_s
        return ts

    def angles_at(self, t: float, *, propagate: bool = True) -> np.ndarray | None:
        """(yaw, pitch, roll) at local time ``t``: the sample propagated with its body rates
        (not past :data:`PROPAGATE_MAX`, never backwards)."""
        a = self.angles
        if a is None:
            return None
        dt = t - self.t_sample
        if not propagate or not (0.0 < dt < PROPAGATE_MAX):
            return a
        w = self.rates
        return np.array(predict_one(float(a[0]), float(a[1]), float(a[2]), float(w[0]),
                                    float(w[1]), float(w[2]), dt))

    def matrix_at(self, t: float, *, propagate: bool = True) -> np.ndarray | None:
        """``C_body_from_geo`` at local time ``t`` (see :meth:`angles_at`)."""
        a = self.angles
        if a is None:
            return None
        dt = t - self.t_sample
        still = not propagate or not (0.0 < dt < PROPAGATE_MAX) or not self.rates.any()
        if still:
            if self._C is None:
                self._C = attitude_matrix(float(a[0]), float(a[1]), float(a[2]), check=False)
            return self._C
        a = self.angles_at(t)
        return attitude_matrix(float(a[0]), float(a[1]), float(a[2]), check=False)
