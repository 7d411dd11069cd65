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

from steadyaim._validate import check_progress
from steadyaim.io.logs import _series
from steadyaim.io.logs._series import *  # noqa: F403 - the common series, all public here
from steadyaim.io.logs._series import FlightLog
from steadyaim.io.logs.dataflash import load_dataflash
from steadyaim.io.logs.detect import FORMATS, detect_format
from steadyaim.io.logs.dji import load_dji_csv
from steadyaim.io.logs.tlog import load_tlog
from steadyaim.io.logs.ulog import load_ulog

__all__ = [
    "load_log",
    "load_ulog",
    "load_dataflash",
    "load_tlog",
    "load_dji_csv",
    "detect_format",
    "FORMATS",
    *_series.__all__,
]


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
    progress : callable(done, total) or None
        Called while parsing with the percent done (``total`` 100), last ``(100, 100)``.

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
    progress = check_progress(progress)  # a bad callback is the caller's, not the file's
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(f"no such file: {p}")
    fmt = detect_format(p)
    return _LOADERS[fmt](p, progress=progress)
