"""The gimbal manager (MAVLink Gimbal Protocol v2) as an I/O-free state machine.

:class:`GimbalManager` takes parsed pymavlink messages through :meth:`~GimbalManager.handle`
and the passage of time through :meth:`~GimbalManager.update`; both return the messages
it wants sent (pymavlink message objects, unpacked — the service packs them with the
manager's component ids and signing key and routes them). It never touches a socket
or the clock, so tests drive it message by message, like PX4's attitude controller.

Pointing chain (every output tick, and at once when a fresh vehicle attitude arrives
after the output period has elapsed):

1. the vehicle attitude ``C_body_from_geo`` from ATTITUDE_QUATERNION (ATTITUDE as
   fallback), optionally Kalman-filtered, propagated with the body rates from the
   sample's own timestamp (mapped onto the local clock) to the output time;
2. the wanted line of sight in ENU: angles (earth-locked azimuth, or relative to the
   heading in follow), rates integrated, a location (exact WGS-84 via pymap3d, ROI
   altitude frames honoured), another system's GLOBAL_POSITION_INT, or neutral;
3. eqs. 14-19 (:class:`steadyaim.Aimer` with the mount ``L3``): turntable azimuth and
   pitch, the azimuth held where the line of sight is at the turntable's nadir or
   zenith (no NaN, no flip), pitch clipped into the device's limits;
4. GIMBAL_DEVICE_SET_ATTITUDE (earth frame, ``q_ned_from_frd`` wxyz): by default the
   attitude a perfectly installed gimbal has at those joint angles,
   ``Lx(el) Lz(az) C_body_from_geo``, so a turntable that assumes a perfect installation
   reaches exactly the joints that compensate ``L3``; with ``setpoint="camera"`` the
   camera's attitude ``Lx(el) Lz(az) L3 C_body_from_geo`` (for IMU-stabilised devices).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..control.controller import COEF_QMAX as _CQMAX
from ..control.controller import COEF_QMIN as _CQMIN
from ..control.controller import N_CTRL_COEF, select_reference
from ..geometry.aiming import Aimer, los_vector
from ..geometry.rotations import Lx, Lz, attitude_from_quat, euler_from_matrix, quat_from_attitude
from ..io.mavlink.codec import mavlink2 as M

__all__ = ["ManagerConfig", "GimbalManager", "FLAG_NO_ATTITUDE", "Target"]

#: steadyaim's own GIMBAL_MANAGER_STATUS flag bit: no vehicle attitude for ``attitude_timeout``.
FLAG_NO_ATTITUDE = 1 << 16

_NAN = float("nan")
_D2R = math.pi / 180.0

# MAV_CMD ids
CMD_REQUEST_MESSAGE = 512
CMD_PITCHYAW = 1000
CMD_CONFIGURE = 1001
CMD_ROI_LOCATION = 195
CMD_ROI_NONE = 197
CMD_ROI_SYSID = 198
CMD_SET_MESSAGE_INTERVAL = 511

MSG_GIMBAL_MANAGER_INFORMATION = 280
MSG_GIMBAL_MANAGER_STATUS = 281
MSG_GIMBAL_DEVICE_INFORMATION = 283
MSG_HOME_POSITION = 242

ACCEPTED = M.MAV_RESULT_ACCEPTED
DENIED = M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FAILED = M.MAV_RESULT_FAILED

F_RETRACT = M.GIMBAL_MANAGER_FLAGS_RETRACT
F_NEUTRAL = M.GIMBAL_MANAGER_FLAGS_NEUTRAL
F_ROLL_LOCK = M.GIMBAL_MANAGER_FLAGS_ROLL_LOCK
F_PITCH_LOCK = M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK
F_YAW_LOCK = M.GIMBAL_MANAGER_FLAGS_YAW_LOCK
F_YAW_IN_VEHICLE = M.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME
F_YAW_IN_EARTH = M.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME

_MANAGER_CAPS = (
    M.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_RETRACT
    | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_FOLLOW
    | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
    | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
    | M.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_INFINITE_YAW
    | M.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME
    | M.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL
)


@dataclass(frozen=True)
class ManagerConfig:
    """Settings of :class:`GimbalManager` (SI units, radians).

    Attributes
    ----------
    sysid, compid : int
        The manager's MAVLink ids (the vehicle's system id; MAV_COMP_ID_ONBOARD_COMPUTER).
    device_compid : int
        Component id of the gimbal device (MAV_COMP_ID_GIMBAL by default).
    rate : float
        GIMBAL_DEVICE_SET_ATTITUDE rate, Hz (1..1000).
    mount : tuple or ndarray
        ``C_turntable_from_body`` angles (yaw, pitch, roll, rad, ``mount_sequence``) or a matrix.
    filter : {"none", "paper", "cv"}
        Kalman filter on the vehicle's yaw/pitch/roll samples.
    attitude_timeout : float
        No vehicle attitude for this long: link loss (s).
    on_attitude_loss : {"hold", "neutral"}
    pitch_min, pitch_max : float
        Turntable pitch limits used until the device reports its own, rad.
    autopilot_state_rate : float
        AUTOPILOT_STATE_FOR_GIMBAL_DEVICE rate, Hz.
    setpoint : {"turntable", "camera"}
        What GIMBAL_DEVICE_SET_ATTITUDE carries. ``"turntable"`` (default): the joint
        angles computed with ``L3``, as the attitude a *perfectly installed* gimbal would
        have at those angles — a device that turns an earth-frame attitude into joint
        angles assuming a perfect installation (an encoder turntable) then reaches exactly
        those joints, and the installation error is compensated. ``"camera"``: the
        camera's wanted attitude itself, for a device that stabilises the camera with its
        own IMU (the installation does not matter to it).
    """

    sysid: int = 1
    compid: int = 191
    device_compid: int = 154
    rate: float = 50.0
    mount: tuple | np.ndarray = (0.0, 0.0, 0.0)
    mount_sequence: str = "zxy"
    setpoint: str = "turntable"
    filter: str = "none"
    attitude_timeout: float = 0.5
    on_attitude_loss: str = "hold"
    pitch_min: float = -math.pi / 2
    pitch_max: float = math.pi / 2
    autopilot_state_rate: float = 20.0

    def __post_init__(self):
        if not (1.0 <= self.rate <= 1000.0):
            raise ValueError(f"rate must be within 1..1000 Hz; got {self.rate}")
        if self.filter not in ("none", "paper", "cv"):
            raise ValueError(f"filter must be none, paper or cv; got {self.filter!r}")
        if self.setpoint not in ("turntable", "camera"):
            raise ValueError(f"setpoint must be turntable or camera; got {self.setpoint!r}")
        if self.on_attitude_loss not in ("hold", "neutral"):
            raise ValueError(f"on_attitude_loss must be hold or neutral; got "
                             f"{self.on_attitude_loss!r}")
        for n in ("sysid", "compid", "device_compid"):
            v = getattr(self, n)
            if not 1 <= v <= 255:
                raise ValueError(f"{n} must be within 1..255; got {v}")


@dataclass
class Target:
    """What the gimbal is asked to do.

    ``kind``: "neutral", "angles", "rates", "location", "sysid". Angles/rates in rad and
    rad/s; ``yaw_lock``: yaw is an earth azimuth (else relative to the heading).
    """

    kind: str = "neutral"
    pitch: float = 0.0
    yaw: float = 0.0
    pitch_rate: float = 0.0
    yaw_rate: float = 0.0
    yaw_lock: bool = False
    lat: float = _NAN  # deg
    lon: float = _NAN  # deg
    alt: float = _NAN  # m MSL
    sysid: int = 0
    retract: bool = False


@dataclass
class _Vehicle:
    C: np.ndarray | None = None  # C_body_from_geo of the last sample
    rates: tuple = (0.0, 0.0, 0.0)  # body rates RFU, rad/s
    t_sample: float = -1.0  # local time of the sample (from its own time stamp)
    t_arrival: float = -1.0
    boot_offset: float = _NAN  # local time - vehicle boot time (minimum seen)
    last_boot_ms: int = -1
    source: str = ""
    last_quat_arrival: float = -1e9
    lat: float = _NAN
    lon: float = _NAN
    alt: float = _NAN  # MSL
    vel_ned: tuple = (0.0, 0.0, 0.0)
    t_pos: float = -1.0
    home: tuple | None = None  # lat, lon, alt MSL
    delay: float = _NAN  # measured attitude delay (age at use), s
    delays: list = field(default_factory=list)


class GimbalManager:
    """Gimbal Protocol v2 manager (see the module docstring); no I/O.

    Parameters
    ----------
    config : ManagerConfig
    """

    def __init__(self, config: ManagerConfig | None = None):
        self.cfg = config or ManagerConfig()
        self.aimer = Aimer(self.cfg.mount, sequence=self.cfg.mount_sequence)
        self.L3 = self.aimer.C_turntable_from_body
        self.vehicle = _Vehicle()
        self.target = Target()
        self.primary = (0, 0)
        self.secondary = (0, 0)
        self.device_info = None  # last GIMBAL_DEVICE_INFORMATION
        self.device_status = None  # last GIMBAL_DEVICE_ATTITUDE_STATUS
        self.device_status_time = -1.0
        self.pitch_limits = (self.cfg.pitch_min, self.cfg.pitch_max)
        self.others: dict[int, tuple] = {}  # sysid -> (lat, lon, alt MSL, t)
        self.attitude_lost = True
        self._ever_attitude = False
        self._period = 1.0 / self.cfg.rate
        self._next_out = 0.0
        self._next_hb = 0.0
        self._next_status = 0.0
        self._next_aps = 0.0
        self._last_tick: float | None = None
        self._t0: float | None = None
        self._home_requested = -1e9
        self._info_requested = -1e9
        self._intervals_asked = 0
        self._intervals_time = -1e9
        self.last_q = (1.0, 0.0, 0.0, 0.0)
        self.last_flags = 0
        self.last_los = None  # wanted LOS in ENU
        self.last_joint = (0.0, 0.0)
        self.setpoints_sent = 0
        self.denied = 0
        self.errors = 0
        self.statustexts: list[str] = []
        self._filter = _AttitudeFilter(self.cfg.filter)
        self._limits = np.zeros((2, N_CTRL_COEF))  # joint limits in the controller's layout
        self._limits[0, _CQMIN], self._limits[0, _CQMAX] = -math.inf, math.inf
        self.last_output_trigger: float | None = None  # arrival time of a triggering sample

    # ------------------------------------------------------------------ helpers
    def _boot_ms(self, now: float) -> int:
        if self._t0 is None:
            self._t0 = now
        return int((now - self._t0) * 1000) & 0xFFFFFFFF

    def _ack(self, msg, result, out, command=None):
        hdr = msg._header
        out.append(M.MAVLink_command_ack_message(
            command if command is not None else msg.command, result, 0, 0,
            hdr.srcSystem, hdr.srcComponent))

    def _text(self, text: str, out, severity=M.MAV_SEVERITY_WARNING):
        self.statustexts.append(text)
        del self.statustexts[:-20]
        out.append(M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    @property
    def flags(self) -> int:
        t = self.target
        f = F_ROLL_LOCK | F_PITCH_LOCK
        if t.retract:
            f |= F_RETRACT
        elif t.kind == "neutral" or (self.attitude_lost and self.cfg.on_attitude_loss ==
                                     "neutral" and self._ever_attitude):
            f |= F_NEUTRAL
        if t.kind in ("location", "sysid") or t.yaw_lock:
            f |= F_YAW_LOCK
        return f

    def _is_allowed(self, msg) -> bool:
        """Only the primary controller may move the gimbal (anyone while nobody is); a
        message from anyone else is counted in ``denied``."""
        if self.primary == (0, 0):
            return True
        hdr = msg._header
        if (hdr.srcSystem, hdr.srcComponent) == self.primary:
            return True
        self.denied += 1
        return False

    def _device_id_ok(self, v) -> bool:
        try:
            i = int(v)
        except (TypeError, ValueError):
            return True  # NaN: "all gimbals"
        return i in (0, self.cfg.device_compid) or 1 <= i <= 6

    # ------------------------------------------------------------------ messages
    def handle(self, msg, now: float) -> list:
        """Take one message (from any link); the messages to send in response."""
        out: list = []
        t = msg.get_type()
        h = getattr(self, "_on_" + t, None)
        if h is None:
            return out
        try:
            h(msg, now, out)
        except (ValueError, TypeError, ZeroDivisionError, OverflowError) as e:
            # a malformed field (NaN where a number must be, a zero quaternion...)
            self.errors += 1
            if t in ("COMMAND_LONG", "COMMAND_INT") and self._for_me(msg):
                self._ack(msg, FAILED, out)
                self._text(f"gimbal: rejected {t}: {e}", out)
        return out

    def _for_me(self, msg) -> bool:
        return (msg.target_system in (0, self.cfg.sysid)
                and msg.target_component in (0, self.cfg.compid))

    def _from_vehicle(self, msg) -> bool:
        hdr = msg._header
        return hdr.srcSystem == self.cfg.sysid and hdr.srcComponent == 1

    def _on_HEARTBEAT(self, msg, now, out):
        hdr = msg._header
        if (hdr.srcSystem, hdr.srcComponent) == (self.cfg.sysid, 1) and \
                now - self.vehicle.last_quat_arrival > 2.0 and self._intervals_asked < 3 and \
                now - self._intervals_time > 5.0:
            # ask the autopilot for ATTITUDE_QUATERNION at 100 Hz and positions at 10 Hz
            # (ArduPilot does not stream ATTITUDE_QUATERNION by default)
            self._intervals_asked += 1
            self._intervals_time = now
            for mid, us in ((31, 10_000), (33, 100_000)):
                out.append(M.MAVLink_command_long_message(
                    self.cfg.sysid, 1, CMD_SET_MESSAGE_INTERVAL, 0, mid, us, 0, 0, 0, 0, 0))
        if (hdr.srcSystem, hdr.srcComponent) == (self.cfg.sysid, self.cfg.device_compid) and \
                self.device_info is None and now - self._info_requested > 2.0:
            self._info_requested = now
            out.append(M.MAVLink_command_long_message(
                self.cfg.sysid, self.cfg.device_compid, CMD_REQUEST_MESSAGE, 0,
                MSG_GIMBAL_DEVICE_INFORMATION, 0, 0, 0, 0, 0, 0))

    def _sample_time(self, boot_ms: int, now: float) -> float:
        """Local time of a vehicle sample from its own boot-time stamp (minimum offset)."""
        v = self.vehicle
        tb = boot_ms * 1e-3
        off = now - tb
        if not math.isfinite(v.boot_offset) or boot_ms + 2000 < v.last_boot_ms:
            v.boot_offset = off  # first sample, or the vehicle rebooted
        elif off < v.boot_offset:
            v.boot_offset = off
        else:
            v.boot_offset += min(off - v.boot_offset, 1e-5)  # follow a slow clock drift
        v.last_boot_ms = boot_ms
        return tb + v.boot_offset

    def _take_attitude(self, C, rates, boot_ms, now, source, out):
        v = self.vehicle
        ts = self._sample_time(boot_ms, now)
        v.C = self._filter.step(C, ts)
        v.rates = rates
        v.t_sample = ts
        v.t_arrival = now
        v.source = source
        self._ever_attitude = True
        if self.attitude_lost:
            self.attitude_lost = False
            self._text("gimbal: vehicle attitude received", out, M.MAV_SEVERITY_INFO)
        if now >= self._next_out:
            self.last_output_trigger = now
            out.extend(self._output(now))

    def _on_ATTITUDE_QUATERNION(self, msg, now, out):
        if not self._from_vehicle(msg):
            return
        # ValueError if not finite
        C = attitude_from_quat((msg.q1, msg.q2, msg.q3, msg.q4), check=False)
        rates = (msg.pitchspeed, msg.rollspeed, -msg.yawspeed)  # FRD -> RFU
        if not all(math.isfinite(r) for r in rates):
            rates = (0.0, 0.0, 0.0)
        self.vehicle.last_quat_arrival = now
        self._take_attitude(C, rates, msg.time_boot_ms, now, "ATTITUDE_QUATERNION", out)

    def _on_ATTITUDE(self, msg, now, out):
        if not self._from_vehicle(msg):
            return
        if now - self.vehicle.last_quat_arrival < 1.0:
            return  # ATTITUDE_QUATERNION is flowing: that one is used
        vals = (msg.roll, msg.pitch, msg.yaw)
        if not all(math.isfinite(x) for x in vals):
            raise ValueError("non-finite ATTITUDE")
        from ..geometry.rotations import attitude_matrix

        C = attitude_matrix(msg.yaw, msg.pitch, msg.roll)
        rates = (msg.pitchspeed, msg.rollspeed, -msg.yawspeed)
        if not all(math.isfinite(r) for r in rates):
            rates = (0.0, 0.0, 0.0)
        self._take_attitude(C, rates, msg.time_boot_ms, now, "ATTITUDE", out)

    def _on_GLOBAL_POSITION_INT(self, msg, now, out):
        hdr = msg._header
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if not (abs(lat) <= 90 and abs(lon) <= 180):
            raise ValueError("GLOBAL_POSITION_INT out of range")
        if hdr.srcSystem != self.cfg.sysid:
            self.others[hdr.srcSystem] = (lat, lon, alt, now)
            return
        if hdr.srcComponent != 1:
            return
        v = self.vehicle
        v.lat, v.lon, v.alt = lat, lon, alt
        v.vel_ned = (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
        v.t_pos = now
        if v.home is None and now - self._home_requested > 2.0:
            self._home_requested = now
            out.append(self._request_home())

    def _request_home(self):
        return M.MAVLink_command_long_message(self.cfg.sysid, 1, CMD_REQUEST_MESSAGE, 0,
                                              MSG_HOME_POSITION, 0, 0, 0, 0, 0, 0)

    def _on_HOME_POSITION(self, msg, now, out):
        if msg._header.srcSystem != self.cfg.sysid:
            return
        lat, lon = msg.latitude * 1e-7, msg.longitude * 1e-7
        if not (abs(lat) <= 90 and abs(lon) <= 180):
            raise ValueError("HOME_POSITION out of range")
        self.vehicle.home = (lat, lon, msg.altitude * 1e-3)

    def _on_GIMBAL_DEVICE_INFORMATION(self, msg, now, out):
        if msg._header.srcSystem != self.cfg.sysid:
            return
        self.device_info = msg
        lo, hi = msg.pitch_min, msg.pitch_max
        if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
            self.pitch_limits = (lo, hi)

    def _on_GIMBAL_DEVICE_ATTITUDE_STATUS(self, msg, now, out):
        if msg._header.srcSystem != self.cfg.sysid:
            return
        self.device_status = msg
        self.device_status_time = now

    def _on_GIMBAL_MANAGER_SET_ATTITUDE(self, msg, now, out):
        if not (self._for_me(msg) and self._is_allowed(msg)):
            return
        q = msg.q
        lock = bool(msg.flags & (F_YAW_LOCK | F_YAW_IN_EARTH))
        if all(math.isfinite(x) for x in q):
            C = attitude_from_quat(q, check=False)  # the camera's attitude (roll ignored: 2 axes)
            fwd = C[1]
            pitch = math.atan2(fwd[2], math.hypot(fwd[0], fwd[1]))
            yaw = math.atan2(fwd[0], fwd[1])
            self._set_angles(pitch, yaw, lock, msg.flags, now)
        else:
            wp = msg.angular_velocity_y
            wy = msg.angular_velocity_z
            if not (math.isfinite(wp) and math.isfinite(wy)):
                raise ValueError("SET_ATTITUDE with neither a quaternion nor rates")
            self._set_rates(wp, wy, lock, msg.flags, now)

    def _on_GIMBAL_MANAGER_SET_PITCHYAW(self, msg, now, out):
        if not (self._for_me(msg) and self._is_allowed(msg)):
            return
        lock = bool(msg.flags & (F_YAW_LOCK | F_YAW_IN_EARTH))
        if math.isfinite(msg.pitch) and math.isfinite(msg.yaw):
            self._set_angles(msg.pitch, msg.yaw, lock, msg.flags, now)
        elif math.isfinite(msg.pitch_rate) and math.isfinite(msg.yaw_rate):
            self._set_rates(msg.pitch_rate, msg.yaw_rate, lock, msg.flags, now)
        else:
            raise ValueError("SET_PITCHYAW with neither angles nor rates")

    def _current_joint_los(self, lock: bool):
        """(pitch, yaw) of the current wanted LOS: yaw earth or relative to the heading."""
        los = self.last_los
        if los is None:
            return 0.0, 0.0
        pitch = math.atan2(los[2], math.hypot(los[0], los[1]))
        yaw = math.atan2(los[0], los[1])
        if not lock and self.vehicle.C is not None:
            yaw -= euler_from_matrix(self.vehicle.C, check=False)[0]
        return pitch, math.remainder(yaw, 2 * math.pi)

    def _set_angles(self, pitch, yaw, lock, flags, now):
        self.target = Target("angles", pitch=max(-math.pi / 2, min(math.pi / 2, pitch)),
                             yaw=yaw, yaw_lock=lock, retract=bool(flags & F_RETRACT))
        if flags & F_NEUTRAL:
            self.target = Target("neutral")
        self._next_out = now

    def _set_rates(self, pitch_rate, yaw_rate, lock, flags, now):
        p, y = self._current_joint_los(lock)
        self.target = Target("rates", pitch=p, yaw=y, pitch_rate=pitch_rate,
                             yaw_rate=yaw_rate, yaw_lock=lock, retract=bool(flags & F_RETRACT))
        self._last_tick = now

    def _on_COMMAND_LONG(self, msg, now, out):
        if not self._for_me(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, p, None, now, out)

    def _on_COMMAND_INT(self, msg, now, out):
        if not self._for_me(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._command(msg, msg.command, p, msg.frame, now, out)

    def _command(self, msg, cmd, p, frame, now, out):
        broadcast = msg.target_component == 0
        if cmd == CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if mid == MSG_GIMBAL_MANAGER_INFORMATION:
                self._ack(msg, ACCEPTED, out)
                out.append(self.information_message(now))
            elif mid == MSG_GIMBAL_DEVICE_INFORMATION:  # the device answers (broadcast)
                self._ack(msg, ACCEPTED, out)
                out.append(M.MAVLink_command_long_message(
                    self.cfg.sysid, self.cfg.device_compid, CMD_REQUEST_MESSAGE, 0,
                    MSG_GIMBAL_DEVICE_INFORMATION, 0, 0, 0, 0, 0, 0))
            elif mid == MSG_GIMBAL_MANAGER_STATUS:
                self._ack(msg, ACCEPTED, out)
                out.append(self.status_message(now))
            elif not broadcast:
                self._ack(msg, UNSUPPORTED, out)
            return
        if cmd == CMD_CONFIGURE:
            self._configure(msg, p, now, out)
            return
        if cmd in (CMD_PITCHYAW, CMD_ROI_LOCATION, CMD_ROI_NONE, CMD_ROI_SYSID):
            dev = p[6] if cmd == CMD_PITCHYAW else p[0]
            if not self._device_id_ok(dev):
                if not broadcast:
                    self._ack(msg, FAILED, out)
                    self._text(f"gimbal: no gimbal device {dev:g}", out)
                return
            if not self._is_allowed(msg):
                self._ack(msg, DENIED, out)
                return
            if cmd == CMD_PITCHYAW:
                self._pitchyaw(msg, p, now, out)
            elif cmd == CMD_ROI_LOCATION:
                self._roi_location(msg, p, frame, now, out)
            elif cmd == CMD_ROI_NONE:
                self.target = Target("neutral")
                self._ack(msg, ACCEPTED, out)
            else:
                sysid = int(p[1]) if math.isfinite(p[1]) else -1
                if not 1 <= sysid <= 255:
                    self._ack(msg, FAILED, out)
                    self._text("gimbal: ROI_SYSID needs a system id 1..255", out)
                    return
                self.target = Target("sysid", sysid=sysid)
                self._ack(msg, ACCEPTED, out)
                if sysid not in self.others:
                    self._text(f"gimbal: no position from system {sysid} yet", out,
                               M.MAV_SEVERITY_INFO)
            self._next_out = now
            return
        if not broadcast:
            self._ack(msg, UNSUPPORTED, out)

    def _configure(self, msg, p, now, out):
        hdr = msg._header
        me = (hdr.srcSystem, hdr.srcComponent)

        def new(cur, sys_v, comp_v):
            s = int(sys_v) if math.isfinite(sys_v) else -1
            c = int(comp_v) if math.isfinite(comp_v) else -1
            if s == -1:
                return cur  # leave unchanged
            if s == -2:
                return me  # set itself in control
            if s == -3:
                return (0, 0) if cur == me else cur  # release if in control
            if s == 0:
                return (0, 0)
            if not (1 <= s <= 255 and 0 <= c <= 255):
                raise ValueError(f"bad control ids {s}/{c}")
            return (s, c)

        dev = p[6]
        if not self._device_id_ok(dev):
            self._ack(msg, FAILED, out)
            self._text(f"gimbal: no gimbal device {dev:g}", out)
            return
        self.primary = new(self.primary, p[0], p[1])
        self.secondary = new(self.secondary, p[2], p[3])
        self._ack(msg, ACCEPTED, out)
        out.append(self.status_message(now))  # the new control at once

    def _pitchyaw(self, msg, p, now, out):
        pitch, yaw, prate, yrate, flags = p[0], p[1], p[2], p[3], p[4]
        flags = int(flags) if math.isfinite(flags) else 0
        lock = bool(flags & (F_YAW_LOCK | F_YAW_IN_EARTH))
        if flags & F_RETRACT or flags & F_NEUTRAL:
            self.target = Target("neutral", retract=bool(flags & F_RETRACT))
        elif math.isfinite(pitch) and math.isfinite(yaw):
            self._set_angles(pitch * _D2R, yaw * _D2R, lock, flags, now)
        elif math.isfinite(prate) and math.isfinite(yrate):
            self._set_rates(prate * _D2R, yrate * _D2R, lock, flags, now)
        elif math.isfinite(pitch) and math.isfinite(yrate):
            self._set_rates(0.0, yrate * _D2R, lock, flags, now)
            self.target.pitch = pitch * _D2R
        elif math.isfinite(prate) and math.isfinite(yaw):
            self._set_rates(prate * _D2R, 0.0, lock, flags, now)
            self.target.yaw = yaw * _D2R
        else:
            self._ack(msg, FAILED, out)
            self._text("gimbal: PITCHYAW needs angles or rates", out)
            return
        self._ack(msg, ACCEPTED, out)

    def _roi_location(self, msg, p, frame, now, out):
        if frame is None:  # COMMAND_LONG: lat/lon in degrees, alt MSL
            lat, lon, alt = p[4], p[5], p[6]
            frame = M.MAV_FRAME_GLOBAL
        else:
            lat, lon, alt = p[4] * 1e-7, p[5] * 1e-7, p[6]
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
                and abs(lat) <= 90 and abs(lon) <= 180):
            self._ack(msg, FAILED, out)
            self._text("gimbal: ROI location out of range", out)
            return
        if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
            alt_msl = alt
        elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            home = self.vehicle.home
            if home is None:
                out.append(self._request_home())
                self._ack(msg, FAILED, out)
                self._text("gimbal: ROI relative to home, but no home yet", out)
                return
            alt_msl = home[2] + alt
        else:
            self._ack(msg, FAILED, out)
            self._text(f"gimbal: ROI frame {frame} not supported (MSL or rel. home)", out)
            return
        self.target = Target("location", lat=lat, lon=lon, alt=alt_msl)
        self._ack(msg, ACCEPTED, out)

    # ------------------------------------------------------------------ output
    def information_message(self, now):
        lo, hi = max(self.pitch_limits[0], -math.pi / 2), min(self.pitch_limits[1], math.pi / 2)
        return M.MAVLink_gimbal_manager_information_message(
            self._boot_ms(now), _MANAGER_CAPS, self.cfg.device_compid, 0.0, 0.0, lo, hi,
            -math.pi, math.pi)

    def status_message(self, now):
        return M.MAVLink_gimbal_manager_status_message(
            self._boot_ms(now), self.flags | (FLAG_NO_ATTITUDE if self.attitude_lost else 0),
            self.cfg.device_compid, self.primary[0], self.primary[1], self.secondary[0],
            self.secondary[1])

    def heartbeat_message(self):
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                           0, 0, M.MAV_STATE_ACTIVE, 3)

    def _attitude_now(self, now):
        """Vehicle attitude propagated from its sample time to ``now`` with the body rates."""
        v = self.vehicle
        if v.C is None:
            return None
        dt = now - v.t_sample
        if self.attitude_lost or not (0.0 < dt < 0.2):
            return v.C
        wx, wy, wz = v.rates
        # dC/dt = -[w x] C (body rates in body axes), one first-order step, re-orthonormalised
        th = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
        if th < 1e-12:
            return v.C
        kx, ky, kz = wx * dt / th, wy * dt / th, wz * dt / th
        K = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
        R = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)  # active, body axes
        return R.T @ v.C

    def _wanted_los(self, C, now):
        t = self.target
        v = self.vehicle
        if t.retract or t.kind == "neutral":
            return None
        if t.kind == "rates":
            dt = 0.0 if self._last_tick is None else max(0.0, min(now - self._last_tick, 0.1))
            t.pitch = max(-math.pi / 2, min(math.pi / 2, t.pitch + t.pitch_rate * dt))
            t.yaw = math.remainder(t.yaw + t.yaw_rate * dt, 2 * math.pi)
        self._last_tick = now
        if t.kind in ("angles", "rates"):
            az = t.yaw if t.yaw_lock else t.yaw + euler_from_matrix(C, check=False)[0]
            return los_vector(az, t.pitch, check=False)
        if t.kind == "location":
            return self._los_to(t.lat, t.lon, t.alt, now)
        if t.kind == "sysid":
            o = self.others.get(t.sysid)
            if o is None or not math.isfinite(v.lat):
                return self.last_los
            return self._los_to(o[0], o[1], o[2], now)
        return None

    def _los_to(self, lat, lon, alt, now):
        import pymap3d

        v = self.vehicle
        if not math.isfinite(v.lat):
            return self.last_los
        dt = max(0.0, min(now - v.t_pos, 1.0))
        vn, ve, vd = v.vel_ned
        e, n, u = pymap3d.geodetic2enu(lat, lon, alt, v.lat, v.lon, v.alt)
        e, n, u = e - ve * dt, n - vn * dt, u + vd * dt
        r = math.sqrt(e * e + n * n + u * u)
        if r < 1e-3:
            return self.last_los
        return np.array([e / r, n / r, u / r])

    def _output(self, now) -> list:
        """One GIMBAL_DEVICE_SET_ATTITUDE (and the next output time)."""
        self._next_out = max(self._next_out + self._period, now + 0.5 * self._period)
        C = self._attitude_now(now)
        flags = self.flags
        lost = self.attitude_lost and self._ever_attitude
        if C is None or (lost and self.cfg.on_attitude_loss == "hold"):
            if C is None:
                return []
            # hold: the last earth-frame set-point, unchanged
            q = self.last_q
        elif flags & (F_NEUTRAL | F_RETRACT):
            q = (1.0, 0.0, 0.0, 0.0)  # forward, level, yaw in the vehicle frame
            self.last_q = q
            self.last_flags = flags | F_YAW_IN_VEHICLE
            self.setpoints_sent += 1
            return [self._set_attitude_message(q, self.last_flags)]
        else:
            los = self._wanted_los(C, now)
            if los is None:
                return []
            self.last_los = los
            a, e, sing = self.aimer.step_vector(C, los)  # eqs. 14-19, azimuth held at nadir
            # the joint pair nearest the last one (through the nadir rather than an azimuth
            # flip), clipped into the limits: the servo controller's own selection
            self._limits[1, _CQMIN], self._limits[1, _CQMAX] = self.pitch_limits
            az, el = select_reference(self._limits, a, e, sing, *self.last_joint)
            self.last_joint = (az, el)
            if self.cfg.setpoint == "turntable":
                # the joints on a perfectly installed gimbal
                C_cam = Lx(el, check=False) @ Lz(az, check=False) @ C
            else:  # the camera attitude itself
                C_cam = Lx(el, check=False) @ Lz(az, check=False) @ self.L3 @ C
            q = quat_from_attitude(C_cam, check=False)
            self.last_q = q
        self.last_flags = (flags & ~F_NEUTRAL) | F_YAW_IN_EARTH
        self.setpoints_sent += 1
        return [self._set_attitude_message(q, self.last_flags)]

    def _set_attitude_message(self, q, flags):
        return M.MAVLink_gimbal_device_set_attitude_message(
            self.cfg.sysid, self.cfg.device_compid, flags, q, _NAN, _NAN, _NAN)

    def autopilot_state_message(self, now):
        v = self.vehicle
        q = quat_from_attitude(v.C, check=False) if v.C is not None else (_NAN,) * 4
        t_boot_us = int(max(v.t_sample - v.boot_offset, 0.0) * 1e6) if v.C is not None else 0
        delay = v.delay if math.isfinite(v.delay) else 0.0
        vn, ve, vd = v.vel_ned
        wz_ned = -v.rates[2]
        ff = _NAN
        if self.target.kind == "rates" and not self.target.yaw_lock:
            ff = self.target.yaw_rate
        status = 0 if self.attitude_lost else (M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ)
        return M.MAVLink_autopilot_state_for_gimbal_device_message(
            self.cfg.sysid, self.cfg.device_compid, t_boot_us, q,
            int(min(delay * 1e6, 2**32 - 1)), vn, ve, vd, 0, ff, status,
            M.MAV_LANDED_STATE_UNDEFINED, wz_ned)

    def update(self, now: float) -> list:
        """Everything due at ``now``: heartbeat, status, set-point, autopilot state."""
        out: list = []
        v = self.vehicle
        if self._t0 is None:
            self._t0 = now
        if self._ever_attitude and not self.attitude_lost and \
                now - v.t_arrival > self.cfg.attitude_timeout:
            self.attitude_lost = True
            what = "holding" if self.cfg.on_attitude_loss == "hold" else "neutral"
            self._text(f"gimbal: no vehicle attitude for {self.cfg.attitude_timeout:g} s, "
                       f"{what}", out)
        if v.C is not None:
            v.delay = max(now - v.t_sample, 0.0)
        if now >= self._next_hb:
            self._next_hb = max(self._next_hb + 1.0, now + 0.5)
            out.append(self.heartbeat_message())
        if now >= self._next_status:
            self._next_status = max(self._next_status + 0.2, now + 0.1)
            out.append(self.status_message(now))
        if now >= self._next_aps and v.C is not None:
            self._next_aps = max(self._next_aps + 1.0 / self.cfg.autopilot_state_rate,
                                 now + 0.5 / self.cfg.autopilot_state_rate)
            out.append(self.autopilot_state_message(now))
        if now >= self._timer_out(now):
            out.extend(self._output(now))
        return out

    def _timer_out(self, now: float) -> float:
        """When the timer emits a set-point: while attitude streams, a little after the
        period, so the next attitude sample triggers it (fresh, measured latency)."""
        fresh = now - self.vehicle.t_arrival < 0.1
        return self._next_out + (min(0.5 * self._period, 0.005) if fresh else 0.0)

    def next_deadline(self, now: float = 0.0) -> float:
        """Earliest time :meth:`update` has something to do."""
        return min(self._timer_out(now), self._next_hb, self._next_status, self._next_aps)

    def pointing_error(self) -> float:
        """Angle (rad) between the wanted LOS and the device's reported boresight (NaN)."""
        s = self.device_status
        if s is None or self.last_los is None:
            return _NAN
        try:
            b = attitude_from_quat(s.q, check=False)[1]  # the camera's forward axis y, ENU
        except ValueError:
            return _NAN
        if not (s.flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME or s.flags & F_YAW_LOCK):
            # yaw relative to the vehicle: rotate by the heading
            if self.vehicle.C is None:
                return _NAN
            h = euler_from_matrix(self.vehicle.C, check=False)[0]
            c, sn = math.cos(h), math.sin(h)
            b = np.array([c * b[0] + sn * b[1], -sn * b[0] + c * b[1], b[2]])
        d = float(np.clip(np.dot(b, self.last_los), -1.0, 1.0))
        return math.acos(d)


class _AttitudeFilter:
    """Optional Kalman filter (steadyaim.estimation.kalman) on the vehicle's yaw, pitch, roll.

    ``paper``: the paper's random-walk model (Table 1); ``cv``: constant velocity per
    axis with the sample time measured from the first 10 samples (unfiltered until then).
    Yaw is unwrapped before filtering.
    """

    def __init__(self, kind: str):
        self.kind = kind
        self.kf = None
        self._times: list = []
        self._yaw = None

    def step(self, C, t):
        if self.kind == "none":
            return C
        from ..estimation.kalman import (
            KalmanFilter,
            KalmanState,
            cv_params,
            paper_params,
            paper_state,
        )
        from ..geometry.rotations import attitude_matrix, euler_from_matrix

        y, p, r = (float(a) for a in euler_from_matrix(C))
        if self._yaw is not None:
            y = self._yaw + math.remainder(y - self._yaw, 2 * math.pi)
        self._yaw = y
        z = np.array([y, p, r])
        if self.kf is None:
            self._times.append(t)
            if self.kind == "paper":
                self.kf = KalmanFilter(paper_params(3), paper_state(z))
            elif len(self._times) >= 10:
                dt = max(float(np.median(np.diff(self._times))), 1e-4)
                kp = cv_params(dt, accel_psd=1.0, r=(0.3 * _D2R) ** 2)
                x0 = np.zeros(kp.n)
                x0[0::2] = z
                self.kf = KalmanFilter(kp, KalmanState(x0, np.eye(kp.n) * 1e-3))
            return C
        x = self.kf.step(z)
        if self.kind == "paper":
            ya, pa, ra = x[0], x[1], x[2]
        else:
            ya, pa, ra = x[0], x[2], x[4]
        return attitude_matrix(float(ya), float(pa), float(ra))
