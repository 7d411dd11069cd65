"""Live operation: ``steadyaim serve``, a MAVLink Gimbal Protocol v2 gimbal manager.

Modules
-------
manager
    :class:`GimbalManager`: the I/O-free gimbal-manager state machine (``handle(msg, now)``
    and ``update(now)`` return the messages to send), built from
inputs
    every pointing message or command -> one immutable :class:`Control`;
arbitration
    primary and secondary control;
pointing
    vehicle state + control -> joint set-point (pure functions);
outputs
    the messages sent, and :func:`~steadyaim.live.outputs.pack_next` (sequence numbers);
attitude
    the vehicle attitude at its own time stamp, shared by the manager and the device.
mission
    :class:`~steadyaim.live.mission.MissionFollower`: the autopilot's mission downloaded
    and its ROI items applied by the manager.
device
    :class:`SimGimbalDevice`: ``--gimbal sim``, a MAVLink gimbal device running the
    two-joint servo plant at 1 kHz.
gimbal
    :class:`DeviceLink`: that device alone on a link (``steadyaim gimbal --link URL``).
vehicle
    :class:`VehiclePlayer`: a flight log or a simulated flight played as a MAVLink vehicle
    (``steadyaim replay LOG --mavlink URL``, ``steadyaim simulate SCENARIO --mavlink URL``).
service
    :class:`Service`: the select() loop tying links, router and components together.

See ``docs/live.md``.
"""

from __future__ import annotations

from .device import SimGimbalDevice
from .inputs import Control
from .manager import GimbalManager, ManagerConfig
from .service import Service, ServiceConfig

__all__ = ["GimbalManager", "ManagerConfig", "Control", "SimGimbalDevice", "Service",
           "ServiceConfig"]
