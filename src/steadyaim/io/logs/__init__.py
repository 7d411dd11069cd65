"""Flight-log loaders: PX4 ULog, ArduPilot DataFlash, MAVLink tlog, DJI CSV -> :class:`FlightLog`.

Every loader returns the same :class:`FlightLog`: attitude times on one
monotonic timeline (the log's own boot clock; later boot sessions placed after
it), ``C_body_from_geo`` and zxy yaw/pitch/roll (radians), usable positions
interpolated onto the attitude times with the source of each altitude, gyro
rates and each gimbal device's recorded attitude where the log has them,
per-stream time-stamp statistics and warnings. The format is detected from the
file's content (:func:`detect_format`). Each loader is a format-specific record
reader (``read_*``) followed by the shared
:func:`~steadyaim.io.logs._assemble.assemble`. See ``docs/replay.md`` for what
each format's fields mean.
"""

from __future__ import annotations

import os

from steadyaim.io.logs._series import (
    GPS_FLAG_NAMES,
    GPS_JUMP,
    GPS_NO_FIX,
    GPS_OK,
    GPS_ZERO,
    FlightLog,
    GimbalSeries,
    GpsFixes,
    LogFormatError,
    RateSeries,
    StreamStats,
    clean_times,
    flag_gps,
    interpolate_positions,
)
from steadyaim.io.logs.detect import FORMATS, detect_format

__all__ = [
    "load_log",
    "load_ulog",
    "load_dataflash",
    "load_tlog",
    "load_dji_csv",
    "detect_format",
    "FORMATS",
    "FlightLog",
    "GpsFixes",
    "RateSeries",
    "GimbalSeries",
    "StreamStats",
    "LogFormatError",
    "clean_times",
    "flag_gps",
    "interpolate_positions",
    "GPS_OK",
    "GPS_NO_FIX",
    "GPS_ZERO",
    "GPS_JUMP",
    "GPS_FLAG_NAMES",
]


def load_ulog(path, *, progress=None) -> FlightLog:
    """PX4 ULog -> :class:`FlightLog` (see :mod:`steadyaim.io.logs.ulog`).

    Examples
    --------
    The attitude stamps are the ``vehicle_attitude`` timestamps as pyulog reads them:

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> from pyulog import ULog
    >>> p = data / "px4" / "sample_log_small.ulg"
    >>> ref = ULog(str(p), ["vehicle_attitude"]).data_list[0].data
    >>> bool(np.array_equal(sa.load_ulog(p).time, ref["timestamp"] / 1e6))
    True
    """
    from steadyaim.io.logs.ulog import load_ulog as f

    return f(path, progress=progress)


def load_dataflash(path, *, progress=None, reader=None) -> FlightLog:
    """ArduPilot DataFlash ``.bin`` or text ``.log`` -> :class:`FlightLog` (see
    :mod:`steadyaim.io.logs.dataflash`; ``reader`` "auto", "fast" or "pymavlink", default
    ``$STEADYAIM_DATAFLASH_READER`` else "auto").

    Examples
    --------
    Where the DCM estimator was active the attitude is the log's own ``ATT`` record,
    as pymavlink reads it:

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> from pymavlink import DFReader
    >>> p = data / "ardupilot" / "pilot_0004.bin"
    >>> log = sa.load_dataflash(p)
    >>> m = DFReader.DFReader_binary(str(p))
    >>> att = []
    >>> while (msg := m.recv_match(type="ATT")) is not None:
    ...     att.append(msg.Pitch)
    >>> log.attitude_source.startswith("ATT")
    True
    >>> bool(np.allclose(np.degrees(log.pitch), att, atol=1e-4))
    True
    """
    from steadyaim.io.logs.dataflash import load_dataflash as f

    return f(path, progress=progress, reader=reader)


def load_tlog(path, *, progress=None) -> FlightLog:
    """MAVLink ``.tlog`` -> :class:`FlightLog` (see :mod:`steadyaim.io.logs.tlog`).

    Examples
    --------
    Time is the ``ATTITUDE`` message's ``time_boot_ms``, as pymavlink decodes it:

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> from pymavlink import mavutil
    >>> p = data / "ardupilot" / "fs-batt.tlog"
    >>> first = mavutil.mavlink_connection(str(p)).recv_match(type="ATTITUDE")
    >>> log = sa.load_tlog(p)
    >>> bool(log.time[0] == first.time_boot_ms / 1e3), bool(log.pitch[0] == first.pitch)
    (True, True)
    """
    from steadyaim.io.logs.tlog import load_tlog as f

    return f(path, progress=progress)


def load_dji_csv(path, *, progress=None) -> FlightLog:
    """DJI flight-record CSV -> :class:`FlightLog` (see :mod:`steadyaim.io.logs.dji`).

    Examples
    --------
    The measured gimbal attitude comes with its frame (DJI logs it earth-fixed):

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_dji_csv(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> log.gimbal.frame, len(log.gimbal.time) == len(log)
    ('earth', True)
    """
    from steadyaim.io.logs.dji import load_dji_csv as f

    return f(path, progress=progress)


_LOADERS = {
    "ulog": load_ulog,
    "dataflash": load_dataflash,
    "tlog": load_tlog,
    "dji-csv": load_dji_csv,
}


def load_log(path, *, progress=None) -> FlightLog:
    """Load any supported flight log, detecting its format from the content.

    Parameters
    ----------
    path : str or path-like
    progress : callable(float) or None
        Called with the fraction done (0..1) while parsing.

    Returns
    -------
    FlightLog

    Raises
    ------
    LogFormatError
        (a ``ValueError``) for an empty, unsupported or attitude-less file.
    FileNotFoundError

    Examples
    --------
    The DJI flight in ``tests/data``: one attitude sample per CSV row, angles as the
    CSV prints them (degrees there, radians here):

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> import csv
    >>> p = data / "dji" / "phantom4pro_flight_part1.csv"
    >>> log = sa.load_log(p)
    >>> with open(p, newline="") as f:
    ...     rows = list(csv.DictReader(f))
    >>> log.format, len(log) == len(rows)
    ('dji-csv', True)
    >>> bool(np.allclose(log.pitch, np.radians([float(r["OSD.pitch"]) for r in rows])))
    True
    """
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(f"no such file: {p}")
    fmt = detect_format(p)
    return _LOADERS[fmt](p, progress=progress)
