"""MAVLink 2 signing: keys, time stamps, and the replay rules of the spec.

Keys
    32 bytes. :func:`load_signing_key` reads them from a file holding exactly 32 bytes
    (binary), 64 hex digits, or a passphrase (its stripped text hashed with SHA-256, which
    is what MAVProxy's ``signing key "PASSPHRASE"`` does); :func:`key_from_env` from an
    environment variable (:data:`KEY_ENV`: 64 hex digits or a passphrase). Never from the
    command line: a secret there is in the process list.

Time stamps (the MAVLink 2 message signing spec)
    10 µs units since 2015-01-01 00:00 GMT (:func:`signing_timestamp`). Outgoing: from the
    clock, strictly increasing per stream (:mod:`steadyaim.io.mavlink.codec`). Incoming:
    :class:`SigningState` checks each ``(link id, system, component)`` stream: a new stream
    must be at most one minute behind the current time (the clock, or the newest time
    stamp accepted if that is ahead), a known stream's time stamp must exceed the last one
    accepted. One state is shared by every link and every TCP connection of a service,
    and it is kept in a state file (:meth:`SigningState.save`; beside the key file) so a
    capture taken before a restart is still old after it.
"""

from __future__ import annotations

import hashlib
import json
import os
import time

from steadyaim._validate import MAX_CONFIG_BYTES
from steadyaim.io.files import read_bytes, replace_file

__all__ = ["load_signing_key", "key_from_passphrase", "key_from_env", "signing_timestamp",
           "SigningState", "SIGNING_EPOCH", "NEW_STREAM_WINDOW", "KEY_ENV", "state_path_for"]

#: Seconds between the Unix epoch and the MAVLink signing epoch (2015-01-01 00:00 GMT).
SIGNING_EPOCH = 1420070400
#: A new stream's first time stamp may lag the current time by this much (10 µs units: 60 s).
NEW_STREAM_WINDOW = 60 * 100_000
#: The environment variable :func:`key_from_env` reads.
KEY_ENV = "STEADYAIM_SIGNING_KEY"


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the UTF-8 passphrase (MAVProxy's ``signing key``/``signing setup``)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def _key_from_text(text: str, what: str) -> bytes:
    text = text.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError(f"{what}: empty")
    return key_from_passphrase(text)


def load_signing_key(path: str) -> bytes:
    """32-byte key from a key file: 32 bytes are the key; 64 hex digits (whitespace around
    them ignored) are decoded; any other content is a passphrase (its stripped text is
    hashed). ``ValueError`` for a missing, empty or unreadable file and a path that is no
    regular file (a directory, ``/dev/zero``, a FIFO)."""
    # the shared input rules (issue 11): a regular file, at most 1 MiB read
    data = read_bytes(path, "--signing-key-file", max_bytes=MAX_CONFIG_BYTES)
    if len(data) == 32:
        return data
    return _key_from_text(data.decode("utf-8", errors="replace"), f"--signing-key-file {path}")


def key_from_env(environ=None, name: str = KEY_ENV) -> bytes | None:
    """The key in the environment variable ``name`` (64 hex digits or a passphrase); None
    when it is not set."""
    env = os.environ if environ is None else environ
    v = env.get(name)
    if v is None:
        return None
    return _key_from_text(v, name)


def state_path_for(key_path: str) -> str:
    """Where the last-seen time stamps of a key file are kept: beside it."""
    return key_path + ".timestamps"


def signing_timestamp(now: float | None = None) -> int:
    """MAVLink signing time stamp (10 µs units since 2015-01-01 GMT) of ``now`` (Unix s)."""
    t = time.time() if now is None else now
    return int(max(t - SIGNING_EPOCH, 0) * 1e5)


class SigningState:
    """The incoming streams' last time stamps and the spec's acceptance rules.

    Parameters
    ----------
    path : str or None
        State file (JSON): read now if it exists, written by :meth:`save`.
    clock : callable
        Unix seconds (``time.time``; tests pass their own).
    """

    def __init__(self, path: str | None = None, clock=time.time):
        self.path = path
        self.clock = clock
        self.streams: dict[tuple[int, int, int], int] = {}
        self.newest = 0  # the newest time stamp accepted
        self.refused = 0
        self._dirty = False
        if path is not None and os.path.exists(path):
            self._load(path)

    def _load(self, path: str) -> None:
        try:
            d = json.loads(read_bytes(path, "signing state", max_bytes=16 << 20))
            for k, v in d.get("streams", {}).items():
                link, sysid, comp = (int(x) for x in k.split(","))
                self.streams[(link, sysid, comp)] = int(v)
        except (ValueError, TypeError, AttributeError):
            self.streams.clear()  # an unreadable state: the clock's rule alone (logged by
            # the caller through `loaded`)
        self.newest = max(self.streams.values(), default=0)

    def now(self) -> int:
        """The current time stamp: the clock's, or the newest accepted if that is ahead."""
        return max(signing_timestamp(self.clock()), self.newest)

    def accept(self, link_id: int, sysid: int, compid: int, timestamp: int) -> bool:
        """Whether a correctly signed frame's ``timestamp`` is acceptable for its stream
        (then it becomes the stream's last)."""
        key = (link_id, sysid, compid)
        last = self.streams.get(key)
        if last is not None:
            ok = timestamp > last
        else:
            ok = timestamp + NEW_STREAM_WINDOW >= self.now()
        if not ok:
            self.refused += 1
            return False
        self.streams[key] = timestamp
        self.newest = max(self.newest, timestamp)
        self._dirty = True
        return True

    def save(self) -> None:
        """Write the streams to :attr:`path` (atomically; nothing when unchanged or no path).
        ``OSError`` is the caller's to report."""
        if self.path is None or not self._dirty:
            return
        data = {"streams": {f"{a},{b},{c}": t for (a, b, c), t in self.streams.items()}}
        replace_file(self.path, json.dumps(data), "signing state file")  # regular files only
        self._dirty = False
