"""``steadyaim gimbal``: the simulated gimbal device alone on a MAVLink link.

The same :class:`~steadyaim.live.device.SimGimbalDevice` that ``serve --gimbal sim`` runs
in process, here as its own component on a link to whichever gimbal manager drives it
(ArduPilot's ``MNT1_TYPE 6``, PX4's gimbal module, ``steadyaim serve --gimbal URL``):
one thread, one ``select()`` on the link, the plant stepped at 1 kHz.
"""

from __future__ import annotations

import time

from ..io.mavlink import Link
from ..io.mavlink.codec import new_encoder
from ..io.mavlink.link import wait_readable
from .device import SimGimbalDevice
from .outputs import pack_next

__all__ = ["DeviceLink"]


class DeviceLink:
    """A :class:`SimGimbalDevice` on a :class:`~steadyaim.io.mavlink.Link` (``run`` serves).

    The encoder is made once the device knows its system id (given, or the first autopilot
    HEARTBEAT's), so every frame carries it and counts its own sequence numbers up.
    """

    def __init__(self, url: str, device: SimGimbalDevice, *, key: bytes | None = None):
        self.device = device
        self.link = Link(url, "link", key=key, link_id=1)
        self._key = key
        self._enc = None
        self.stop = False
        self.received = 0
        self.sent = 0

    def _send(self, msgs) -> None:
        d = self.device
        if not msgs or d.sysid is None:
            return
        if self._enc is None:
            self._enc = new_encoder(d.sysid, d.compid, key=self._key, link_id=1)
        for m in msgs:
            self.link.send(pack_next(m, self._enc))
            self.sent += 1

    def step(self, timeout: float) -> None:
        """Wait at most ``timeout`` s for the link, take what came, run the plant."""
        wait_readable([self.link], timeout)
        now = time.monotonic()
        for m in self.link.read():
            self.received += 1
            self._send(self.device.handle(m, now))
        self._send(self.device.update(time.monotonic()))

    def run(self, duration: float | None = None) -> None:
        """Serve until :attr:`stop` is set or ``duration`` s passed; the link is closed."""
        end = None if duration is None else time.monotonic() + duration
        try:
            while not self.stop and (end is None or time.monotonic() < end):
                self.step(self.device.dt)
        finally:
            self.link.close()
