"""Pointing: vehicle state + control value -> joint set-point (pure functions, no state).

1. :func:`wanted_los`: the line of sight in ENU a :class:`~steadyaim.live.inputs.Control`
   asks for at time ``t`` (angles: earth azimuth or relative to the heading; a location by
   exact WGS-84 through pymap3d, the vehicle's position extrapolated with its velocity;
   another system's position, extrapolated with its own; None for neutral and retract);
2. :func:`joint_setpoint`: eqs. 14-19 (:class:`steadyaim.Aimer` with the mount ``L3``) and
   the servo controller's :func:`~steadyaim.control.controller.select_reference`: of the
   joint pairs giving that line of sight, the one nearest the last set-point within the
   pitch limits (the azimuth held where the line of sight is at the turntable's nadir or
   zenith);
3. :func:`device_quaternion`: GIMBAL_DEVICE_SET_ATTITUDE's ``q_ned_from_frd`` (wxyz, earth
   frame) of those joints: ``Lx(el) Lz(az) C_body_from_geo`` (``"turntable"``: the attitude
   a perfectly installed gimbal has at those joints) or ``Lx(el) Lz(az) L3 C_body_from_geo``
   (``"camera"``: the camera's attitude itself).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..control.controller import COEF_QMAX, COEF_QMIN, N_CTRL_COEF, select_reference
from ..geometry.aiming import los_vector
from ..geometry.rotations import Lx, Lz, euler_from_matrix, quat_from_attitude

__all__ = ["Position", "wanted_los", "los_to", "joint_setpoint", "device_quaternion",
           "heading", "joint_limits"]

_NAN = float("nan")


@dataclass(frozen=True)
class Position:
    """A system's position: ``lat``, ``lon`` deg, ``alt`` m MSL, NED velocity m/s (NaN when
    unknown) at local time ``t``."""

    lat: float = _NAN
    lon: float = _NAN
    alt: float = _NAN
    vel_ned: tuple = (_NAN, _NAN, _NAN)
    t: float = -math.inf

    @property
    def known(self) -> bool:
        return math.isfinite(self.lat)


def heading(C_body_from_geo) -> float:
    """Azimuth of the vehicle's nose (rad, clockwise from North)."""
    return float(euler_from_matrix(C_body_from_geo, check=False)[0])


def _moved(p: Position, t: float) -> tuple:
    """(east, north, up) m that ``p`` moved from its time stamp to ``t`` (at most 1 s) with
    its velocity; zeros when the velocity is unknown."""
    vn, ve, vd = p.vel_ned
    if not math.isfinite(vn + ve + vd):
        return 0.0, 0.0, 0.0
    dt = max(0.0, min(t - p.t, 1.0))
    return ve * dt, vn * dt, -vd * dt


@functools.lru_cache(maxsize=16)
def _ecef(lat: float, lon: float, alt: float) -> tuple:
    """pymap3d's ``geodetic2ecef`` of a point, remembered: the target and the vehicle's last
    position stay the same from one attitude sample to the next (a position arrives at
    5-10 Hz, attitude at 50+), and the conversion was a sixth of a set-point's cost."""
    import pymap3d

    return pymap3d.geodetic2ecef(lat, lon, alt)


def los_to(lat, lon, alt, vehicle: Position, t: float, target: Position | None = None):
    """Unit line of sight (ENU) from ``vehicle`` to the point, both extrapolated to ``t``
    (at most 1 s) with their velocities when known (the point's: ``target``'s, another
    system); None when either position is unknown or they meet."""
    import pymap3d

    if not vehicle.known or not math.isfinite(lat):
        return None
    # pymap3d.geodetic2enu's own steps, its two geodetic2ecef remembered (_ecef)
    x1, y1, z1 = _ecef(lat, lon, alt)
    x2, y2, z2 = _ecef(vehicle.lat, vehicle.lon, vehicle.alt)
    e, n, u = pymap3d.uvw2enu(x1 - x2, y1 - y2, z1 - z2, vehicle.lat, vehicle.lon)
    me, mn, mu = _moved(vehicle, t)
    e, n, u = e - me, n - mn, u - mu
    if target is not None:
        te, tn, tu = _moved(target, t)
        e, n, u = e + te, n + tn, u + tu
    r = math.sqrt(e * e + n * n + u * u)
    if r < 1e-3:
        return None
    return np.array([e / r, n / r, u / r])


def wanted_los(control, t: float, C_body_from_geo, vehicle: Position, others: dict):
    """The ENU line of sight ``control`` asks for at ``t`` (None: neutral, retract, or not
    computable yet — the caller holds its last one). ``others``: sysid -> Position."""
    k = control.kind
    if k == "pointing":
        pitch, yaw = control.angles(t)
        az = yaw if control.earth else yaw + heading(C_body_from_geo)
        return los_vector(az, pitch, check=False)
    if k == "location":
        los = los_to(control.lat, control.lon, control.alt, vehicle, t)
        if los is None or not (control.pitch_offset or control.yaw_offset):
            return los
        el = math.atan2(los[2], math.hypot(los[0], los[1])) + control.pitch_offset
        az = math.atan2(los[0], los[1]) + control.yaw_offset
        return los_vector(az, max(-math.pi / 2, min(math.pi / 2, el)), check=False)
    if k == "sysid":
        o = others.get(control.sysid)
        return None if o is None else los_to(o.lat, o.lon, o.alt, vehicle, t, o)
    return None


def joint_limits(pitch_limits) -> np.ndarray:
    """Joint limits in the controller's coefficient layout (azimuth unlimited)."""
    lim = np.zeros((2, N_CTRL_COEF))
    lim[0, COEF_QMIN], lim[0, COEF_QMAX] = -math.inf, math.inf
    lim[1, COEF_QMIN], lim[1, COEF_QMAX] = pitch_limits
    return lim


def joint_setpoint(aimer, limits, C_body_from_geo, los, last_joint) -> tuple[float, float]:
    """(azimuth, pitch) joints for ``los`` (eqs. 14-19), nearest ``last_joint``, in limits."""
    a, e, sing = aimer.step_vector(C_body_from_geo, los)
    az, el = select_reference(limits, a, e, sing, *last_joint)
    return float(az), float(el)


def device_quaternion(az, el, C_body_from_geo, L3=None):
    """``q_ned_from_frd`` (wxyz) of the camera at joints (az, el): with ``L3`` the true
    camera attitude, without it the attitude of a perfectly installed gimbal."""
    C = C_body_from_geo if L3 is None else L3 @ C_body_from_geo
    return tuple(float(x) for x in quat_from_attitude(Lx(el, check=False) @ Lz(az, check=False)
                                                      @ C, check=False))
