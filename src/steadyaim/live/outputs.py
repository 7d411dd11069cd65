"""Outputs: the messages the manager and the simulated device send (built, not packed).

Every builder is a pure function of its arguments; :func:`pack_next` packs a message with
an encoder and advances that encoder's sequence number (pymavlink's ``pack()`` does not:
only its ``send()`` increments ``seq``), so each sending component's frames count up on
every link they are packed for.
"""

from __future__ import annotations

import math

from ..io.mavlink.codec import mavlink2 as M

__all__ = ["pack_next", "ack", "statustext", "heartbeat", "manager_information",
           "manager_status", "mount_status", "device_set_attitude", "autopilot_state",
           "command_long", "manager_caps", "DEFAULT_DEVICE_CAPS"]

_NAN = float("nan")

#: Device capabilities assumed until GIMBAL_DEVICE_INFORMATION arrives: the two axes.
DEFAULT_DEVICE_CAPS = (M.GIMBAL_DEVICE_CAP_FLAGS_HAS_NEUTRAL
                       | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS
                       | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_LOCK
                       | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_AXIS
                       | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_LOCK)

#: GIMBAL_MANAGER_CAP_FLAGS bits that mirror the GIMBAL_DEVICE_CAP_FLAGS bits (1..2048)
_DEVICE_BITS = 0xFFF


def pack_next(msg, encoder) -> bytes:
    """Pack ``msg`` as ``encoder``'s component with its current sequence number, then
    advance it (mod 256); the frame."""
    buf = bytes(msg.pack(encoder, force_mavlink1=False))
    encoder.seq = (encoder.seq + 1) % 256
    return buf


def ack(command, result, to):
    return M.MAVLink_command_ack_message(int(command), int(result), 0, 0, to[0], to[1])


def statustext(text: str, severity=M.MAV_SEVERITY_WARNING):
    return M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0)


def heartbeat(mav_type):
    return M.MAVLink_heartbeat_message(mav_type, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                       M.MAV_STATE_ACTIVE, 3)


def command_long(target, command, *params):
    p = list(params) + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(target[0], target[1], command, 0, *p)


def manager_caps(device_caps: int) -> int:
    """GIMBAL_MANAGER_CAP_FLAGS: the device's own capabilities (as PX4 copies them) plus
    pointing at a global location, which the manager does itself."""
    return (int(device_caps) & _DEVICE_BITS) | M.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL


def manager_information(boot_ms, device_caps, device_id, pitch_limits, yaw_limits):
    return M.MAVLink_gimbal_manager_information_message(
        boot_ms, manager_caps(device_caps), device_id, 0.0, 0.0, pitch_limits[0],
        pitch_limits[1], yaw_limits[0], yaw_limits[1])


def manager_status(boot_ms, flags, device_id, controllers):
    p, s = controllers.primary, controllers.secondary
    return M.MAVLink_gimbal_manager_status_message(boot_ms, flags, device_id, p[0], p[1],
                                                   s[0], s[1])


def mount_status(target, pitch, roll, yaw, mount_mode):
    """MOUNT_STATUS (ardupilotmega 158) as ArduPilot fills it: pointing_a pitch,
    pointing_b roll, pointing_c yaw relative to the vehicle, centidegrees."""
    def cdeg(a):
        return int(round(math.degrees(a) * 100)) if math.isfinite(a) else 0

    return M.MAVLink_mount_status_message(target[0], target[1], cdeg(pitch), cdeg(roll),
                                          cdeg(yaw), mount_mode)


def device_set_attitude(target, flags, q, rates=(_NAN, _NAN, _NAN)):
    return M.MAVLink_gimbal_device_set_attitude_message(target[0], target[1], flags, q, *rates)


def autopilot_state(target, boot_us, q, delay_us, vel_ned, yaw_rate_ned, attitude_ok):
    """AUTOPILOT_STATE_FOR_GIMBAL_DEVICE with the spec's meanings: the autopilot's attitude
    as received, its own boot-time stamp; NED velocity NaN when unknown (estimator flags
    say which outputs are valid); no yaw intent known (feed-forward NaN); measured yaw rate
    (1e-5 for a measured zero, 0 when unknown)."""
    vn, ve, vd = vel_ned
    status = M.ESTIMATOR_ATTITUDE if attitude_ok else 0
    if math.isfinite(vn + ve + vd):
        status |= M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT
    if not math.isfinite(yaw_rate_ned):
        wz = 0.0
    else:
        wz = yaw_rate_ned if yaw_rate_ned != 0.0 else 1e-5
    return M.MAVLink_autopilot_state_for_gimbal_device_message(
        target[0], target[1], int(boot_us), q, int(min(max(delay_us, 0), 2**32 - 1)), vn, ve,
        vd, 0, _NAN, status, M.MAV_LANDED_STATE_UNDEFINED, wz)
