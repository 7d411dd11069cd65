"""Log format detection by content (never by file name).

The shared ``fs-batt.tlog`` came named ``.log``; pymavlink's
``mavlink_connection`` picks its reader from the file name (and treats a path
containing ``/bin/`` as a program to execute), so the loaders here detect the
format from the first bytes and open pymavlink's reader classes directly.
"""

from __future__ import annotations

import os
import re
import stat
import struct

from steadyaim.io.logs._series import LogFormatError
from steadyaim.io.logs.dji import _header_line, sniff_dji_header
from steadyaim.io.logs.tlog import _packet_size

__all__ = ["detect_format", "FORMATS"]

#: Formats :func:`detect_format` can return, with what they are.
FORMATS: dict[str, str] = {
    "ulog": "PX4 ULog",
    "dataflash": "ArduPilot DataFlash log: binary (.bin) or text (.log, FMT lines)",
    "tlog": "MAVLink telemetry log (.tlog: 8-byte time stamp + MAVLink packet)",
    "dji-csv": "DJI flight exported as CSV: DJI FlightRecord / CsvView / PhantomHelp (OSD.*, "
    "GIMBAL.* columns), Airdata or Litchi (log.meta['dialect'])",
}

_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DF_HEAD = b"\xa3\x95"
#: the FMT line that defines FMT itself, in a DataFlash text log (after a few banner lines)
_DF_TEXT_FMT = re.compile(rb"^FMT, ?128, ?89, ?FMT,", re.MULTILINE)


def _looks_like_tlog(head: bytes) -> bool:
    """At least two consecutive MAVLink v1/v2 packets, each after a plausible µs time stamp."""
    off, seen, last_t = 0, 0, None
    while off + 10 <= len(head) and seen < 3:
        t = struct.unpack(">Q", head[off : off + 8])[0]
        size = _packet_size(head, off + 8)
        if size is None:
            if head[off + 8] == 0xFD:  # a v2 header cut by the end of what was read
                break
            return False
        # 2001..2100 in µs since the epoch (or a small boot-relative clock)
        if not (0 < t < 4.2e15):
            return False
        if last_t is not None and abs(t - last_t) > 3.6e9:  # packets an hour apart: not a tlog
            return False
        last_t = t
        off += 8 + size
        seen += 1
    return seen >= 2 or (seen == 1 and off >= len(head))


def detect_format(path) -> str:
    """Name of the log format of ``path``: one of :data:`FORMATS`.

    Raises
    ------
    LogFormatError
        Empty file or unrecognised content (one line saying which).
    FileNotFoundError, IsADirectoryError

    Examples
    --------
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> [sa.detect_format(data / f) for f in ("px4/sample_log_small.ulg",
    ...  "ardupilot/pilot_0004.bin", "ardupilot/fs-batt.tlog", "dji/phantom4pro_flight_part1.csv")]
    ['ulog', 'dataflash', 'tlog', 'dji-csv']
    """
    p = os.fspath(path)
    if os.path.isdir(p):
        raise IsADirectoryError(f"{p} is a directory, not a log file")
    if not stat.S_ISREG(os.stat(p).st_mode):  # (issue 11) /dev/zero is no "empty file"
        raise LogFormatError(f"{p} is not a regular file (a device, FIFO or socket)")
    size = os.path.getsize(p)
    if size == 0:
        raise LogFormatError(f"{p}: empty file")
    with open(p, "rb") as f:
        head = f.read(65536)
    if head.startswith(_ULOG_MAGIC):
        return "ulog"
    if head.startswith(_DF_HEAD) and len(head) > 2 and head[2] == 0x80:  # FMT of FMT
        return "dataflash"
    if _looks_like_tlog(head):
        return "tlog"
    text = head.lstrip(b"\xef\xbb\xbf")
    first_line = text.split(b"\n", 1)[0].decode("utf-8", "replace")
    lines = text.split(b"\n", 2)[:2]
    header = _header_line(x.decode("utf-8", "replace") for x in lines)
    dialect, near, missing = sniff_dji_header(header)
    if dialect is not None:
        return "dji-csv"
    # (issue 11) a DJI export with a needed column missing: say which, not "unsupported"
    if near.name == "dji-flightrecord" and any(h.strip().startswith("OSD.") for h in header):
        raise LogFormatError(f"{p}: DJI flight-record CSV without the column(s) "
                             f"{', '.join(missing)} (needed for the attitude and position)")
    if first_line.startswith("FMT,") or _DF_TEXT_FMT.search(text[:8192]):
        return "dataflash"
    csv_like = len(header) >= 3 and all(h.strip().isprintable() for h in header)
    raise LogFormatError(
        f"{p}: unsupported log format (not ULog, DataFlash .bin, MAVLink tlog or DJI CSV)"
        + (f"; as a DJI CSV its header lacks, for the nearest dialect {near.name} "
           f"({near.what}): {', '.join(missing)}" if csv_like else "")
    )
