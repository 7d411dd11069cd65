"""DJI flight record exported as CSV (columns ``OSD.*``, ``GIMBAL.*``, ``DETAILS.*``, found by
name; a unit suffix such as ``" [m]"`` is ignored). What is read from which column and the
altitude datum: docs/replay.md#what-is-read-from-each-format and #dji-altitude.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import os

import numpy as np

from steadyaim.geometry.rotations import attitude_matrix
from steadyaim.io.logs._assemble import LogRecords, read_log
from steadyaim.io.logs._series import FlightLog, LogFormatError

__all__ = ["load_dji_csv", "read_dji_csv"]


def _norm(name: str) -> str:
    name = name.strip()
    i = name.find(" [")
    return name[:i] if i > 0 else name


def _floats(rows, j):
    out = np.full(len(rows), np.nan)
    for i, r in enumerate(rows):
        try:
            out[i] = float(r[j])
        except (ValueError, IndexError):
            pass
    return out


def read_dji_csv(path, *, progress=None) -> LogRecords:
    """Record reader: the OSD / GIMBAL / DETAILS columns of a DJI CSV as arrays."""
    p = os.fspath(path)
    with open(p, newline="", encoding="utf-8-sig", errors="replace") as fh:
        text = fh.read()
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise LogFormatError(f"{p}: empty file") from None
    col: dict[str, int] = {}
    for j, h in enumerate(header):
        col.setdefault(_norm(h), j)
    need = ["OSD.latitude", "OSD.longitude", "OSD.yaw", "OSD.pitch", "OSD.roll"]
    missing = [c for c in need if c not in col]
    if missing:
        raise LogFormatError(f"{p}: DJI CSV lacks column(s) {', '.join(missing)}")
    rows = list(reader)
    warns: list[str] = []
    ncol = len(header)
    short = [i for i, r in enumerate(rows) if len(r) < ncol]
    if short:
        if short == [len(rows) - 1]:
            warns.append(f"last row has {len(rows[-1])} of {ncol} fields (truncated file); dropped")
        else:
            warns.append(f"{len(short)} row(s) with missing fields dropped")
        rows = [r for r in rows if len(r) >= ncol]
    if not rows:
        raise LogFormatError(f"{p}: DJI CSV has a header but no complete rows")
    if progress:
        progress(50, 100)

    def f(name):
        return _floats(rows, col[name]) if name in col else None

    if "OSD.flyTime" in col:
        t = f("OSD.flyTime")
        tsrc = "OSD.flyTime"
    elif "CUSTOM.updateTime" in col:
        ts = []
        for r in rows:
            try:
                ts.append(
                    _dt.datetime.strptime(
                        r[col["CUSTOM.updateTime"]], "%Y/%m/%d %H:%M:%S.%f"
                    ).timestamp()
                )
            except ValueError:
                ts.append(np.nan)
        t = np.array(ts) - np.nanmin(ts)
        tsrc = "CUSTOM.updateTime"
    else:
        raise LogFormatError(f"{p}: DJI CSV has no time column (OSD.flyTime or CUSTOM.updateTime)")

    yaw, pitch, roll = f("OSD.yaw"), f("OSD.pitch"), f("OSD.roll")
    good = np.isfinite(yaw) & np.isfinite(pitch) & np.isfinite(roll) & np.isfinite(t)
    if not good.all():
        warns.append(f"{int((~good).sum())} row(s) without attitude or time dropped")
    rows = [r for r, g in zip(rows, good) if g]
    t, yaw, pitch, roll = t[good], yaw[good], pitch[good], roll[good]
    C = attitude_matrix(yaw, pitch, roll, sequence="ned-zyx", degrees=True)

    meta: dict = {"time_column": tsrc}
    lat, lon = f("OSD.latitude"), f("OSD.longitude")
    height = f("OSD.height")
    if height is None:
        height = f("OSD.altitude")
    if height is None:
        raise LogFormatError(f"{p}: DJI CSV lacks column OSD.height (or OSD.altitude)")
    takeoff = f("DETAILS.takeOffAltitude")
    take = (
        float(np.nanmedian(takeoff)) if takeoff is not None and np.isfinite(takeoff).any() else None
    )
    if take is None:
        warns.append("no DETAILS.takeOffAltitude: altitude is height above takeoff, not MSL")
        alt = height
        meta["altitude_datum"] = "height above takeoff (OSD.height)"
        meta["takeoff_alt_m"] = 0.0
        alt_label = "height_above_takeoff"
    else:
        alt_label = "takeoff_msl+height"
        alt = take + height
        meta["altitude_datum"] = "MSL = DETAILS.takeOffAltitude + OSD.height"
        meta["takeoff_alt_m"] = take
    used = np.ones(len(rows), dtype=bool)
    if "OSD.isGPSused" in col:
        used = np.array([r[col["OSD.isGPSused"]].strip().lower() == "true" for r in rows])
    sats = f("OSD.gpsNum")
    sats = np.nan_to_num(sats, nan=-1).astype(int) if sats is not None else np.full(len(rows), -1)
    gps_raw = dict(
        time=t,
        lat_deg=lat,
        lon_deg=lon,
        alt_m=alt,
        fix_type=np.where(used, 3, 0),
        n_sats=sats,
        source="OSD.latitude/longitude/height",
    )
    for k, key in (("HOME.latitude", "home_lat_deg"), ("HOME.longitude", "home_lon_deg")):
        v = f(k)
        if v is not None and np.isfinite(v).any():
            meta[key] = float(v[np.isfinite(v)][0])
    for k in ("OSD.droneType", "RECOVER.aircraftName"):
        if k in col:
            meta[k.split(".")[1]] = rows[0][col[k]]

    gimbal_raw = None
    gp, gr, gy = f("GIMBAL.pitch"), f("GIMBAL.roll"), f("GIMBAL.yaw")
    if gp is not None and gy is not None and np.isfinite(gp).any():
        gr = gr if gr is not None else np.zeros_like(gp)
        gimbal_raw = dict(
            time=t,
            yaw=np.deg2rad(gy),
            pitch=np.deg2rad(gp),
            roll=np.deg2rad(gr),
            frame="earth",
            source="GIMBAL.pitch/roll/yaw (deg, earth frame)",
            same_record=True,
            device="GIMBAL",
        )
    return LogRecords(
        path=p,
        fmt="dji-csv",
        att_time=t,
        C_body_from_geo=C,
        attitude_source="OSD.yaw/pitch/roll (degrees, aerospace ZYX)",
        att_name="OSD",
        gps=gps_raw,
        position_same_record=True,
        gimbals=[gimbal_raw] if gimbal_raw is not None else [],
        warnings=warns,
        meta=meta,
        alt_label=alt_label,
    )


def load_dji_csv(path, *, progress=None) -> FlightLog:
    """DJI flight-record CSV -> :class:`FlightLog` (``progress`` as in
    :func:`~steadyaim.io.logs.load_log`).

    Examples
    --------
    The measured gimbal attitude comes with its frame (DJI logs it earth-fixed):

    >>> from pathlib import Path
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_dji_csv(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> log.gimbal.frame, len(log.gimbal.time) == len(log)
    ('earth', True)
    """
    return read_log(path, "DJI CSV", read_dji_csv, progress=progress)
