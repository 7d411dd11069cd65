"""MAVLink 2 plumbing for ``steadyaim serve``: links, routing, signing, frame parsing.

Everything here uses pymavlink's MAVLink 2 ``ardupilotmega`` dialect (a superset of
``common``) directly, so it does not depend on the ``MAVLINK20`` environment variable
or on :mod:`pymavlink.mavutil`'s global dialect.

Modules
-------
link
    :class:`Link`: one byte stream (UDP in/out, TCP client/server, serial) with its own
    parser; URLs in pymavlink's forms. :func:`parse_frames` is the fuzz-safe frame parser.
router
    :class:`Router`: the MAVLink routing table (broadcast to every other link, addressed
    messages to the link where the target was heard, never echoed back).
signing
    Signing keys from a key file or the environment (never the command line), the clock's
    time stamps and :class:`SigningState`, the spec's replay rules per stream, kept across
    restarts.
"""

from __future__ import annotations

from .codec import mavlink2, new_encoder
from .link import (
    Link,
    LinkError,
    LinkStats,
    check_serial_device,
    open_link,
    parse_frames,
    parse_url,
)
from .router import Router, target_of
from .signing import SigningState, key_from_env, load_signing_key, signing_timestamp

__all__ = [
    "Link",
    "LinkError",
    "LinkStats",
    "check_serial_device",
    "open_link",
    "parse_frames",
    "parse_url",
    "Router",
    "target_of",
    "load_signing_key",
    "key_from_env",
    "SigningState",
    "signing_timestamp",
    "mavlink2",
    "new_encoder",
]
