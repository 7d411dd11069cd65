"""The MAVLink 2 dialect module and encoders (one :class:`MAVLink` object per component)."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .signing import signing_timestamp

__all__ = ["mavlink2", "new_encoder", "pack"]


class _ClockSigning(mavlink2.MAVLinkSigning):
    """pymavlink's signing state with the outgoing time stamp read from the clock.

    pymavlink signs with ``signing.timestamp`` and then adds one, so a time stamp set at
    start-up lags the clock by the uptime (a receiver that joins more than a minute later
    refuses every frame). Here every read is the clock's time stamp, or one more than the
    last used if that is ahead: strictly increasing, never behind the clock.
    """

    def __init__(self, clock):
        self._clock = clock
        self._ts = 0
        super().__init__()

    @property
    def timestamp(self) -> int:
        return max(self._ts, signing_timestamp(self._clock()))

    @timestamp.setter
    def timestamp(self, value) -> None:
        self._ts = int(value)


def new_encoder(sysid: int, compid: int, *, key: bytes | None = None, link_id: int = 0,
                clock=time.time):
    """A pymavlink ``MAVLink`` object that packs messages from ``(sysid, compid)``.

    With ``key`` (32 bytes) every packed message is signed (MAVLink 2 signing) on link
    ``link_id`` with time stamps from ``clock`` (Unix s), strictly increasing.
    """
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    if key is not None:
        mav.signing = _ClockSigning(clock)
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
    return mav


def pack(msg, encoder) -> bytes:
    """Pack ``msg`` with ``encoder`` (sets its header: source ids, sequence); the bytes."""
    return bytes(msg.pack(encoder, force_mavlink1=False))
