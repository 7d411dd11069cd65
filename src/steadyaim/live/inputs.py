"""Inputs: each pointing message or command of the protocol -> one immutable :class:`Control`.

What a ground station asks for, decoded in one place for every path (COMMAND_LONG,
COMMAND_INT, GIMBAL_MANAGER_SET_PITCHYAW, GIMBAL_MANAGER_SET_ATTITUDE and the older
mount commands), so that the same request means the same thing whichever way it came:

* :func:`yaw_frame` reads the yaw frame of GIMBAL_MANAGER_FLAGS / GIMBAL_DEVICE_FLAGS
  (YAW_IN_EARTH_FRAME, YAW_IN_VEHICLE_FRAME, else the legacy YAW_LOCK; both frame flags at
  once is no frame at all);
* :func:`pointing` turns flags, angles and rates into a :class:`Control` (NaN = unset);
* :func:`roi_location`, :func:`mount_control` decode the location commands.

A request that cannot be honoured raises :class:`Refused` with the MAV_RESULT and a
reason. Angles in radians, rates in rad/s, positions in degrees and metres MSL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..geometry.rotations import attitude_from_quat
from ..io.mavlink.codec import mavlink2 as M

__all__ = ["Axis", "Control", "Refused", "RATE_TIMEOUT", "yaw_frame", "pointing",
           "pointing_from_quat", "roi_location", "mount_control", "NEUTRAL", "MOUNT_MODE"]

_NAN = float("nan")
_D2R = math.pi / 180.0

#: A rate that is not refreshed for this long stops (s; PX4's set-point timeout).
RATE_TIMEOUT = 2.0

F_RETRACT = M.GIMBAL_MANAGER_FLAGS_RETRACT
F_NEUTRAL = M.GIMBAL_MANAGER_FLAGS_NEUTRAL
F_YAW_LOCK = M.GIMBAL_MANAGER_FLAGS_YAW_LOCK
F_YAW_IN_VEHICLE = M.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME
F_YAW_IN_EARTH = M.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME

#: MAV_MOUNT_MODE of each control kind (MOUNT_STATUS, DO_MOUNT_CONFIGURE)
MOUNT_MODE = {"retract": M.MAV_MOUNT_MODE_RETRACT, "neutral": M.MAV_MOUNT_MODE_NEUTRAL,
              "pointing": M.MAV_MOUNT_MODE_MAVLINK_TARGETING,
              "location": M.MAV_MOUNT_MODE_GPS_POINT, "sysid": M.MAV_MOUNT_MODE_SYSID_TARGET}


class Refused(Exception):
    """A request that cannot be honoured: ``result`` (MAV_RESULT) and the reason."""

    def __init__(self, result: int, reason: str, *, need_home: bool = False):
        super().__init__(reason)
        self.result = result
        self.reason = reason
        self.need_home = need_home


def yaw_frame(flags: int) -> str | None:
    """``"earth"`` or ``"vehicle"``: the yaw frame the flags ask for; None for both frame
    flags at once (contradictory). YAW_IN_EARTH_FRAME / YAW_IN_VEHICLE_FRAME decide; without
    either, the legacy YAW_LOCK means earth and its absence the vehicle frame."""
    earth, vehicle = bool(flags & F_YAW_IN_EARTH), bool(flags & F_YAW_IN_VEHICLE)
    if earth and vehicle:
        return None
    if earth:
        return "earth"
    if vehicle:
        return "vehicle"
    return "earth" if flags & F_YAW_LOCK else "vehicle"


@dataclass(frozen=True)
class Axis:
    """One axis of a pointing request, as a function of time since it was made.

    ``target`` finite: that angle, reached at ``|rate|`` from ``start`` when a rate is
    given (at once otherwise); ``target`` NaN: ``start`` turning at ``rate`` for at most
    :data:`RATE_TIMEOUT` s. ``wrap``: an angle on the circle (yaw).
    """

    start: float = 0.0
    target: float = _NAN
    rate: float = 0.0
    wrap: bool = False

    def at(self, dt: float) -> float:
        dt = max(dt, 0.0)
        if math.isfinite(self.target):
            if not self.rate:
                return self.target
            d = self.target - self.start
            if self.wrap:
                d = math.remainder(d, 2 * math.pi)
            step = abs(self.rate) * dt
            return self.target if abs(d) <= step else self.start + math.copysign(step, d)
        return self.start + self.rate * min(dt, RATE_TIMEOUT)


@dataclass(frozen=True)
class Control:
    """What the gimbal is asked to do (immutable; a new request is a new value).

    ``kind``: ``"neutral"``, ``"retract"``, ``"pointing"`` (pitch from the horizon, yaw in
    the ``earth`` or vehicle frame, each an :class:`Axis` of time since ``t0``),
    ``"location"`` (``lat``, ``lon`` deg, ``alt`` m MSL) or ``"sysid"`` (another system's
    GLOBAL_POSITION_INT). ``source``: who asked, ``(sysid, compid)``. ``pitch_offset``,
    ``yaw_offset``: added to a location's elevation and azimuth (rad).
    """

    kind: str = "neutral"
    pitch: Axis = field(default_factory=Axis)
    yaw: Axis = field(default_factory=lambda: Axis(wrap=True))
    earth: bool = False
    lat: float = _NAN
    lon: float = _NAN
    alt: float = _NAN
    sysid: int = 0
    t0: float = 0.0
    source: tuple = (0, 0)
    pitch_offset: float = 0.0  # added to a location's line of sight (ROI_WPNEXT_OFFSET), rad
    yaw_offset: float = 0.0

    def angles(self, t: float) -> tuple[float, float]:
        """(pitch, yaw) of a pointing control at time ``t`` (pitch within ±90°)."""
        p = max(-math.pi / 2, min(math.pi / 2, self.pitch.at(t - self.t0)))
        return p, math.remainder(self.yaw.at(t - self.t0), 2 * math.pi)

    @property
    def mount_mode(self) -> int:
        return MOUNT_MODE[self.kind]

    @property
    def manager_flags(self) -> int:
        """GIMBAL_MANAGER_FLAGS this control applies (two axes: pitch from the horizon)."""
        if self.kind == "retract":
            return F_RETRACT
        if self.kind == "neutral":
            return F_NEUTRAL | F_YAW_IN_VEHICLE
        f = M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK
        if self.kind in ("location", "sysid") or self.earth:
            return f | F_YAW_LOCK | F_YAW_IN_EARTH
        return f | F_YAW_IN_VEHICLE


NEUTRAL = Control("neutral")


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def pointing(flags, pitch, yaw, pitch_rate, yaw_rate, *, current, now: float,
             source=(0, 0)) -> Control:
    """The control of a pitch/yaw request (rad, rad/s; NaN = unset).

    ``current(earth: bool) -> (pitch, yaw)``: where the gimbal points now in that yaw frame
    (an axis with neither angle nor rate stays there; a rate turns from there).
    RETRACT and NEUTRAL take precedence over the angles (GIMBAL_DEVICE_FLAGS).
    """
    flags = int(flags) if _finite(flags) else 0
    if flags & F_RETRACT:
        return Control("retract", t0=now, source=source)
    if flags & F_NEUTRAL:
        return Control("neutral", t0=now, source=source)
    frame = yaw_frame(flags)
    if frame is None:
        raise Refused(M.MAV_RESULT_DENIED, "both YAW_IN_VEHICLE_FRAME and YAW_IN_EARTH_FRAME")
    vals = (pitch, yaw, pitch_rate, yaw_rate)
    if not any(_finite(v) for v in vals):
        raise Refused(M.MAV_RESULT_FAILED, "pitch/yaw needs angles or rates")
    earth = frame == "earth"
    p0, y0 = current(earth)

    def axis(start, angle, rate, wrap):
        if _finite(angle):
            if not wrap:
                angle = max(-math.pi / 2, min(math.pi / 2, angle))
            return Axis(start, angle, rate if _finite(rate) else 0.0, wrap)
        return Axis(start, _NAN, rate if _finite(rate) else 0.0, wrap)

    return Control("pointing", axis(p0, pitch, pitch_rate, False),
                   axis(y0, yaw, yaw_rate, True), earth, t0=now, source=source)


def pointing_from_quat(flags, q, wy, wz, *, current, now, source=(0, 0)) -> Control:
    """GIMBAL_MANAGER_SET_ATTITUDE: the camera's forward axis of ``q`` (wxyz; yaw in the
    frame the flags give; roll is not an axis here) and the pitch/yaw rates (rad/s)."""
    pitch = yaw = _NAN
    if all(_finite(x) for x in q) and sum(x * x for x in q) > 1e-6:
        fwd = attitude_from_quat(q, check=False)[1]  # camera forward axis in ENU
        pitch = math.atan2(fwd[2], math.hypot(fwd[0], fwd[1]))
        yaw = math.atan2(fwd[0], fwd[1])
    return pointing(flags, pitch, yaw, wy, wz, current=current, now=now, source=source)


def roi_location(lat, lon, alt, frame, *, home, now, source=(0, 0)) -> Control:
    """A location control. ``frame``: MAV_FRAME of ``alt`` (GLOBAL*: MSL;
    GLOBAL_RELATIVE_ALT*: above ``home`` = (lat, lon, alt MSL) or None)."""
    if not (_finite(lat) and _finite(lon) and _finite(alt) and abs(lat) <= 90
            and abs(lon) <= 180):
        raise Refused(M.MAV_RESULT_FAILED, "ROI location out of range")
    if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
        alt_msl = alt
    elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        if home is None:
            raise Refused(M.MAV_RESULT_FAILED, "ROI relative to home, but no home yet",
                          need_home=True)
        alt_msl = home[2] + alt
    else:
        raise Refused(M.MAV_RESULT_FAILED, f"ROI frame {frame} not supported (MSL or rel. home)")
    return Control("location", lat=float(lat), lon=float(lon), alt=float(alt_msl), t0=now,
                   source=source)


def mount_control(p, *, home, now, source=(0, 0)) -> Control:
    """MAV_CMD_DO_MOUNT_CONTROL (205) by its mode in param7 (MAV_MOUNT_MODE), as ArduPilot
    and PX4 read it: RETRACT, NEUTRAL; MAVLINK_TARGETING: pitch param1 (from the horizon),
    yaw param3 (degrees, relative to the vehicle), roll param2 ignored (two axes);
    GPS_POINT: latitude param5 and longitude param6 (degrees * 1e7), altitude param4 (m
    above home); HOME_LOCATION: home. RC targeting and the others: UNSUPPORTED."""
    mode = int(round(p[6])) if _finite(p[6]) else -1
    if mode == M.MAV_MOUNT_MODE_RETRACT:
        return Control("retract", t0=now, source=source)
    if mode == M.MAV_MOUNT_MODE_NEUTRAL:
        return Control("neutral", t0=now, source=source)
    if mode == M.MAV_MOUNT_MODE_MAVLINK_TARGETING:
        if not (_finite(p[0]) and _finite(p[2])):
            raise Refused(M.MAV_RESULT_FAILED, "MOUNT_CONTROL needs pitch and yaw")
        return pointing(0, p[0] * _D2R, p[2] * _D2R, _NAN, _NAN, current=lambda e: (0.0, 0.0),
                        now=now, source=source)
    if mode == M.MAV_MOUNT_MODE_GPS_POINT:
        return roi_location(p[4] * 1e-7, p[5] * 1e-7, p[3], M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                            home=home, now=now, source=source)
    if mode == M.MAV_MOUNT_MODE_HOME_LOCATION:
        if home is None:
            raise Refused(M.MAV_RESULT_FAILED, "no home yet", need_home=True)
        return roi_location(home[0], home[1], home[2], M.MAV_FRAME_GLOBAL, home=home, now=now,
                            source=source)
    raise Refused(M.MAV_RESULT_UNSUPPORTED, f"mount mode {p[6]:g} not supported")
