"""The gimbal manager (MAVLink Gimbal Protocol v2) as an I/O-free state machine.

:class:`GimbalManager` takes parsed pymavlink messages through :meth:`~GimbalManager.handle`
and the passage of time through :meth:`~GimbalManager.update`; both return the messages
it wants sent (pymavlink message objects, unpacked — the service packs them with the
manager's component ids and signing key and routes them). It never touches a socket or
the clock, so tests drive it message by message.

Built the way PX4's ``src/modules/gimbal`` is:

* **inputs** (:mod:`steadyaim.live.inputs`): every pointing message and command becomes one
  immutable :class:`~steadyaim.live.inputs.Control`; the handlers are found in two explicit
  tables (:data:`MESSAGE_HANDLERS`, :data:`COMMAND_HANDLERS`);
* **arbitration** (:mod:`steadyaim.live.arbitration`): primary and secondary control;
* **pointing** (:mod:`steadyaim.live.pointing`): vehicle state + control -> joint set-point,
  pure functions over the vehicle attitude of :class:`steadyaim.live.attitude.VehicleAttitude`
  (the attitude at its own time stamp, propagated to the output time);
* **outputs** (:mod:`steadyaim.live.outputs`): GIMBAL_DEVICE_SET_ATTITUDE, GIMBAL_MANAGER_STATUS
  and _INFORMATION, MOUNT_STATUS, and AUTOPILOT_STATE_FOR_GIMBAL_DEVICE only while the
  autopilot does not send its own.

docs/live.md has the conformance table: every message and command, the rule, the test.
"""

from __future__ import annotations

import collections
import copy
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..geometry.aiming import Aimer, los_vector
from ..geometry.rotations import (
    attitude_from_quat,
    attitude_matrix,
    euler_from_matrix,
    quat_from_attitude,
)
from ..io.mavlink.codec import mavlink2 as M
from . import outputs as out_
from .arbitration import Controllers, configure, may_command
from .attitude import VehicleAttitude, read_attitude
from .inputs import (
    MOUNT_MODE,
    NEUTRAL,
    Control,
    Refused,
    mount_control,
    pointing,
    pointing_from_quat,
    roi_location,
    yaw_frame,
)
from .pointing import (
    Position,
    device_quaternion,
    heading,
    joint_limits,
    joint_setpoint,
    wanted_los,
)

__all__ = ["ManagerConfig", "ManagerParams", "GimbalManager", "ManagerState", "NavState",
           "DeviceState", "ControlState", "SetpointState", "Streams", "Counters",
           "MESSAGE_HANDLERS", "COMMAND_HANDLERS", "DEFAULT_INTERVALS"]

_NAN = float("nan")
_D2R = math.pi / 180.0

#: MAV_SEVERITY names without their prefix (the live page's STATUSTEXT levels).
_SEVERITY = {k: e.name.removeprefix("MAV_SEVERITY_") for k, e in M.enums["MAV_SEVERITY"].items()
             if k < 8}

#: The autopilot's STATUSTEXTs kept (the newest; the live page lists them).
AUTOPILOT_TEXTS = 20

ACCEPTED = M.MAV_RESULT_ACCEPTED
DENIED = M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FAILED = M.MAV_RESULT_FAILED

MSG_HEARTBEAT = 0
MSG_MOUNT_STATUS = 158
MSG_HOME_POSITION = 242
MSG_GIMBAL_MANAGER_INFORMATION = 280
MSG_GIMBAL_MANAGER_STATUS = 281
MSG_GIMBAL_DEVICE_INFORMATION = 283
MSG_GIMBAL_DEVICE_ATTITUDE_STATUS = 285
MSG_AUTOPILOT_STATE = 286
_DEVICE_MESSAGES = (MSG_GIMBAL_DEVICE_INFORMATION, MSG_GIMBAL_DEVICE_ATTITUDE_STATUS)

#: Default period (s) of the manager's streamed messages (MAV_CMD_SET_MESSAGE_INTERVAL
#: changes them; None: not streamed).
DEFAULT_INTERVALS = {MSG_GIMBAL_MANAGER_STATUS: 0.2, MSG_MOUNT_STATUS: 1.0,
                     MSG_GIMBAL_MANAGER_INFORMATION: None, MSG_HEARTBEAT: 1.0}

#: Attitude arrival intervals whose median is the stream's interval (the timer's
#: stand-in delay, and whether attitude streams at least at the set-point rate): a pause
#: or a few lost samples are outliers in it, a change of the stream's rate shows after 4.
INTERVALS_KEPT = 8

#: The device's set-point flags: every axis of ``q`` is in the earth frame.
_SETPOINT_EARTH = (M.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | M.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                   | M.GIMBAL_DEVICE_FLAGS_YAW_LOCK | M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)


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
        AUTOPILOT_STATE_FOR_GIMBAL_DEVICE rate, Hz (sent only while the autopilot does not
        send its own).
    setpoint : {"turntable", "camera"}
        What GIMBAL_DEVICE_SET_ATTITUDE carries. ``"turntable"`` (default): the joint
        angles computed with ``L3``, as the attitude a *perfectly installed* gimbal would
        have at those angles (an encoder turntable that assumes a perfect installation
        then reaches exactly those joints). ``"camera"``: the camera's wanted attitude
        itself, for a device that stabilises the camera with its own IMU.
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


@dataclass(frozen=True, eq=False)  # (holds an array: compared by identity)
class ManagerParams:
    """What a manager is made of and never changes: its config and the coefficients
    derived from it (the mount's :class:`~steadyaim.Aimer` and ``L3``, the set-point period)."""

    cfg: ManagerConfig
    aimer: Aimer
    L3: np.ndarray  # C_turntable_from_body of the assumed mount
    period: float  # s between set-points

    @classmethod
    def of(cls, cfg: ManagerConfig) -> ManagerParams:
        aimer = Aimer(cfg.mount, sequence=cfg.mount_sequence)
        return cls(cfg, aimer, aimer.C_turntable_from_body, 1.0 / cfg.rate)


# ---------------------------------------------------------------- what a manager evolves
# (grouped as PX4's gimbal module flows: who and where the vehicle is -> the device ->
# the control value -> the set-point out; the streams' timers and the counters beside)


@dataclass
class NavState:
    """The vehicle and the other systems: whose messages are the vehicle's, where it is,
    its attitude's health."""

    #: Whose attitude, position, home and autopilot state are the vehicle's:
    #: ``(sysid, compid)``, None for nobody's (the service sets the identity of the first
    #: autopilot heartbeat on the ``--autopilot`` link, so no other link is ever believed).
    autopilot: tuple | None
    attitude_source: str = ""  # ATTITUDE or ATTITUDE_QUATERNION
    position: Position = field(default_factory=Position)
    home: tuple | None = None  # lat, lon, alt MSL
    others: dict = field(default_factory=dict)  # sysid -> Position (DO_SET_ROI_SYSID)
    #: The autopilot's mission waypoint flown to, (lat, lon deg * 1e7, alt m, MAV_FRAME)
    #: (from :class:`steadyaim.live.mission.MissionFollower`; None: none known).
    next_waypoint: tuple | None = None
    attitude_lost: bool = True
    ever_attitude: bool = False
    last_quat: float = -math.inf  # arrival of the last ATTITUDE_QUATERNION
    #: The last :data:`INTERVALS_KEPT` intervals between attitude arrivals (s), and their
    #: median: the stream's interval, which a pause or a lost sample does not move.
    arrival_intervals: tuple = ()
    sample_interval: float = math.inf
    autopilot_state_heard: float = -math.inf  # the autopilot's own AUTOPILOT_STATE_FOR_...
    #: The autopilot's last :data:`AUTOPILOT_TEXTS` STATUSTEXTs: ``[arrival, severity,
    #: text, id]`` each (a long text's chunks, one ``id``, joined into one).
    texts: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=AUTOPILOT_TEXTS))


@dataclass
class DeviceState:
    """What the gimbal device said about itself."""

    pitch_limits: tuple  # turntable pitch limits (rad): the config's until the device's
    joint_limits: object  # :func:`~steadyaim.live.pointing.joint_limits` of pitch_limits
    yaw_limits: tuple = (-math.pi, math.pi)
    caps: int = out_.DEFAULT_DEVICE_CAPS
    info: object = None  # last GIMBAL_DEVICE_INFORMATION
    status: object = None  # last GIMBAL_DEVICE_ATTITUDE_STATUS
    status_time: float = -1.0
    seen: float = -math.inf


@dataclass
class ControlState:
    """Arbitration and the one control value in force."""

    control: Control = NEUTRAL
    remembered: dict = field(default_factory=dict)  # last control of each kind (MOUNT_CONFIGURE)
    controllers: Controllers = field(default_factory=Controllers)


@dataclass
class SetpointState:
    """The last set-point sent to the device."""

    q: tuple = (1.0, 0.0, 0.0, 0.0)
    flags: int = 0
    los: object = None  # wanted line of sight, ENU
    joint: tuple = (0.0, 0.0)  # (azimuth, elevation) joints, rad
    trigger: float | None = None  # arrival time of the sample that triggered the last one


@dataclass
class Streams:
    """The streamed messages' periods and the next due times (``next`` by message id and
    ``"setpoint"``), the boot clock and the requests' timers."""

    intervals: dict = field(default_factory=lambda: dict(DEFAULT_INTERVALS))
    next: dict = field(default_factory=lambda: {k: 0.0 for k in DEFAULT_INTERVALS}
                       | {"setpoint": 0.0, MSG_AUTOPILOT_STATE: 0.0})
    t0: float | None = None  # local time of boot (time_boot_ms 0)
    home_requested: float = -1e9
    info_requested: float = -1e9
    intervals_asked: int = 0
    intervals_time: float = -1e9


@dataclass
class Counters:
    setpoints_sent: int = 0
    denied: int = 0
    errors: int = 0
    statustexts: list = field(default_factory=list)


_GROUPS = ("nav", "dev", "ctl", "sp", "streams", "count")


@dataclass(frozen=True)
class ManagerState:
    """A snapshot of everything a :class:`GimbalManager` evolves (copies of its groups)
    and of its :class:`~steadyaim.live.attitude.VehicleAttitude` (``vehicle``)."""

    nav: NavState
    dev: DeviceState
    ctl: ControlState
    sp: SetpointState
    streams: Streams
    count: Counters
    vehicle: tuple


def _view(group: str, name: str, doc: str = ""):
    """A read-only attribute of the manager: ``group.name`` (the groups are the state)."""
    return property(lambda self: getattr(getattr(self, group), name), doc=doc)


@dataclass(frozen=True)
class _Request:
    """A COMMAND_LONG / COMMAND_INT, its parameters in the order of common.xml (x, y, z as
    params 5-7; ``frame`` None for COMMAND_LONG)."""

    msg: object
    command: int
    p: tuple
    frame: int | None
    sender: tuple
    broadcast: bool


def _sender(msg) -> tuple:
    h = msg._header
    return (h.srcSystem, h.srcComponent)


def _int_or(v, default=0) -> int:
    return int(v) if isinstance(v, (int, float)) and math.isfinite(v) else default


class GimbalManager:
    """Gimbal Protocol v2 manager (see the module docstring); no I/O.

    Parameters
    ----------
    config : ManagerConfig

    Its frozen :class:`ManagerParams` are ``params``; what it evolves is the vehicle
    attitude ``vehicle`` and six groups: ``nav`` (:class:`NavState`), ``dev``
    (:class:`DeviceState`), ``ctl`` (:class:`ControlState`), ``sp`` (:class:`SetpointState`),
    ``streams`` (:class:`Streams`) and ``count`` (:class:`Counters`). :attr:`state` snapshots
    them all. Callers read it through read-only attributes and change it only by messages
    and the methods :meth:`request_local`, :meth:`set_autopilot`, :meth:`take_output_trigger`
    and :meth:`note`.
    """

    def __init__(self, config: ManagerConfig | None = None):
        self.params = ManagerParams.of(config or ManagerConfig())
        cfg = self.params.cfg
        self.vehicle = VehicleAttitude(cfg.filter)
        pl = (cfg.pitch_min, cfg.pitch_max)
        self.nav = NavState(autopilot=(cfg.sysid, 1))
        self.dev = DeviceState(pitch_limits=pl, joint_limits=joint_limits(pl))
        self.ctl = ControlState()
        self.sp = SetpointState()
        self.streams = Streams()
        self.count = Counters()

    @property
    def cfg(self) -> ManagerConfig:
        return self.params.cfg

    # what the service, the live page and the status read (the groups hold the state)
    autopilot = _view("nav", "autopilot", "The vehicle's (sysid, compid); None: nobody's.")
    attitude_source = _view("nav", "attitude_source")
    position = _view("nav", "position")
    home = _view("nav", "home")
    attitude_lost = _view("nav", "attitude_lost")
    control = _view("ctl", "control", "The control value in force.")
    device_status = _view("dev", "status", "The last GIMBAL_DEVICE_ATTITUDE_STATUS.")
    device_status_time = _view("dev", "status_time")
    pitch_limits = _view("dev", "pitch_limits")
    last_los = _view("sp", "los", "The wanted line of sight of the last set-point, ENU.")
    last_joint = _view("sp", "joint")
    setpoints_sent = _view("count", "setpoints_sent")
    denied = _view("count", "denied")
    errors = _view("count", "errors")
    statustexts = _view("count", "statustexts")
    next_waypoint = _view("nav", "next_waypoint", "The mission waypoint flown to, or None.")

    def set_next_waypoint(self, wp: tuple | None) -> None:
        """The mission's waypoint flown to, ``(lat, lon deg * 1e7, alt m, MAV_FRAME)`` or None
        (:class:`steadyaim.live.mission.MissionFollower` keeps it; DO_SET_ROI_WPNEXT_OFFSET
        aims there)."""
        self.nav.next_waypoint = wp

    @property
    def state(self) -> ManagerState:
        """A snapshot of the manager; :meth:`restore` (on this or another manager of the
        same config) continues exactly from it."""
        return ManagerState(*(copy.deepcopy(getattr(self, g)) for g in _GROUPS),
                            vehicle=self.vehicle.state)

    def restore(self, state: ManagerState) -> None:
        for g in _GROUPS:
            setattr(self, g, copy.deepcopy(getattr(state, g)))
        self.vehicle.restore(state.vehicle)

    # ------------------------------------------------------------------ the service's
    def set_autopilot(self, ident: tuple | None) -> None:
        """Whose messages are the vehicle's from now on (None: nobody's)."""
        self.nav.autopilot = ident

    def take_output_trigger(self) -> float | None:
        """The arrival time of the attitude sample that triggered the last set-point, once
        (None: it was the timer's, or already taken)."""
        t, self.sp.trigger = self.sp.trigger, None
        return t

    def note(self, text: str) -> None:
        """Keep ``text`` among the last 20 status texts (the status shows them)."""
        self.count.statustexts.append(text)
        del self.count.statustexts[:-20]

    # ------------------------------------------------------------------ helpers
    @property
    def primary(self) -> tuple:
        return self.ctl.controllers.primary

    @property
    def secondary(self) -> tuple:
        return self.ctl.controllers.secondary

    @property
    def device(self) -> tuple:
        return (self.cfg.sysid, self.cfg.device_compid)

    def _boot_ms(self, now: float) -> int:
        if self.streams.t0 is None:
            self.streams.t0 = now
        return int((now - self.streams.t0) * 1000) & 0xFFFFFFFF

    def _text(self, text: str, out, severity=M.MAV_SEVERITY_WARNING):
        self.note(text)
        out.append(out_.statustext(text, severity))

    def _from_vehicle(self, msg) -> bool:
        return self.nav.autopilot is not None and _sender(msg) == self.nav.autopilot

    @property
    def _vehicle_cmd_target(self) -> tuple:
        return self.nav.autopilot or (self.cfg.sysid, 1)

    def _from_device(self, msg) -> bool:
        return _sender(msg) == self.device

    def _for_me(self, msg) -> bool:
        return (msg.target_system in (0, self.cfg.sysid)
                and msg.target_component in (0, self.cfg.compid))

    def _device_ok(self, v) -> bool:
        """A gimbal_device_id field or parameter addresses our device: 0 (all) or its
        component id (1-6 would be non-MAVLink gimbals the manager drives itself: none)."""
        return _int_or(v, 0) in (0, self.cfg.device_compid)

    def _lost_neutral(self) -> bool:
        nav = self.nav
        return nav.attitude_lost and nav.ever_attitude and self.cfg.on_attitude_loss == "neutral"

    @property
    def flags(self) -> int:
        """GIMBAL_MANAGER_FLAGS currently applied."""
        if self._lost_neutral() and self.ctl.control.kind != "retract":
            return NEUTRAL.manager_flags
        return self.ctl.control.manager_flags

    @property
    def mode(self) -> str:
        c = self.ctl.control
        if c.kind == "pointing":
            rate = (not math.isfinite(c.pitch.target) and c.pitch.rate) or \
                (not math.isfinite(c.yaw.target) and c.yaw.rate)
            return ("rates" if rate else "angles") + (" lock" if c.earth else " follow")
        return c.kind

    def target_summary(self, now: float) -> dict:
        c = self.ctl.control
        p, y = c.angles(now) if c.kind == "pointing" else (_NAN, _NAN)
        return {"pitch_deg": math.degrees(p), "yaw_deg": math.degrees(y), "lat": c.lat,
                "lon": c.lon, "alt_msl": c.alt, "sysid": c.sysid}

    def _current(self, now: float):
        """``current(earth)``: (pitch, yaw) the gimbal is pointed at now, in that frame."""
        def current(earth: bool):
            C = self.vehicle.matrix_at(now)
            h = heading(C) if C is not None else 0.0
            los = self.sp.los
            if los is None:
                return 0.0, (h if earth else 0.0)
            pitch = math.atan2(los[2], math.hypot(los[0], los[1]))
            yaw = math.atan2(los[0], los[1])
            return pitch, math.remainder(yaw if earth else yaw - h, 2 * math.pi)
        return current

    def _set_control(self, c: Control, now: float) -> None:
        self.ctl.control = c
        self.ctl.remembered[c.kind] = c
        self.streams.next["setpoint"] = now  # the new set-point at once

    def request_local(self, kind: str, now: float, **v) -> str | None:
        """A control from the manager's own user interface (the live page): ``kind``
        ``"angles"`` (``pitch``, ``yaw`` rad, earth frame), ``"location"`` (``lat``,
        ``lon`` deg, ``alt`` m MSL) or ``"neutral"``. Refused (the reason returned) while a
        MAVLink controller holds control."""
        if self.primary != (0, 0):
            return (f"system {self.primary[0]} component {self.primary[1]} is the primary "
                    "controller")
        if kind == "angles":
            c = pointing(M.GIMBAL_MANAGER_FLAGS_YAW_LOCK, v["pitch"], v["yaw"], _NAN, _NAN,
                         current=self._current(now), now=now)
        elif kind == "location":
            c = roi_location(v["lat"], v["lon"], v["alt"], M.MAV_FRAME_GLOBAL, home=self.nav.home,
                             now=now)
        else:
            c = NEUTRAL
        self._set_control(c, now)
        self.count.statustexts.append(f"live page: target {kind}")
        return None

    # ------------------------------------------------------------------ messages
    def handle(self, msg, now: float) -> list:
        """Take one message (from any link); the messages to send in response."""
        out: list = []
        h = MESSAGE_HANDLERS.get(msg.get_type())
        if h is None:
            return out
        try:
            h(self, msg, now, out)
        except (ValueError, TypeError, ZeroDivisionError, OverflowError, IndexError) as e:
            # a malformed field (NaN where a number must be, a zero quaternion...)
            self.count.errors += 1
            if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and self._for_me(msg) and \
                    msg.target_component != 0:
                out.append(out_.ack(msg.command, FAILED, _sender(msg)))
                self._text(f"gimbal: rejected {msg.get_type()}: {e}", out)
        return out

    def _on_heartbeat(self, msg, now, out):
        s = _sender(msg)
        if s == self.nav.autopilot and now - self.nav.last_quat > 2.0 and \
                self.streams.intervals_asked < 3 and now - self.streams.intervals_time > 5.0:
            # ask the autopilot for ATTITUDE_QUATERNION at 100 Hz and positions at 10 Hz
            # (ArduPilot does not stream ATTITUDE_QUATERNION by default)
            self.streams.intervals_asked += 1
            self.streams.intervals_time = now
            for mid, us in ((31, 10_000), (33, 100_000)):
                out.append(out_.command_long(s, 511, mid, us))
        if s == self.device:
            self.dev.seen = now
            if self.dev.info is None and now - self.streams.info_requested > 2.0:
                self.streams.info_requested = now
                out.append(out_.command_long(self.device, 512, MSG_GIMBAL_DEVICE_INFORMATION))

    def _on_attitude(self, msg, now, out):
        if not self._from_vehicle(msg):
            return
        quat = msg.get_type() == "ATTITUDE_QUATERNION"
        if not quat and now - self.nav.last_quat < 1.0:
            return  # ATTITUDE_QUATERNION is flowing: that one is used
        ang, w, boot_s, C = read_attitude(msg)  # ValueError if not finite
        if quat:
            self.nav.last_quat = now
        v = self.vehicle
        if v.known:  # a running mean took a 100 ms pause for ~20 samples (bench_live)
            nav = self.nav
            iv = nav.arrival_intervals = (*nav.arrival_intervals[1 - INTERVALS_KEPT:],
                                          min(max(now - v.t_arrival, 0.0), 1.0))
            iv = sorted(iv)
            nav.sample_interval = 0.5 * (iv[(len(iv) - 1) // 2] + iv[len(iv) // 2])
        v.take(ang, w, boot_s, now, C)
        self.nav.attitude_source = msg.get_type()
        self.nav.ever_attitude = True
        if self.nav.attitude_lost:
            self.nav.attitude_lost = False
            self._text("gimbal: vehicle attitude received", out, M.MAV_SEVERITY_INFO)
        # the sample that makes a set-point due computes it: up to a quarter period early
        # (so an arrival jittering around the schedule never loses to the timer)
        if now >= self.streams.next["setpoint"] - 0.25 * self.params.period:
            self.sp.trigger = now
            out.extend(self._output(now))

    def _on_global_position(self, msg, now, out):
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if not (abs(lat) <= 90 and abs(lon) <= 180):
            raise ValueError("GLOBAL_POSITION_INT out of range")
        s = _sender(msg)
        pos = Position(lat, lon, alt, (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01), now)
        if not self._from_vehicle(msg):
            if s[0] != self._vehicle_cmd_target[0]:
                self.nav.others[s[0]] = pos  # another system (MAV_CMD_DO_SET_ROI_SYSID)
            return
        self.nav.position = pos
        if self.nav.home is None and now - self.streams.home_requested > 2.0:
            self.streams.home_requested = now
            out.append(self._request_home())

    def _request_home(self):
        return out_.command_long(self._vehicle_cmd_target, 512, MSG_HOME_POSITION)

    def _on_home(self, msg, now, out):
        if not self._from_vehicle(msg):
            return
        lat, lon = msg.latitude * 1e-7, msg.longitude * 1e-7
        if not (abs(lat) <= 90 and abs(lon) <= 180):
            raise ValueError("HOME_POSITION out of range")
        self.nav.home = (lat, lon, msg.altitude * 1e-3)

    def _on_autopilot_state(self, msg, now, out):
        if self._from_vehicle(msg):
            self.nav.autopilot_state_heard = now  # the autopilot sends its own: ours stops

    def _on_statustext(self, msg, now, out):
        if not self._from_vehicle(msg):
            return
        text = str(msg.text).rstrip("\0")
        ident = int(getattr(msg, "id", 0) or 0)
        texts = self.nav.texts
        if ident and texts and texts[-1][3] == ident and getattr(msg, "chunk_seq", 0):
            texts[-1][2] += text  # the next chunk of a long text (MAVLink 2's id, chunk_seq)
        else:
            texts.append([now, int(msg.severity), text, ident])

    def _on_device_information(self, msg, now, out):
        if not self._from_device(msg):
            return
        self.dev.info = msg
        self.dev.seen = now
        self.dev.caps = int(msg.cap_flags)
        lo, hi = msg.pitch_min, msg.pitch_max
        if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
            self.dev.pitch_limits = (lo, hi)
            self.dev.joint_limits = joint_limits(self.dev.pitch_limits)
        lo, hi = msg.yaw_min, msg.yaw_max
        if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
            self.dev.yaw_limits = (lo, hi)

    def _on_device_status(self, msg, now, out):
        if not self._from_device(msg):
            return
        self.dev.status = msg
        self.dev.status_time = self.dev.seen = now

    def _on_set_attitude(self, msg, now, out):
        self._message_control(msg, now, lambda cur: pointing_from_quat(
            msg.flags, tuple(msg.q), msg.angular_velocity_y, msg.angular_velocity_z,
            current=cur, now=now, source=_sender(msg)))

    def _on_set_pitchyaw(self, msg, now, out):
        self._message_control(msg, now, lambda cur: pointing(
            msg.flags, msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate, current=cur, now=now,
            source=_sender(msg)))

    def _message_control(self, msg, now, decode):
        """A GIMBAL_MANAGER_SET_* message for our device: its control, from a controller
        (refused ones are counted in ``denied``: messages get no ACK)."""
        if not (self._for_me(msg) and self._device_ok(msg.gimbal_device_id)):
            return
        try:
            if not may_command(self.ctl.controllers, _sender(msg)):
                raise Refused(DENIED, "not in control")
            self._set_control(decode(self._current(now)), now)
        except Refused:
            self.count.denied += 1

    def _on_command(self, msg, now, out):
        if not self._for_me(msg):
            return
        if msg.get_type() == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                 msg.param7)
            frame = None
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            frame = msg.frame
        req = _Request(msg, msg.command, p, frame, _sender(msg), msg.target_component == 0)
        result = self._run_command(req, now, out)
        if result is not None:
            out.insert(0, out_.ack(msg.command, result, req.sender))

    def _run_command(self, req, now, out):
        """The MAV_RESULT of one command (None: no ACK); a refusal said in a STATUSTEXT."""
        h = COMMAND_HANDLERS.get(req.command)
        if h is None:
            return None if req.broadcast else UNSUPPORTED
        try:
            return h(self, req, now, out)
        except Refused as r:
            self._text(f"gimbal: {r.reason}", out)
            if r.need_home:
                out.append(self._request_home())
            return r.result

    def mission_command(self, command: int, p: tuple, frame: int, now: float) -> tuple:
        """A mission item the autopilot executes (:mod:`steadyaim.live.mission`), run by the
        same handler as its COMMAND_INT form (``p``: params 1-4, x, y as in
        MISSION_ITEM_INT, z), from the autopilot; no ACK. (MAV_RESULT, messages to send)."""
        out: list = []
        req = _Request(None, command, tuple(p), frame, self._vehicle_cmd_target, False)
        return self._run_command(req, now, out), out

    # ------------------------------------------------------------------ commands
    def _device_param(self, req, index):
        """None when the command's gimbal device id is ours, else the result to send."""
        if self._device_ok(req.p[index]):
            return None
        if req.broadcast:
            return -1  # someone else's gimbal: not ours to answer
        raise Refused(FAILED, f"no gimbal device {req.p[index]:g}")

    def _cmd_request_message(self, req, now, out):
        mid = _int_or(req.p[0], -1)
        own = {MSG_GIMBAL_MANAGER_INFORMATION: self.information_message,
               MSG_GIMBAL_MANAGER_STATUS: self.status_message,
               MSG_MOUNT_STATUS: self.mount_status_message,
               MSG_HEARTBEAT: lambda now: out_.heartbeat(M.MAV_TYPE_ONBOARD_CONTROLLER)}
        if mid in own:
            out.append(own[mid](now))
            return ACCEPTED
        if mid in _DEVICE_MESSAGES:
            return self._relay_to_device(req, now, out)
        return None if req.broadcast else UNSUPPORTED

    def _relay_to_device(self, req, now, out):
        """Pass a request for the device's own messages on to the device (it answers)."""
        if now - self.dev.seen > 5.0:
            raise Refused(FAILED, "no gimbal device heard")
        out.append(out_.command_long(self.device, req.command, *req.p))
        return ACCEPTED

    def _cmd_set_message_interval(self, req, now, out):
        mid = _int_or(req.p[0], -1)
        us = req.p[1]
        if not (isinstance(us, (int, float)) and math.isfinite(us) and us >= -1):
            raise Refused(FAILED, "message interval must be -1, 0 or > 0 us")
        if mid in _DEVICE_MESSAGES:
            return self._relay_to_device(req, now, out)
        if mid not in DEFAULT_INTERVALS and mid != MSG_AUTOPILOT_STATE:
            return None if req.broadcast else UNSUPPORTED
        default = (1.0 / self.cfg.autopilot_state_rate if mid == MSG_AUTOPILOT_STATE
                   else DEFAULT_INTERVALS[mid])
        self.streams.intervals[mid] = None if us < 0 else (default if us == 0 else us * 1e-6)
        self.streams.next[mid] = now
        return ACCEPTED

    def _cmd_configure(self, req, now, out):
        if self._device_param(req, 6) is not None:
            return None
        self.ctl.controllers = configure(self.ctl.controllers, req.sender, *req.p[:4])
        out.append(self.status_message(now))  # the new control at once
        return ACCEPTED

    def _cmd_pitchyaw(self, req, now, out):
        if self._device_param(req, 6) is not None:
            return None
        if not may_command(self.ctl.controllers, req.sender):
            self.count.denied += 1
            return DENIED
        p = req.p
        c = pointing(p[4], p[0] * _D2R, p[1] * _D2R, p[2] * _D2R, p[3] * _D2R,
                     current=self._current(now), now=now, source=req.sender)
        self._set_control(c, now)
        return ACCEPTED

    def _roi_from(self, req, lat, lon, alt, now):
        if req.frame is None:  # COMMAND_LONG: degrees, MSL
            return roi_location(lat, lon, alt, M.MAV_FRAME_GLOBAL, home=self.nav.home, now=now,
                                source=req.sender)
        return roi_location(lat * 1e-7, lon * 1e-7, alt, req.frame, home=self.nav.home, now=now,
                            source=req.sender)

    def _cmd_roi_location(self, req, now, out):
        if self._device_param(req, 0) is not None:
            return None
        self._set_control(self._roi_from(req, req.p[4], req.p[5], req.p[6], now), now)
        return ACCEPTED

    def _cmd_roi_wpnext_offset(self, req, now, out):
        """MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET (196): the next waypoint of the autopilot's
        mission (:attr:`next_waypoint`, kept by :mod:`steadyaim.live.mission`), its line of
        sight offset by p5 pitch and p7 yaw (deg; p6 roll: no roll axis), as PX4 does."""
        if self._device_param(req, 0) is not None:
            return None
        if self.nav.next_waypoint is None:
            raise Refused(FAILED, "ROI next waypoint: no mission waypoint known")
        lat, lon, alt, frame = self.nav.next_waypoint
        c = self._roi_from(replace(req, frame=frame), lat, lon, alt, now)
        p5, p7 = (x if math.isfinite(x) else 0.0 for x in (req.p[4], req.p[6]))
        self._set_control(replace(c, pitch_offset=p5 * _D2R, yaw_offset=p7 * _D2R), now)
        return ACCEPTED

    def _cmd_roi_none(self, req, now, out):
        if self._device_param(req, 0) is not None:
            return None
        self._set_control(Control("neutral", t0=now, source=req.sender), now)
        return ACCEPTED

    def _cmd_roi_sysid(self, req, now, out):
        if self._device_param(req, 1) is not None:
            return None
        sysid = _int_or(req.p[0], -1)
        if not 1 <= sysid <= 255:
            raise Refused(FAILED, "ROI_SYSID needs a system id 1..255")
        self._set_control(Control("sysid", sysid=sysid, t0=now, source=req.sender), now)
        if sysid not in self.nav.others:
            self._text(f"gimbal: no position from system {sysid} yet", out, M.MAV_SEVERITY_INFO)
        return ACCEPTED

    def _cmd_set_roi(self, req, now, out):
        """MAV_CMD_DO_SET_ROI (201): MAV_ROI_NONE, or MAV_ROI_LOCATION at params 5-7 (an
        all-zero location clears the ROI, as ArduPilot reads it)."""
        mode = _int_or(req.p[0], -1)
        loc = req.p[4:7]
        if mode == M.MAV_ROI_NONE or (mode == M.MAV_ROI_LOCATION and
                                      all(x == 0 for x in loc)):
            self._set_control(Control("neutral", t0=now, source=req.sender), now)
            return ACCEPTED
        if mode == M.MAV_ROI_LOCATION:
            self._set_control(self._roi_from(req, *loc, now), now)
            return ACCEPTED
        raise Refused(UNSUPPORTED, f"ROI mode {req.p[0]:g} not supported (none, location)")

    def _cmd_mount_configure(self, req, now, out):
        """MAV_CMD_DO_MOUNT_CONFIGURE (204): the mount mode of param1, back to the last
        target of that kind (ArduPilot; the stabilise flags are not used: pitch is always
        from the horizon)."""
        mode = _int_or(req.p[0], -1)
        if mode == M.MAV_MOUNT_MODE_HOME_LOCATION:
            return self._cmd_mount_control(replace(req, p=(0,) * 6 + (mode,)), now, out)
        kind = {v: k for k, v in MOUNT_MODE.items()}.get(mode)
        if kind is None:
            raise Refused(UNSUPPORTED, f"mount mode {req.p[0]:g} not supported")
        c = self.ctl.remembered.get(kind)
        if c is None and kind in ("location", "sysid"):
            raise Refused(FAILED, f"no {kind} target set yet")
        if c is None:
            c = Control(kind, t0=now, source=req.sender) if kind != "pointing" else pointing(
                0, _NAN, _NAN, 0.0, 0.0, current=self._current(now), now=now, source=req.sender)
        self._set_control(c, now)
        return ACCEPTED

    def _cmd_mount_control(self, req, now, out):
        self._set_control(mount_control(req.p, home=self.nav.home, now=now, source=req.sender), now)
        return ACCEPTED

    # ------------------------------------------------------------------ output
    def information_message(self, now):
        d = self.dev
        lo, hi = max(d.pitch_limits[0], -math.pi / 2), min(d.pitch_limits[1], math.pi / 2)
        return out_.manager_information(self._boot_ms(now), d.caps, self.cfg.device_compid,
                                        (lo, hi), d.yaw_limits)

    def status_message(self, now):
        return out_.manager_status(self._boot_ms(now), self.flags, self.cfg.device_compid,
                                   self.ctl.controllers)

    def _reported(self):
        """(C_camera_from_geo, yaw frame, the vehicle's heading then) of the device's last
        GIMBAL_DEVICE_ATTITUDE_STATUS; None while there is none usable."""
        s = self.dev.status
        C_veh = self.vehicle.matrix_at(self.dev.status_time)
        frame = None if s is None else yaw_frame(s.flags)
        if frame is None or C_veh is None or not all(math.isfinite(x) for x in s.q) or \
                sum(x * x for x in s.q) < 1e-6:  # ArduPilot sends q = 0 before any gimbal
            return None
        return attitude_from_quat(s.q, check=False), frame, heading(C_veh)

    def reported_angles(self):
        """(pitch, roll, yaw relative to the vehicle) of the device's reported attitude, rad
        (NaN while nothing is reported)."""
        r = self._reported()
        if r is None:
            return _NAN, _NAN, _NAN
        yaw, pitch, roll = euler_from_matrix(r[0], check=False)
        yaw = yaw - r[2] if r[1] == "earth" else yaw
        return float(pitch), float(roll), math.remainder(float(yaw), 2 * math.pi)

    def mount_status_message(self, now):
        p, r, y = self.reported_angles()
        mode = NEUTRAL.mount_mode if self._lost_neutral() else self.ctl.control.mount_mode
        return out_.mount_status((0, 0), p, r, y, mode)

    def _output(self, now) -> list:
        """One GIMBAL_DEVICE_SET_ATTITUDE (and the next output time)."""
        nxt, period = self.streams.next, self.params.period
        nxt["setpoint"] = max(nxt["setpoint"] + period, now + 0.5 * period)
        C = self.vehicle.matrix_at(now, propagate=not self.nav.attitude_lost)
        if C is None:
            return []
        lost = self.nav.attitude_lost and self.nav.ever_attitude
        kind = "neutral" if self._lost_neutral() and self.ctl.control.kind != "retract" else \
            self.ctl.control.kind
        if lost and self.cfg.on_attitude_loss == "hold":
            q, flags = self.sp.q, self.sp.flags  # the last earth-frame set-point, unchanged
        elif kind in ("neutral", "retract"):
            q = (1.0, 0.0, 0.0, 0.0)  # forward, level, yaw in the vehicle frame
            flags = (M.GIMBAL_DEVICE_FLAGS_RETRACT if kind == "retract" else
                     M.GIMBAL_DEVICE_FLAGS_NEUTRAL) | M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
            self.sp.los = los_vector(heading(C), 0.0, check=False)
        else:
            los = wanted_los(self.ctl.control, now, C, self.nav.position, self.nav.others)
            if los is None:
                los = self.sp.los  # not computable (yet): hold the last line of sight
            if los is None:
                return []
            self.sp.los = los
            az, el = joint_setpoint(self.params.aimer, self.dev.joint_limits, C, los, self.sp.joint)
            self.sp.joint = (az, el)
            q = device_quaternion(az, el, C,
                                  self.params.L3 if self.cfg.setpoint == "camera" else None)
            flags = _SETPOINT_EARTH
        self.sp.q, self.sp.flags = q, flags
        self.count.setpoints_sent += 1
        return [out_.device_set_attitude(self.device, flags, q)]

    def autopilot_state_message(self, now):
        v = self.vehicle
        a = v.raw_angles  # the autopilot's attitude as received, not filtered
        q = quat_from_attitude(attitude_matrix(*(float(x) for x in a), check=False), check=False)
        pos = self.nav.position
        vel = pos.vel_ned if now - pos.t < 1.0 else (_NAN, _NAN, _NAN)
        return out_.autopilot_state(self.device, v.boot_s * 1e6, tuple(float(x) for x in q),
                                    (now - v.t_sample) * 1e6, vel, -float(v.rates[2]),
                                    not self.nav.attitude_lost)

    def update(self, now: float) -> list:
        """Everything due at ``now``: heartbeat, status, MOUNT_STATUS, set-point, autopilot
        state."""
        out: list = []
        v = self.vehicle
        if self.streams.t0 is None:
            self.streams.t0 = now
        if self.nav.ever_attitude and not self.nav.attitude_lost and \
                now - v.t_arrival > self.cfg.attitude_timeout:
            self.nav.attitude_lost = True
            what = "holding" if self.cfg.on_attitude_loss == "hold" else "neutral"
            self._text(f"gimbal: no vehicle attitude for {self.cfg.attitude_timeout:g} s, "
                       f"{what}", out)
        makers = {MSG_HEARTBEAT: lambda t: out_.heartbeat(M.MAV_TYPE_ONBOARD_CONTROLLER),
                  MSG_GIMBAL_MANAGER_STATUS: self.status_message,
                  MSG_MOUNT_STATUS: self.mount_status_message,
                  MSG_GIMBAL_MANAGER_INFORMATION: self.information_message}
        st = self.streams
        nxt = st.next
        for mid, make in makers.items():
            period = st.intervals.get(mid)
            if period is not None and now >= nxt[mid]:
                nxt[mid] = max(nxt[mid] + period, now + 0.5 * period)
                out.append(make(now))
        aps_period = st.intervals.get(MSG_AUTOPILOT_STATE, 1.0 / self.cfg.autopilot_state_rate)
        if aps_period is not None and now >= nxt[MSG_AUTOPILOT_STATE] and v.known:
            nxt[MSG_AUTOPILOT_STATE] = max(nxt[MSG_AUTOPILOT_STATE] + aps_period,
                                           now + 0.5 * aps_period)
            if now - self.nav.autopilot_state_heard > 1.0:  # the autopilot does not send its own
                out.append(self.autopilot_state_message(now))
        if now >= self._timer_out(now):
            out.extend(self._output(now))
        return out

    def _timer_out(self, now: float) -> float:
        """When the timer emits a set-point. While attitude streams at least as fast as the
        set-point rate, the samples drive the output and the timer only stands in for a
        missing one (1.5 sample intervals late); while it streams slower, the timer runs
        at the rate, a little late so that a sample arriving on time triggers it."""
        due, period = self.streams.next["setpoint"], self.params.period
        if now - self.vehicle.t_arrival >= 0.1:
            return due
        si = self.nav.sample_interval
        if si <= 1.05 * period:
            return due + 1.5 * si
        return due + min(0.5 * period, 0.005)

    def next_deadline(self, now: float = 0.0) -> float:
        """Earliest time :meth:`update` has something to do."""
        st = self.streams
        ts = [self._timer_out(now)]
        ts += [st.next[k] for k, p in st.intervals.items() if p is not None]
        if self.vehicle.known and st.intervals.get(MSG_AUTOPILOT_STATE, 1.0) is not None:
            ts.append(st.next[MSG_AUTOPILOT_STATE])
        return min(ts)

    @property
    def attitude_delay(self) -> float:
        """Age of the attitude in use when it was last taken (s; NaN before any)."""
        v = self.vehicle
        return v.t_arrival - v.t_sample if v.known else _NAN

    def boresight(self):
        """The device's reported boresight (unit, ENU: earth frame) from its last
        GIMBAL_DEVICE_ATTITUDE_STATUS, the vehicle frame's yaw turned by the heading then;
        None while there is none usable."""
        r = self._reported()
        if r is None:
            return None
        b = r[0][1]  # the camera's forward axis y, ENU
        if r[1] == "vehicle":  # yaw relative to the vehicle: rotate by the heading
            c, sn = math.cos(r[2]), math.sin(r[2])
            b = np.array([c * b[0] + sn * b[1], -sn * b[0] + c * b[1], b[2]])
        return b

    def _off_boresight(self, los) -> float:
        """Angle (rad) between ``los`` (ENU unit vector) and :meth:`boresight` (NaN)."""
        b = self.boresight()
        if b is None or los is None:
            return _NAN
        return math.acos(float(np.clip(np.dot(b, los), -1.0, 1.0)))

    def pointing_error(self) -> float:
        """Angle (rad) between the wanted LOS and the device's reported boresight (NaN)."""
        return self._off_boresight(self.sp.los)

    def target_los(self, t: float):
        """The unit ENU line of sight at ``t`` from the vehicle to the target of the control
        in force: a location's or another system's position (without the ROI offsets,
        :func:`~steadyaim.live.pointing.wanted_los` extrapolating both positions), or the
        commanded direction of angles; None for neutral and retract or while unknown."""
        c = self.ctl.control
        C = self.vehicle.matrix_at(t)
        if C is None or c.kind not in ("pointing", "location", "sysid"):
            return None
        if c.pitch_offset or c.yaw_offset:
            c = replace(c, pitch_offset=0.0, yaw_offset=0.0)
        return wanted_los(c, t, C, self.nav.position, self.nav.others)

    def target_error(self) -> float:
        """Angle (rad) between the device's reported boresight and :meth:`target_los` at the
        time of that report (NaN without a target or a report)."""
        return self._off_boresight(self.target_los(self.dev.status_time))

    def pilot_view(self, now: float) -> dict:
        """What the live page draws for the pilot (degrees, metres): the vehicle's attitude as
        the autopilot sent it, the error of the reported boresight against the target, the top
        view (ENU from home, else from the vehicle) and the autopilot's last STATUSTEXTs."""
        import pymap3d

        a = self.vehicle.raw_angles  # yaw (azimuth of the nose), pitch, roll
        err = self.target_error()
        v = self.position
        origin = self.home if self.home else ((v.lat, v.lon, v.alt) if v.known else None)

        def enu(p):
            if origin is None or p is None or not all(map(math.isfinite, p)):
                return None
            return [float(x) for x in pymap3d.geodetic2enu(*p, *origin)]

        b = self.boresight()
        return {
            "vehicle_attitude_deg": None if a is None else {
                "heading": math.degrees(a[0]) % 360.0, "pitch": math.degrees(a[1]),
                "roll": math.degrees(a[2]), "time_boot_ms": round(self.vehicle.boot_s * 1e3, 3)},
            "target_error_deg": math.degrees(err) if math.isfinite(err) else None,
            "top_view": {
                "origin": None if origin is None else ("home" if self.home else "vehicle"),
                "vehicle_enu_m": enu((v.lat, v.lon, v.alt)),
                "target_enu_m": enu(self.target_point()),
                "boresight_deg": None if b is None else {
                    "azimuth": math.degrees(math.atan2(b[0], b[1])) % 360.0,
                    "elevation": math.degrees(math.asin(max(-1.0, min(1.0, float(b[2])))))}},
            "autopilot_statustext": [
                {"age_s": now - t, "severity": sev, "level": _SEVERITY.get(sev, str(sev)),
                 "text": text} for t, sev, text, _ in self.nav.texts],
        }

    def target_point(self) -> tuple | None:
        """(lat, lon deg, alt m MSL) of the control's target point: a location, or the
        other system's last position; None for the other kinds or while unknown."""
        c = self.ctl.control
        if c.kind == "location":
            return (c.lat, c.lon, c.alt)
        o = self.nav.others.get(c.sysid) if c.kind == "sysid" else None
        return None if o is None else (o.lat, o.lon, o.alt)


#: The manager's message handlers, by message type (explicit: nothing is found by name).
MESSAGE_HANDLERS = {
    "HEARTBEAT": GimbalManager._on_heartbeat,
    "ATTITUDE_QUATERNION": GimbalManager._on_attitude,
    "ATTITUDE": GimbalManager._on_attitude,
    "GLOBAL_POSITION_INT": GimbalManager._on_global_position,
    "HOME_POSITION": GimbalManager._on_home,
    "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE": GimbalManager._on_autopilot_state,
    "STATUSTEXT": GimbalManager._on_statustext,
    "GIMBAL_DEVICE_INFORMATION": GimbalManager._on_device_information,
    "GIMBAL_DEVICE_ATTITUDE_STATUS": GimbalManager._on_device_status,
    "GIMBAL_MANAGER_SET_ATTITUDE": GimbalManager._on_set_attitude,
    "GIMBAL_MANAGER_SET_PITCHYAW": GimbalManager._on_set_pitchyaw,
    "COMMAND_LONG": GimbalManager._on_command,
    "COMMAND_INT": GimbalManager._on_command,
}
#: The message types :meth:`GimbalManager.handle` acts on (the service hands it no others).
GimbalManager.HANDLED_TYPES = frozenset(MESSAGE_HANDLERS)

#: The manager's command handlers, by MAV_CMD (each returns the MAV_RESULT, None for no
#: ACK, or raises :class:`~steadyaim.live.inputs.Refused`).
COMMAND_HANDLERS = {
    M.MAV_CMD_REQUEST_MESSAGE: GimbalManager._cmd_request_message,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: GimbalManager._cmd_set_message_interval,
    M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: GimbalManager._cmd_configure,
    M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: GimbalManager._cmd_pitchyaw,
    M.MAV_CMD_DO_SET_ROI_LOCATION: GimbalManager._cmd_roi_location,
    M.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET: GimbalManager._cmd_roi_wpnext_offset,
    M.MAV_CMD_DO_SET_ROI_NONE: GimbalManager._cmd_roi_none,
    M.MAV_CMD_DO_SET_ROI_SYSID: GimbalManager._cmd_roi_sysid,
    M.MAV_CMD_DO_SET_ROI: GimbalManager._cmd_set_roi,
    M.MAV_CMD_DO_MOUNT_CONFIGURE: GimbalManager._cmd_mount_configure,
    M.MAV_CMD_DO_MOUNT_CONTROL: GimbalManager._cmd_mount_control,
}
