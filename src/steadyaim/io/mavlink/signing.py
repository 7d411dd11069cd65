"""MAVLink 2 signing keys.

A key is 32 bytes. :func:`load_signing_key` reads it from a file holding exactly 32
bytes (binary), or 64 hex digits; anything else is taken as a passphrase and hashed
with SHA-256, which is what MAVProxy's ``signing setup PASSPHRASE`` and QGroundControl
do, so the same passphrase gives the same key in all three.
"""

from __future__ import annotations

import hashlib
import os
import time

from steadyaim._validate import MAX_CONFIG_BYTES
from steadyaim.io.files import read_bytes

__all__ = ["load_signing_key", "key_from_passphrase", "signing_timestamp"]


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the UTF-8 passphrase (MAVProxy's ``signing setup``)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_signing_key(spec: str) -> bytes:
    """32-byte key from a key file (32 raw bytes or 64 hex digits) or a passphrase.

    ``spec`` naming an existing file reads the file: 32 bytes are the key; 64 hex digits
    (whitespace around them ignored) are decoded; any other content is a passphrase (its
    stripped text is hashed). A ``spec`` that names nothing in the file system is itself
    the passphrase. ``ValueError`` for an empty passphrase, an unreadable file, and a
    path that exists but is no regular file (a directory, ``/dev/zero``, a FIFO: never
    taken as a passphrase that happens to be its name).
    """
    if os.path.exists(spec):
        # the shared input rules (issue 11): a regular file, at most 1 MiB read
        data = read_bytes(spec, "--signing-key", max_bytes=MAX_CONFIG_BYTES)
        if len(data) == 32:
            return data
        text = data.decode("utf-8", errors="replace").strip()
        if len(text) == 64:
            try:
                return bytes.fromhex(text)
            except ValueError:
                pass
        if not text:
            raise ValueError(f"--signing-key {spec}: file is empty")
        return key_from_passphrase(text)
    if not spec:
        raise ValueError("--signing-key: empty passphrase")
    return key_from_passphrase(spec)


def signing_timestamp(now: float | None = None) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01 UTC) for ``now`` (Unix s)."""
    t = time.time() if now is None else now
    return int(max(t - 1420070400, 0) * 1e5)
