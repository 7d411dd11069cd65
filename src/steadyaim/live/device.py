"""``--gimbal sim``: a simulated MAVLink gimbal device running steadyaim's servo plant.

:class:`SimGimbalDevice` is I/O-free like the manager: :meth:`~SimGimbalDevice.handle`
takes messages, :meth:`~SimGimbalDevice.update` advances the two-joint plant
(:class:`steadyaim.control.GimbalPlant`) with the cascaded controller
(:mod:`steadyaim.control.controller`) at 1 kHz up to the given time and returns what is due.

The device is a turntable with encoders and no camera IMU: it learns the vehicle's
attitude from the autopilot's ATTITUDE_QUATERNION (or the manager's
AUTOPILOT_STATE_FOR_GIMBAL_DEVICE when those are not heard), propagated with the body
rates, and turns an earth-frame GIMBAL_DEVICE_SET_ATTITUDE into joint references with
eqs. 14-19 and the installation it *assumes* (a perfect one by default), while it sits
on its *true* installation ``L3`` (the plant's base rates, the reported attitude). It
reports the camera attitude its true joints give, ``Lx(q_el) Lz(q_az) L3 C_body_from_geo``
(what a camera IMU would measure), as GIMBAL_DEVICE_ATTITUDE_STATUS (earth frame, flag
YAW_IN_EARTH_FRAME) at 50 Hz, and answers GIMBAL_DEVICE_INFORMATION requests.

With ``assumed_mount`` equal to ``mount`` the device knows its true installation, as a
device stabilising its camera with its own IMU does (``steadyaim gimbal``). It also takes
what ArduPilot's driver (``MNT1_TYPE 6``) sends: Euler-angle set-points whose flags are 0
or ROLL_LOCK|PITCH_LOCK|YAW_LOCK (pitch is always held from the horizon: the device has no
pitch follow), rate set-points (``q`` NaN), the RETRACT + zero-attitude pair it sends each
cycle (a set-point without RETRACT within :data:`RETRACT_HOLD` s of a RETRACT is not
taken), and ``report_frame="vehicle"`` reports the yaw relative to the vehicle, which is
how ArduPilot reads every device's quaternion. ``sysid=None``: the system id of the first
autopilot HEARTBEAT heard (nothing is sent before). See docs/live.md.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.controller import N_CTRL_OUT, N_CTRL_STATE, ControllerParams, control_step
from ..control.plant import GimbalParams, GimbalPlant
from ..geometry.aiming import Aimer, los_vector
from ..geometry.rotations import (
    Lx,
    Lz,
    attitude_from_quat,
    attitude_matrix,
    euler_from_matrix,
    quat_from_attitude,
)
from ..io.mavlink.codec import mavlink2 as M
from . import outputs as out_
from .attitude import VehicleAttitude, read_attitude
from .inputs import RATE_TIMEOUT, yaw_frame
from .pointing import heading

__all__ = ["SimGimbalDevice", "RETRACT_HOLD"]

#: After a RETRACT set-point, set-points without RETRACT are not taken for this long (s):
#: ArduPilot sends RETRACT and a zero attitude in every 20 ms cycle while retracted.
RETRACT_HOLD = 0.1

_NAN = float("nan")
#: Two joints (azimuth, pitch); pitch is always from the horizon (no pitch follow); yaw in
#: the earth or the vehicle frame; no roll axis.
_CAPS = (
    M.GIMBAL_DEVICE_CAP_FLAGS_HAS_NEUTRAL | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_RETRACT
    | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_LOCK
    | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_AXIS | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_FOLLOW
    | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_LOCK | M.GIMBAL_DEVICE_CAP_FLAGS_SUPPORTS_INFINITE_YAW
    | M.GIMBAL_DEVICE_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME
)
_STOP = M.GIMBAL_DEVICE_FLAGS_NEUTRAL | M.GIMBAL_DEVICE_FLAGS_RETRACT
MSG_GIMBAL_DEVICE_INFORMATION = 283
MSG_GIMBAL_DEVICE_ATTITUDE_STATUS = 285


class SimGimbalDevice:
    """Simulated gimbal device (see the module docstring).

    Parameters
    ----------
    sysid, compid : int
        MAVLink ids (the vehicle's system id, MAV_COMP_ID_GIMBAL = 154); ``sysid`` None:
        the first autopilot HEARTBEAT's (the device is silent until then).
    mount : tuple or ndarray
        The device's true installation ``C_turntable_from_body`` (angles rad, or matrix):
        the physics, and the reported camera attitude (as a camera IMU would measure it).
    assumed_mount : tuple or ndarray or None
        The installation the device assumes when it turns an earth-frame set-point into
        joint angles (None: a perfect one, like an uncalibrated turntable).
    gimbal : GimbalParams
    controller : ControllerParams
    dt : float
        Control and plant period, s (1 ms).
    status_rate : float
        GIMBAL_DEVICE_ATTITUDE_STATUS rate, Hz (MAV_CMD_SET_MESSAGE_INTERVAL changes it).
    report_frame : {"earth", "vehicle"}
        The yaw frame of the reported attitude (flag YAW_IN_EARTH_FRAME or
        YAW_IN_VEHICLE_FRAME; ``delta_yaw`` is the vehicle's heading either way).
    """

    def __init__(self, sysid: int | None = 1, compid: int = 154, *, mount=(0.0, 0.0, 0.0),
                 mount_sequence: str = "zxy", gimbal: GimbalParams | None = None,
                 controller: ControllerParams | None = None, dt: float = 1e-3,
                 status_rate: float = 50.0, assumed_mount=None, report_frame: str = "earth"):
        if report_frame not in ("earth", "vehicle"):
            raise ValueError(f"report_frame must be earth or vehicle; got {report_frame!r}")
        self.report_frame = report_frame
        self.sysid = sysid
        self.compid = compid
        self.params = gimbal or GimbalParams()
        self.plant = GimbalPlant(self.params)
        self.ctrl = controller or ControllerParams()
        self._coef = self.ctrl.coefficients(self.params, dt)
        self._cst = np.zeros(N_CTRL_STATE)
        self._cout = np.zeros(N_CTRL_OUT)
        # the device maps set-points to joints with the installation it assumes (none by
        # default: an uncalibrated turntable); the physics uses the true one
        self.aimer = Aimer((0.0, 0.0, 0.0) if assumed_mount is None else assumed_mount,
                           sequence=mount_sequence)
        self.L3_assumed = self.aimer.C_turntable_from_body
        self.L3 = Aimer(mount, sequence=mount_sequence).C_turntable_from_body
        self.dt = dt
        self._default_status_period = 1.0 / status_rate
        self._status_period: float | None = self._default_status_period
        self.t: float | None = None  # plant time (local clock)
        self._next_status = 0.0
        self._next_hb = 0.0
        self._t0: float | None = None
        self.vehicle = VehicleAttitude("none")  # vehicle truth as heard
        self._last_quat = -1e9
        # set-point
        self.q_target: tuple | None = None
        self.flags_target = M.GIMBAL_DEVICE_FLAGS_NEUTRAL
        #: rate set-point: [pitch, yaw, pitch rate, yaw rate, frame, time of the last one]
        self.rate_target: list | None = None
        self._retract_time = -math.inf
        self.steps = 0

    # -------------------------------------------------------------- messages
    #: The message types :meth:`handle` acts on (the service hands it no others).
    HANDLED_TYPES = frozenset({"HEARTBEAT", "ATTITUDE_QUATERNION",
                               "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE", "GIMBAL_DEVICE_SET_ATTITUDE",
                               "COMMAND_LONG"})

    def handle(self, msg, now: float) -> list:
        out: list = []
        t = msg.get_type()
        if t not in self.HANDLED_TYPES:
            return out
        hdr = msg._header
        if self.sysid is None:
            if t == "HEARTBEAT" and hdr.srcComponent == 1 and \
                    msg.autopilot != M.MAV_AUTOPILOT_INVALID:
                self.sysid = hdr.srcSystem
            else:
                return out
        own_system = hdr.srcSystem == self.sysid
        try:
            if t == "ATTITUDE_QUATERNION" and own_system and hdr.srcComponent == 1:
                ang, w, boot_s, C = read_attitude(msg)
                self.vehicle.take(ang, w, boot_s, now, C)
                self._last_quat = now
            elif t == "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE" and own_system and \
                    now - self._last_quat > 1.0 and msg.target_component in (0, self.compid):
                if all(math.isfinite(x) for x in msg.q):
                    C = attitude_from_quat(msg.q, check=False)
                    wz = msg.angular_velocity_z
                    w = (0.0, 0.0, -wz if math.isfinite(wz) else 0.0)
                    self.vehicle.take(np.array(euler_from_matrix(C, check=False)), w,
                                      msg.time_boot_us * 1e-6, now)
            elif t == "GIMBAL_DEVICE_SET_ATTITUDE" and own_system and \
                    msg.target_component in (0, self.compid) and \
                    msg.target_system in (0, self.sysid):
                self._set_attitude(msg, now)
            elif t == "COMMAND_LONG" and msg.target_system in (0, self.sysid) and \
                    msg.target_component == self.compid:
                out.extend(self._command(msg, now))
        except (ValueError, TypeError, OverflowError):
            pass  # a malformed field: ignore the message
        return out

    def _set_attitude(self, msg, now):
        q = tuple(msg.q)
        f = msg.flags
        if f & M.GIMBAL_DEVICE_FLAGS_RETRACT:
            self._retract_time = now
        elif now - self._retract_time < RETRACT_HOLD:
            return  # ArduPilot's zero attitude sent with each RETRACT
        frame = yaw_frame(f)
        if f & _STOP:
            self.flags_target = f
            self.rate_target = None
        elif frame is None:
            return
        elif all(math.isfinite(x) for x in q):
            if sum(x * x for x in q) > 0.5:
                self.q_target = q
                self.flags_target = f
                self.rate_target = None
        elif all(math.isnan(x) for x in q):
            wy, wz = msg.angular_velocity_y, msg.angular_velocity_z
            if not (math.isfinite(wy) or math.isfinite(wz)):
                return
            r = self.rate_target
            if r is None or r[4] != frame:
                el, az = self._pointing(frame)
                r = self.rate_target = [el, az, 0.0, 0.0, frame, now]
            r[2] = wy if math.isfinite(wy) else 0.0
            r[3] = wz if math.isfinite(wz) else 0.0
            r[5] = now
            self.flags_target = f

    def _pointing(self, frame):
        """(pitch, yaw) of the boresight now (yaw in ``frame``); level ahead before any."""
        if self.t is None or not self.vehicle.known:
            return 0.0, 0.0
        C = self.vehicle.matrix_at(self.t)
        b = self.camera_attitude(self.t)[1]
        az = math.atan2(b[0], b[1]) - (heading(C) if frame == "vehicle" else 0.0)
        return math.atan2(b[2], math.hypot(b[0], b[1])), az

    def _command(self, msg, now):
        hdr = msg._header
        to = (hdr.srcSystem, hdr.srcComponent)
        mid = int(msg.param1) if math.isfinite(msg.param1) else -1
        if msg.command == M.MAV_CMD_REQUEST_MESSAGE and mid == MSG_GIMBAL_DEVICE_INFORMATION:
            return [out_.ack(msg.command, M.MAV_RESULT_ACCEPTED, to), self.information_message(now)]
        if msg.command == M.MAV_CMD_REQUEST_MESSAGE and mid == MSG_GIMBAL_DEVICE_ATTITUDE_STATUS:
            if not self.vehicle.known:  # no attitude to report yet
                return [out_.ack(msg.command, M.MAV_RESULT_FAILED, to)]
            return [out_.ack(msg.command, M.MAV_RESULT_ACCEPTED, to), self.status_message(now)]
        if msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and \
                mid == MSG_GIMBAL_DEVICE_ATTITUDE_STATUS and math.isfinite(msg.param2) and \
                msg.param2 >= -1:
            us = msg.param2
            self._status_period = (None if us < 0 else self._default_status_period if us == 0
                                   else max(us * 1e-6, self.dt))
            self._next_status = now
            return [out_.ack(msg.command, M.MAV_RESULT_ACCEPTED, to)]
        return [out_.ack(msg.command, M.MAV_RESULT_UNSUPPORTED, to)]

    def information_message(self, now):
        p = self.params.pitch
        return M.MAVLink_gimbal_device_information_message(
            self._boot_ms(now), b"steadyaim", b"sim two-joint", b"", 1, 1, 0, _CAPS, 0,
            0.0, 0.0, p.angle_min, p.angle_max, -math.pi, math.pi, 0)

    def _boot_ms(self, now):
        if self._t0 is None:
            self._t0 = now
        return int((now - self._t0) * 1000) & 0xFFFFFFFF

    # -------------------------------------------------------------- simulation
    def _reference(self, C):
        """Joint reference (az, el, singular) for the current set-point."""
        f = self.flags_target
        r = self.rate_target
        if f & M.GIMBAL_DEVICE_FLAGS_RETRACT:
            return 0.0, 0.0, False  # stowed: the joints at zero, not stabilised
        if f & M.GIMBAL_DEVICE_FLAGS_NEUTRAL or (self.q_target is None and r is None):
            el, az, vehicle = 0.0, 0.0, True  # level, straight ahead
        elif r is not None:
            el, az, vehicle = r[0], r[1], r[4] == "vehicle"
        else:
            b = attitude_from_quat(self.q_target, check=False)[1]  # forward axis y, ENU
            if yaw_frame(f) != "vehicle":
                return self.aimer.step_vector(C, b)
            el, az, vehicle = math.atan2(b[2], math.hypot(b[0], b[1])), math.atan2(b[0], b[1]), True
        if vehicle:
            az += heading(C)
        return self.aimer.step_vector(C, los_vector(az, el, check=False))

    def _turn(self, dt):
        """Integrate a rate set-point over ``dt`` (pitch within the joint's range)."""
        r = self.rate_target
        if self.t - r[5] > RATE_TIMEOUT:
            r[2] = r[3] = 0.0  # not refreshed: stop where it is
        p = self.params.pitch
        r[0] = min(max(r[0] + r[2] * dt, max(p.angle_min, -math.pi / 2)),
                   min(p.angle_max, math.pi / 2))
        r[1] = math.remainder(r[1] + r[3] * dt, 2 * math.pi)

    def update(self, now: float) -> list:
        out: list = []
        if self._t0 is None:
            self._t0 = now
        if self.sysid is None:
            return out  # no autopilot heard yet: no system id to send with
        if now >= self._next_hb:
            self._next_hb = max(self._next_hb + 1.0, now + 0.5)
            out.append(out_.heartbeat(M.MAV_TYPE_GIMBAL))
        if not self.vehicle.known:
            self.t = now
            return out
        if self.t is None or now - self.t > 1.0:
            # start, or a stall of over a second: do not replay it (shorter ones are caught
            # up step by step, so a busy machine slows the simulation's output, not its time)
            self.t = now - self.dt
        dt = self.dt
        while self.t + dt <= now:
            self.t += dt
            if self.rate_target is not None:
                self._turn(dt)
            C = self.vehicle.matrix_at(self.t)
            a, e, sing = self._reference(C)
            wv = self.vehicle.rates
            w_ff = self.L3_assumed @ wv  # what the device believes (its gyro feed-forward)
            enc = self.plant.encoders()
            control_step(self._coef, self._cst, a, e, bool(sing), float(enc[0]),
                         float(enc[1]), float(w_ff[0]), float(w_ff[1]), float(w_ff[2]),
                         self.ctrl.rate_feedforward, dt, self._cout)
            self.plant.advance(self._cout[4:6], self.L3 @ wv, dt)  # the true base rate
            self.steps += 1
        if self._status_period is not None and now >= self._next_status:
            self._next_status = max(self._next_status + self._status_period,
                                    now + 0.5 * self._status_period)
            out.append(self.status_message(now))
        return out

    def camera_attitude(self, t=None):
        """``C_camera_from_geo`` (camera x right, y boresight, z up) of the true joints."""
        C = self.vehicle.matrix_at(self.t if t is None else t)
        q = self.plant.q
        return Lx(q[1], check=False) @ Lz(q[0], check=False) @ self.L3 @ C

    def status_message(self, now):
        t = now if self.t is None else self.t  # the plant's time (now before it ran)
        C_cam = self.camera_attitude(t)
        q = quat_from_attitude(C_cam, check=False)
        # q is the camera's attitude in the earth frame; pitch is held from the horizon, roll
        # is not controlled (two joints: no ROLL_LOCK), yaw locked as commanded
        f = self.flags_target & _STOP
        if (self.q_target is not None or self.rate_target is not None) and not f and \
                yaw_frame(self.flags_target) == "earth":
            f |= M.GIMBAL_DEVICE_FLAGS_YAW_LOCK
        f |= M.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
        hdg = heading(self.vehicle.matrix_at(t))
        if self.report_frame == "vehicle":  # q_earth = q_delta_yaw * q_vehicle
            yaw, pitch, roll = euler_from_matrix(C_cam, check=False)
            q = quat_from_attitude(attitude_matrix(yaw - hdg, pitch, roll, check=False),
                                   check=False)
            f |= M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        else:
            f |= M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
        return M.MAVLink_gimbal_device_attitude_status_message(
            0, 0, self._boot_ms(now), f, q, _NAN, _NAN, _NAN, 0, hdg, _NAN, 0)
