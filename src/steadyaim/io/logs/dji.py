"""DJI flight records exported as CSV, in the dialects DJI pilots have (:data:`DIALECTS`):
DJI's own FlightRecord CSV and the converters that copy its names (CsvView, PhantomHelp,
TXTlogToCSVtool: ``OSD.*``, ``GIMBAL.*``, ``DETAILS.*``), Airdata UAV's export and Litchi's
flight log. Columns are found by name; every unit is read from the name (``OSD.height [ft]``,
``height_above_takeoff(feet)``) and converted to SI here, at the edge (:data:`UNITS`). A
column the reader uses with a unit it does not know is an error naming the column. What is
read from which column, the units and the altitude datum: docs/replay.md#dji-csv-dialects.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from steadyaim.conventions import FT, MPH
from steadyaim.geometry.rotations import attitude_matrix
from steadyaim.io.logs._assemble import LogRecords, read_log
from steadyaim.io.logs._series import FlightLog, LogFormatError

__all__ = ["DIALECTS", "UNITS", "Dialect", "load_dji_csv", "read_dji_csv", "sniff_dji_header"]

_DEG = math.pi / 180.0


def _units(quantity: str, scale: float, offset: float, *names: str) -> dict:
    return dict.fromkeys(names, (quantity, scale, offset))


#: Every unit spelling the DJI dialects write in a column name (``[..]`` or ``(..)``, compared
#: in lower case) -> (quantity, SI value of one unit, offset): ``si = value * scale + offset``
#: (metres, m/s, seconds, radians, kelvin, ...). ``[360]`` is DJI's heading in 0..360 degrees;
#: ``[local]`` / ``(utc)`` name the clock of a date-time column, ``[formatted]`` a text.
UNITS: dict[str, tuple[str, float, float]] = {
    **_units("length", 1.0, 0.0, "m", "meter", "meters", "metre", "metres"),
    **_units("length", FT, 0.0, "ft", "feet", "foot"),
    **_units("speed", 1.0, 0.0, "m/s", "mps"),
    **_units("speed", MPH, 0.0, "mph"),
    **_units("speed", 1.0 / 3.6, 0.0, "km/h", "kph", "kmh"),
    **_units("time", 1.0, 0.0, "s", "sec", "second", "seconds"),
    **_units("time", 1e-3, 0.0, "ms", "millisecond", "milliseconds"),
    **_units("angle", _DEG, 0.0, "deg", "degree", "degrees", "360"),
    **_units("angle", 1.0, 0.0, "rad", "radian", "radians"),
    **_units("temperature", 1.0, 273.15, "c", "°c", "celsius"),
    **_units("temperature", 5.0 / 9.0, 273.15 - 32.0 * 5.0 / 9.0, "f", "°f", "fahrenheit"),
    **_units("temperature", 1.0, 0.0, "k"),
    **_units("voltage", 1.0, 0.0, "v"),
    **_units("current", 1.0, 0.0, "a"),
    **_units("charge", 3.6, 0.0, "mah"),
    **_units("ratio", 0.01, 0.0, "%", "percent"),
    **_units("pressure", 1.0, 0.0, "pa"),
    **_units("clock", math.nan, 0.0, "utc", "local"),
    **_units("text", math.nan, 0.0, "formatted"),  # CsvView's "OSD.flyTime [formatted]"
}

_SUFFIX = re.compile(r"^(.*?)\s*(?:\[([^\]]*)\]|\(([^)]*)\))$")
#: a formatted duration as PhantomHelp and CsvView write ``OSD.flyTime``: "1m 2.3s", "12.5s"
_DURATION = re.compile(r"^\s*(?:(\d+)h\s*)?(?:(\d+)m\s*)?(\d+(?:\.\d*)?)s\s*$")


@dataclass(frozen=True)
class _Field:
    """One quantity the reader uses: the column names that hold it (preferred first, compared
    in lower case without the unit), its quantity and the unit of a name written without one
    (None: the name must say)."""

    names: tuple[str, ...]
    quantity: str
    bare: str | None = None


@dataclass(frozen=True)
class Dialect:
    """A DJI CSV dialect: its name, what writes it, the columns read and the ones required."""

    name: str
    what: str
    fields: dict
    required: tuple[str, ...]

    def missing(self, bases) -> list[str]:
        """The required columns (first spelling) absent from a header's unit-less names."""
        return [self.fields[k].names[0] for k in self.required
                if not any(n.lower() in bases for n in self.fields[k].names)]


_ANGLE = ("angle", "deg")
DIALECTS: tuple[Dialect, ...] = (
    Dialect(
        "dji-flightrecord",
        "DJI flight record (DJI's FlightRecord CSV, CsvView, PhantomHelp, TXTlogToCSVtool)",
        {
            "time": _Field(("OSD.flyTime",), "time"),
            "clock": _Field(("CUSTOM.updateTime",), "clock", "local"),
            "lat": _Field(("OSD.latitude",), *_ANGLE),
            "lon": _Field(("OSD.longitude",), *_ANGLE),
            "height": _Field(("OSD.height", "OSD.altitude"), "length"),
            "takeoff": _Field(("DETAILS.takeOffAltitude",), "length"),
            "yaw": _Field(("OSD.yaw",), *_ANGLE),
            "pitch": _Field(("OSD.pitch",), *_ANGLE),
            "roll": _Field(("OSD.roll",), *_ANGLE),
            "g_yaw": _Field(("GIMBAL.yaw",), *_ANGLE),
            "g_pitch": _Field(("GIMBAL.pitch",), *_ANGLE),
            "g_roll": _Field(("GIMBAL.roll",), *_ANGLE),
            "sats": _Field(("OSD.gpsNum",), "count", ""),
            "home_lat": _Field(("HOME.latitude",), *_ANGLE),
            "home_lon": _Field(("HOME.longitude",), *_ANGLE),
        },
        ("lat", "lon", "yaw", "pitch", "roll"),
    ),
    Dialect(
        "airdata",
        "Airdata UAV CSV export (imperial or metric)",
        {
            "time": _Field(("time",), "time"),
            "lat": _Field(("latitude",), *_ANGLE),
            "lon": _Field(("longitude",), *_ANGLE),
            "height": _Field(("height_above_takeoff",), "length"),
            "msl": _Field(("altitude_above_seaLevel",), "length"),
            "yaw": _Field(("compass_heading",), *_ANGLE),
            "pitch": _Field(("pitch",), *_ANGLE),
            "roll": _Field(("roll",), *_ANGLE),
            "g_yaw": _Field(("gimbal_heading",), *_ANGLE),
            "g_pitch": _Field(("gimbal_pitch",), *_ANGLE),
            "g_roll": _Field(("gimbal_roll",), *_ANGLE),
            "sats": _Field(("satellites",), "count", ""),
        },
        ("time", "lat", "lon", "height", "yaw", "pitch", "roll"),
    ),
    Dialect(
        "litchi",
        "Litchi flight log CSV",
        {
            "time": _Field(("time",), "time"),
            "lat": _Field(("latitude",), *_ANGLE),
            "lon": _Field(("longitude",), *_ANGLE),
            "height": _Field(("altitude",), "length"),
            "yaw": _Field(("yaw",), *_ANGLE),
            "pitch": _Field(("pitch",), *_ANGLE),
            "roll": _Field(("roll",), *_ANGLE),
            # DJI's raw integers, tenths of a degree (checked against pitch(deg) below)
            "g_yaw": _Field(("gimbalYawRaw",), "angle", "decideg"),
            "g_pitch": _Field(("gimbalPitchRaw",), "angle", "decideg"),
            "g_roll": _Field(("gimbalRollRaw",), "angle", "decideg"),
            "pitch_raw": _Field(("pitchRaw",), "angle", "decideg"),
            "sats": _Field(("satellites",), "count", ""),
            "home_lat": _Field(("home_latitude",), *_ANGLE),
            "home_lon": _Field(("home_longitude",), *_ANGLE),
        },
        ("time", "lat", "lon", "height", "yaw", "pitch", "roll"),
    ),
)
#: units only a dialect's unit-less names carry (not spelled in any column name)
_BARE = {"decideg": ("angle", _DEG / 10.0, 0.0), "": ("count", 1.0, 0.0)}


@dataclass(frozen=True)
class _Col:
    j: int
    name: str
    base: str  # lower case, without the unit
    unit: str | None


def _columns(header) -> list[_Col]:
    out = []
    for j, h in enumerate(header):
        h = h.strip()
        m = _SUFFIX.match(h)
        base, unit = (m.group(1), m.group(2) if m.group(2) is not None else m.group(3)) if m \
            else (h, None)
        out.append(_Col(j, h, base.strip().lower(), None if unit is None else unit.strip()))
    return out


def _header_line(lines) -> list[str]:
    """The header of a CSV given its first lines (a ``sep=,`` line, as some exports start
    with, skipped)."""
    for line in lines:
        if line.strip().lower().startswith("sep="):
            continue
        try:
            return next(csv.reader([line.rstrip("\r\n").replace("\r", " ")]), [])
        except csv.Error:  # binary content (a NUL byte): no header
            return []
    return []


def sniff_dji_header(header) -> tuple[Dialect | None, Dialect, list[str]]:
    """``(dialect or None, nearest dialect, its missing required columns)`` of a CSV header
    (a list of column names): the first of :data:`DIALECTS` with every required column, else
    None and the one lacking fewest."""
    bases = {c.base for c in _columns(header)}
    ranked = [(len(d.missing(bases)), i, d) for i, d in enumerate(DIALECTS)]
    _, _, near = min(ranked, key=lambda x: x[:2])
    miss = near.missing(bases)
    return (None if miss else near), near, miss


class _Table:
    """The rows of one export with the unit-aware column look-up of its dialect."""

    def __init__(self, path, dialect: Dialect, cols: list[_Col], rows):
        self.path, self.dialect, self.cols, self.rows = path, dialect, cols, rows
        self.used: dict[str, str] = {}  # column -> unit, for meta

    def pick(self, key: str, *, bare_ok: bool = False):
        """``(column, (quantity, scale, offset))`` holding field ``key``, or None. The first
        spelling with a column whose unit is of the field's quantity wins (of columns sharing
        a name, the first that fits); where a spelling's columns have a unit the table does
        not know, or a quantity without a unit, that is an error naming the column, never a
        fall-back to the next spelling (``bare_ok``: unit-less columns are the caller's)."""
        f = self.dialect.fields[key]
        for name in f.names:
            bad = None
            for c in self.cols:
                if c.base != name.lower():
                    continue
                if c.unit is None:
                    if f.bare is not None:
                        return c, UNITS.get(f.bare) or _BARE[f.bare]
                    if not bare_ok:
                        bad = bad or (c, f"has no unit: the {f.quantity} unit must be in its "
                                         "name")
                    continue
                u = UNITS.get(c.unit.lower())
                if u is None:
                    bad = bad or (c, f"has the unit {c.unit!r}, which steadyaim does not know "
                                     f"(known: {', '.join(sorted(set(UNITS)))})")
                elif u[0] == f.quantity:
                    return c, u
            if bad is not None:
                c, why = bad
                raise LogFormatError(f"{self.path}: column {c.name!r} {why}")
        return None

    def floats(self, j):
        out = np.full(len(self.rows), np.nan)
        for i, r in enumerate(self.rows):
            try:
                out[i] = float(r[j])
            except (ValueError, IndexError):
                pass
        return out

    def si(self, key: str, *, degrees: bool = False):
        """Field ``key`` in SI (angles in radians; in degrees with ``degrees``), or None."""
        got = self.pick(key)
        if got is None:
            return None
        c, (q, scale, offset) = got
        v = self.floats(c.j)
        if degrees and q == "angle":
            scale = scale / _DEG
        bare = self.dialect.fields[key].bare or "count"
        self.used[c.name] = c.unit if c.unit is not None else f"{bare} (unit-less name)"
        return v if (scale == 1.0 and offset == 0.0) else v * scale + offset

    def text(self, c: _Col) -> list[str]:
        return [r[c.j] if c.j < len(r) else "" for r in self.rows]


def _durations(values) -> np.ndarray:
    """Seconds of formatted durations ("1m 2.3s"); NaN where a value is not one."""
    out = np.full(len(values), np.nan)
    for i, s in enumerate(values):
        m = _DURATION.match(s)
        if m:
            h, mi, sec = m.groups()
            out[i] = int(h or 0) * 3600 + int(mi or 0) * 60 + float(sec)
    return out


def _time(tab: _Table, p) -> tuple[np.ndarray, str]:
    """Seconds of each row and the column they came from."""
    got = tab.pick("time", bare_ok=True)
    if got is not None:
        return tab.si("time"), got[0].name
    d = tab.dialect
    # PhantomHelp / CsvView write a formatted OSD.flyTime ("1m 2.3s"); without the numeric
    # twin (``OSD.flyTime [s]``, preferred above) the text is parsed
    for c in tab.cols:
        text = c.unit is None or UNITS.get(c.unit.lower(), ("",))[0] == "text"
        if c.base in {n.lower() for n in d.fields["time"].names} and text:
            t = _durations(tab.text(c))
            if np.isfinite(t).mean() > 0.5:
                tab.used[c.name] = "(text duration)"
                return t, c.name
    if "clock" in d.fields:
        for c in tab.cols:
            if c.base == d.fields["clock"].names[0].lower():
                ts = []
                for s in tab.text(c):
                    try:
                        ts.append(_dt.datetime.strptime(s, "%Y/%m/%d %H:%M:%S.%f").timestamp())
                    except ValueError:
                        ts.append(np.nan)
                ts = np.array(ts)
                if np.isfinite(ts).any():
                    tab.used[c.name] = c.unit or "(local clock)"
                    return ts - np.nanmin(ts), c.name
    names = " or ".join(d.fields["time"].names + (d.fields["clock"].names if "clock" in d.fields
                                                   else ()))
    raise LogFormatError(f"{p}: {d.name} CSV has no usable time column ({names})")


def read_dji_csv(path, *, progress=None) -> LogRecords:
    """Record reader: the attitude, position and gimbal columns of a DJI CSV (any of
    :data:`DIALECTS`) as SI arrays."""
    p = os.fspath(path)
    with open(p, newline="", encoding="utf-8-sig", errors="replace") as fh:
        text = fh.read()
    reader = csv.reader(io.StringIO(text))
    header = None
    for header in reader:
        if not (header and header[0].strip().lower().startswith("sep=")
                and not any(x.strip() for x in header[1:])):
            break
    if header is None:
        raise LogFormatError(f"{p}: empty file")
    dialect, near, missing = sniff_dji_header(header)
    if dialect is None:
        raise LogFormatError(f"{p}: DJI CSV ({near.name}: {near.what}) lacks column(s) "
                             f"{', '.join(missing)}")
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
    tab = _Table(p, dialect, _columns(header), rows)
    t, tsrc = _time(tab, p)

    yaw, pitch, roll = tab.si("yaw"), tab.si("pitch"), tab.si("roll")
    good = np.isfinite(yaw) & np.isfinite(pitch) & np.isfinite(roll) & np.isfinite(t)
    if not good.all():
        warns.append(f"{int((~good).sum())} row(s) without attitude or time dropped")
    tab.rows = rows = [r for r, g in zip(rows, good) if g]
    t, yaw, pitch, roll = t[good], yaw[good], pitch[good], roll[good]
    C = attitude_matrix(yaw, pitch, roll, sequence="ned-zyx")
    names = {k: (tab.pick(k) or (None,))[0] for k in ("yaw", "pitch", "roll", "lat", "lon")}

    meta: dict = {"dialect": dialect.name, "dialect_source": dialect.what, "time_column": tsrc}
    lat, lon = tab.si("lat", degrees=True), tab.si("lon", degrees=True)
    hgot = tab.pick("height")
    if hgot is None:
        hn = dialect.fields["height"].names
        raise LogFormatError(f"{p}: {dialect.name} CSV lacks column {hn[0]}"
                             + (f" (or {', '.join(hn[1:])})" if hn[1:] else ""))
    height = tab.si("height")
    meta["units"] = "imperial" if UNITS[hgot[0].unit.lower()][1] == FT else "metric"
    take, how = None, ""
    if "takeoff" in dialect.fields:
        takeoff = tab.si("takeoff")
        if takeoff is not None and np.isfinite(takeoff).any():
            take, how = float(np.nanmedian(takeoff)), tab.pick("takeoff")[0].name
    if "msl" in dialect.fields:
        msl = tab.si("msl")
        if msl is not None and np.isfinite(msl - height).any():
            # Airdata's altitude above sea level is its takeoff elevation + the height
            take, how = float(np.nanmedian(msl - height)), (
                f"median({tab.pick('msl')[0].name} - {hgot[0].name})")
    if take is None:
        warns.append(f"no takeoff altitude in the {dialect.name} CSV: altitude is height above "
                     f"takeoff ({hgot[0].name}), not MSL")
        alt = height
        meta["altitude_datum"] = f"height above takeoff ({hgot[0].name})"
        meta["takeoff_alt_m"] = 0.0
        alt_label = "height_above_takeoff"
    else:
        alt_label = "takeoff_msl+height"
        alt = take + height
        meta["altitude_datum"] = f"MSL = takeoff altitude ({how}) + {hgot[0].name}"
        meta["takeoff_alt_m"] = take
    used = np.isfinite(lat) & np.isfinite(lon) & ~((lat == 0) & (lon == 0))
    gps_col = next((c for c in tab.cols if c.base == "osd.isgpsused"), None)
    if gps_col is not None:
        used = np.array([s.strip().lower() == "true" for s in tab.text(gps_col)])
    sats = tab.si("sats")
    sats = np.nan_to_num(sats, nan=-1).astype(int) if sats is not None else np.full(len(rows), -1)
    gps_raw = dict(
        time=t,
        lat_deg=lat,
        lon_deg=lon,
        alt_m=alt,
        fix_type=np.where(used, 3, 0),
        n_sats=sats,
        source=f"{names['lat'].name}/{names['lon'].name}/{hgot[0].name}",
    )
    for k, key in (("home_lat", "home_lat_deg"), ("home_lon", "home_lon_deg")):
        v = tab.si(k, degrees=True) if k in dialect.fields else None
        if v is not None and np.isfinite(v).any():
            meta[key] = float(v[np.isfinite(v)][0])
    for c in tab.cols:
        if c.base in ("osd.dronetype", "recover.aircraftname", "dronetype"):
            meta[c.name.split(".")[-1]] = rows[0][c.j]

    gimbal_raw = _gimbal(tab, t, pitch, warns)
    meta["column_units"] = dict(tab.used)
    return LogRecords(
        path=p,
        fmt="dji-csv",
        att_time=t,
        C_body_from_geo=C,
        attitude_source=f"{names['yaw'].name}/{names['pitch'].name}/{names['roll'].name} "
        f"({dialect.name}, aerospace ZYX)",
        att_name="OSD" if dialect.name == "dji-flightrecord" else dialect.name,
        gps=gps_raw,
        position_same_record=True,
        gimbals=[gimbal_raw] if gimbal_raw is not None else [],
        warnings=warns,
        meta=meta,
        alt_label=alt_label,
    )


def _gimbal(tab: _Table, t, pitch, warns) -> dict | None:
    """The earth-frame gimbal record (DJI logs the camera's heading over North and pitch over
    the horizon), or None."""
    d = tab.dialect
    if "g_pitch" not in d.fields or tab.pick("g_pitch") is None or tab.pick("g_yaw") is None:
        return None
    gp, gy = tab.si("g_pitch"), tab.si("g_yaw")
    gr = tab.si("g_roll")
    if not np.isfinite(gp).any():
        return None
    if d.fields["g_pitch"].bare == "decideg":
        # Litchi's raw gimbal integers: tenths of a degree, as its pitchRaw beside pitch(deg)
        pr = tab.si("pitch_raw") if "pitch_raw" in d.fields else None
        ok = np.isfinite(pr) & np.isfinite(pitch) if pr is not None else np.zeros(0, bool)
        if pr is None or not ok.any() or np.median(np.abs(pr[ok] - pitch[ok])) > np.deg2rad(0.2):
            warns.append("gimbal*Raw columns not read: their scale (tenths of a degree) could "
                         "not be confirmed by pitchRaw against pitch(deg)")
            return None
    cols = [tab.pick(k)[0].name for k in ("g_pitch", "g_roll", "g_yaw") if tab.pick(k)]
    return dict(
        time=t,
        yaw=gy,
        pitch=gp,
        roll=gr if gr is not None else np.zeros_like(gp),
        frame="earth",
        source=f"{'/'.join(cols)} (earth frame)",
        same_record=True,
        device="GIMBAL",
    )


def load_dji_csv(path, *, progress=None) -> FlightLog:
    """DJI flight-record CSV (any of :data:`DIALECTS`) -> :class:`FlightLog` (``progress``
    as in :func:`~steadyaim.io.logs.load_log`); ``log.meta["dialect"]`` names the dialect.

    Examples
    --------
    The measured gimbal attitude comes with its frame (DJI logs it earth-fixed):

    >>> from pathlib import Path
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_dji_csv(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> log.gimbal.frame, len(log.gimbal.time) == len(log), log.meta["dialect"]
    ('earth', True, 'dji-flightrecord')
    """
    return read_log(path, "DJI CSV", read_dji_csv, progress=progress)
