"""``steadyaim serve --record``: the session as a MAVLink telemetry log (``.tlog``).

A tlog is a sequence of ``(8-byte big-endian µs wall-clock stamp, MAVLink packet)``, the
format :mod:`steadyaim.io.logs.tlog` reads back (and ``steadyaim info`` describes).
"""

from __future__ import annotations

import os
import struct
import time

from ..files import open_output, output_dir, output_file

__all__ = ["TlogRecorder"]


class TlogRecorder:
    """A new ``session-YYYYmmdd-HHMMSS.tlog`` in ``directory`` (created if missing; the
    output-path rule of :mod:`steadyaim.io.files`), one record per :meth:`write`."""

    def __init__(self, directory, *, clock=time.time):
        output_dir(directory, "record directory", create=True)
        self.path = os.path.join(directory, time.strftime("session-%Y%m%d-%H%M%S.tlog"))
        output_file(self.path, "record file")
        self._clock = clock  # wall time (Unix s) of the stamps
        self._f = open_output(self.path, "wb", "record file")

    def write(self, frame: bytes) -> None:
        """One packet, stamped with the clock's time now."""
        self._f.write(struct.pack(">Q", int(self._clock() * 1e6)))
        self._f.write(frame)

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
