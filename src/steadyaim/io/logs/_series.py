"""The common time series every loader returns, and the clean-up shared by all loaders
(:func:`clean_times`, :func:`flag_gps`, :func:`interpolate_positions`, run by
:func:`~steadyaim.io.logs._assemble.assemble`). Frames and units:
docs/replay.md#the-common-time-series-flightlog (latitude and longitude in degrees, altitude
m MSL where the log has it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from steadyaim.conventions import DEFAULT_SEQUENCE
from steadyaim.geometry.rotations import wrap_angle

__all__ = [
    "FlightLog",
    "GpsFixes",
    "RateSeries",
    "GimbalSeries",
    "StreamStats",
    "LogFormatError",
    "clean_times",
    "flag_gps",
    "interpolate_positions",
    "sample_interval",
    "GPS_OK",
    "GPS_NO_FIX",
    "GPS_ZERO",
    "GPS_JUMP",
    "GPS_FLAG_NAMES",
]

#: GPS fix flags (``GpsFixes.flag``): usable, no 3-D fix, lat = lon = 0, implausible jump.
GPS_OK, GPS_NO_FIX, GPS_ZERO, GPS_JUMP = 0, 1, 2, 3
#: (issue 11) a latitude beyond ±90°, a longitude outside -180..360° or a NaN coordinate
GPS_RANGE = 4
GPS_FLAG_NAMES = {
    GPS_OK: "ok",
    GPS_NO_FIX: "no_3d_fix",
    GPS_ZERO: "zero_position",
    GPS_JUMP: "jump",
    GPS_RANGE: "out_of_range",
}


class LogFormatError(ValueError):
    """The file is empty, not a supported log, or holds no attitude data."""


@dataclass(frozen=True)
class StreamStats:
    """What the time-stamp clean-up found in one stream.

    Attributes
    ----------
    name : str
        Log message / topic the stream came from (``"vehicle_attitude"``, ``"ATT"``...).
    count : int
        Samples kept.
    raw_count : int
        Samples in the log.
    start, end : float
        First and last kept time, s.
    rate_hz : float
        Nominal sample rate of the kept samples, 1 / :func:`sample_interval`; NaN if < 2.
    n_backwards : int
        Samples dropped because their time was not later than an earlier sample
        (time going backwards, or repeated).
    n_spikes : int
        Single samples dropped because their time jumped forward and came back.
    gaps : list of (float, float)
        ``(time, length)`` of every interval longer than ``gap_factor`` times the
        median interval, s.
    """

    name: str
    count: int
    raw_count: int
    start: float
    end: float
    rate_hz: float
    n_backwards: int = 0
    n_spikes: int = 0
    gaps: tuple = ()

    def as_dict(self) -> dict:
        return {
            "source": self.name,
            "count": self.count,
            "raw_count": self.raw_count,
            "start_s": self.start,
            "end_s": self.end,
            "duration_s": self.end - self.start if self.count else 0.0,
            "rate_hz": None if not np.isfinite(self.rate_hz) else self.rate_hz,
            "dropped_backwards": self.n_backwards,
            "dropped_spikes": self.n_spikes,
            "gaps": len(self.gaps),
            "max_gap_s": max((g[1] for g in self.gaps), default=0.0),
            "gap_times_s": [round(g[0], 6) for g in self.gaps[:20]],
        }


@dataclass(frozen=True)
class GpsFixes:
    """GPS fixes as logged, with the flag that says whether each one is used.

    Attributes
    ----------
    time : ndarray, shape (M,)
        s, on the log's clock.
    lat_deg, lon_deg : ndarray, shape (M,)
        Degrees (WGS-84).
    alt_m : ndarray, shape (M,)
        Metres above mean sea level (see the loader for each format's datum).
    fix_type : ndarray, shape (M,), int
        MAVLink ``GPS_FIX_TYPE`` convention (0-1 no fix, 2 2-D, 3 3-D, 4+ DGPS/RTK);
        -1 where the log does not say.
    n_sats : ndarray, shape (M,), int
        Satellites used (-1 unknown).
    flag : ndarray, shape (M,), int
        :data:`GPS_OK` or the reason the fix is not used.
    """

    time: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    fix_type: np.ndarray
    n_sats: np.ndarray
    flag: np.ndarray
    source: str = ""

    @property
    def usable(self) -> np.ndarray:
        return self.flag == GPS_OK


@dataclass(frozen=True)
class RateSeries:
    """Body angular rates (gyro), rad/s, in body axes x right / y forward / z up."""

    time: np.ndarray
    rates_body: np.ndarray
    source: str = ""


@dataclass(frozen=True)
class GimbalSeries:
    """One gimbal device's recorded attitude: angles as the log reports them, radians.

    ``frame`` says what they are relative to: ``"earth"`` (yaw clockwise from
    North, pitch and roll relative to the horizon, as DJI ``GIMBAL.*``),
    ``"body"`` (yaw relative to the vehicle's heading, pitch and roll relative to
    the horizon: MAVLink's gimbal "vehicle frame", ArduPilot's ``YawB``) or
    ``"unknown"`` (the message does not say; not converted).

    ``azimuth_geo``, ``pitch_geo`` are the camera's line of sight in the
    geographic frame (azimuth clockwise from North in (-π, π], elevation), NaN
    where it cannot be formed (None for an ``"unknown"`` frame). ``device``
    names the gimbal (component / instance id) when a log has several.
    """

    time: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    frame: str
    source: str = ""
    device: str = ""
    azimuth_geo: np.ndarray | None = None
    pitch_geo: np.ndarray | None = None


@dataclass
class FlightLog:
    """One flight log in the package's frames: attitude, positions on attitude times, extras.

    Every field with its shape, unit and meaning: docs/replay.md#the-common-time-series-flightlog
    (``time`` s on the log's clock; ``C_body_from_geo`` (N, 3, 3); ``yaw, pitch, roll`` (N,)
    rad in :attr:`euler_sequence` ``"zxy"``; ``lat_deg, lon_deg`` degrees, ``alt_m`` m).
    """

    path: str
    format: str
    time: np.ndarray
    C_body_from_geo: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    attitude_source: str
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    position_valid: np.ndarray
    gps: GpsFixes | None = None
    gyro: RateSeries | None = None
    gimbal: GimbalSeries | None = None
    streams: dict = field(default_factory=dict)
    dropouts: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    gimbals: list = field(default_factory=list)
    session: np.ndarray | None = None
    sessions: list = field(default_factory=list)
    alt_source: np.ndarray | None = None
    euler_sequence: str = DEFAULT_SEQUENCE

    def __post_init__(self) -> None:
        n = int(self.time.shape[0])
        if self.session is None:
            self.session = np.zeros(n, dtype=np.int64)
        if self.alt_source is None:
            self.alt_source = np.where(self.position_valid, "gps_msl", "none")
        if not self.gimbals and self.gimbal is not None:
            self.gimbals = [self.gimbal]

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self) else 0.0


# ---------------------------------------------------------------------------
# time stamps


def median(x) -> float:
    """``float(np.median(x))`` of a 1-D array, the same value (NaN if it holds a NaN or is
    empty), from one ``np.partition``: ``np.median``'s own way without its overhead (tens of
    µs a call, which the loaders' few-thousand-sample streams pay a dozen times a log)."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    n = a.shape[0]
    if n == 0:
        return float("nan")
    k = n // 2
    part = np.partition(a, (k - 1, k, n - 1) if n % 2 == 0 else (k, n - 1))
    if part[n - 1] != part[n - 1]:  # NaN sorts last
        return float("nan")
    return float(part[k] if n % 2 else (part[k - 1] + part[k]) / 2)


def sample_interval(t, *, regular_factor: float = 1.5) -> float:
    """Nominal sample interval of strictly increasing stamps ``t`` (s).

    The mean of the *regular* intervals, those at most ``regular_factor`` times
    the median one; longer intervals are missed samples or gaps and are left out.
    The mean, not the median, because loggers alternate intervals: PX4
    ``vehicle_attitude`` in ``sample.ulg`` comes at 8 ms and 12 ms (median 12 ms
    = 83 Hz; mean 10.7 ms = 94 Hz, what the log holds). NaN with fewer than two
    stamps.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.shape[0] < 2:
        return float("nan")
    dt = np.diff(t)
    return _regular_mean(dt, median(dt), regular_factor)


def _regular_mean(dt: np.ndarray, med: float, regular_factor: float = 1.5) -> float:
    """:func:`sample_interval` from the intervals ``dt`` and their median ``med``."""
    if not med > 0:
        return float("nan")
    r = dt[dt <= regular_factor * med]
    return float(r.sum() / r.shape[0])  # np.mean's sum and division, without its overhead


def clean_times(name: str, t, *, gap_factor: float = 3.0, spike_s: float = 1.0):
    """Keep a strictly increasing subsequence of time stamps and report what was removed.

    1. Single-sample *spikes* — a stamp more than ``spike_s`` after its predecessor
       whose successor is earlier again, or any stamp later than both of its next
       two while its neighbours are in order — are dropped (a glitch, not a gap).
    2. Every stamp not later than the latest stamp kept so far is dropped
       (time going backwards or repeating) — reported, not hidden. (A boot clock
       that resets and stays reset is split into boot sessions by the loaders
       before this runs; see :func:`steadyaim.io.logs._assemble.boot_sessions`.)
    3. Intervals longer than ``gap_factor`` times the median interval are
       reported as gaps (and kept).

    Parameters
    ----------
    name : str
        Stream name, for the report.
    t : array_like, shape (M,)
        Time stamps, s (NaN stamps are dropped and counted as backwards).

    Returns
    -------
    keep : ndarray, shape (M,), bool
    stats : StreamStats
    """
    t = np.asarray(t, dtype=np.float64)
    m = t.shape[0]
    if m >= 2:
        d = t[1:] - t[:-1]
        if d.min() > 0 and np.isfinite(t[0]) and np.isfinite(t[-1]):
            # the common case: finite and strictly increasing (a NaN would make the min
            # NaN), nothing to drop — what the steps below find, without them
            return np.ones(m, dtype=bool), _stats(name, t, d, 0, 0, gap_factor)
    ok = np.isfinite(t)
    spikes = np.zeros(m, dtype=bool)
    if m >= 3:
        d = np.diff(t)  # d[k - 1]: into stamp k, d[k]: out of it
        spikes[1:-1] = (d[:-1] > spike_s) & (d[1:] < 0) & (t[2:] > t[:-2])
        # a stamp ahead of its next two while its neighbours are in order is the odd one
        # out, however small the jump: drop it alone, not every later sample it overtook
        spikes[1:-2] |= (d[1:-1] < 0) & (t[2:-1] > t[:-3]) & (t[1:-2] > t[3:])
    cand = ok & ~spikes
    tc = np.where(cand, t, -np.inf)
    prev_max = np.maximum.accumulate(np.concatenate(([-np.inf], tc[:-1])))
    keep = cand & (t > prev_max)
    tk = t[keep]
    n_spikes = int(spikes.sum())
    return keep, _stats(name, tk, tk[1:] - tk[:-1], int(m - keep.sum() - n_spikes), n_spikes,
                        gap_factor, raw_count=m)


def _stats(name: str, tk, dt, n_back: int, n_spikes: int, gap_factor: float,
           raw_count: int | None = None) -> StreamStats:
    """:func:`clean_times`' report of the kept stamps ``tk`` (intervals ``dt``)."""
    n = tk.shape[0]
    if n >= 2:
        med = median(dt)
        rate = 1.0 / _regular_mean(dt, med) if med > 0 else float("nan")
        big = np.flatnonzero(dt > gap_factor * med)
        gaps = tuple((float(tk[i]), float(dt[i])) for i in big)
    else:
        rate, gaps = float("nan"), ()
    return StreamStats(
        name=name,
        count=int(n),
        raw_count=int(n if raw_count is None else raw_count),
        start=float(tk[0]) if n else float("nan"),
        end=float(tk[-1]) if n else float("nan"),
        rate_hz=rate,
        n_backwards=n_back,
        n_spikes=n_spikes,
        gaps=gaps,
    )


def _time_warning(label: str, s: StreamStats) -> list[str]:
    out = []
    if s.n_backwards:
        out.append(
            f"{label} ({s.name}): {s.n_backwards} sample(s) dropped whose time stamp went "
            "backwards or repeated"
        )
    if s.n_spikes:
        out.append(
            f"{label} ({s.name}): {s.n_spikes} sample(s) dropped whose time stamp spiked forward"
        )
    return out


# ---------------------------------------------------------------------------
# GPS


def _enu_step(lat0, lon0, alt0, lat1, lon1, alt1):
    """Small-distance horizontal and vertical step between two fixes, m (spherical Earth)."""
    r = 6_371_000.0
    dn = np.deg2rad(lat1 - lat0) * r
    de = (
        wrap_angle(np.deg2rad(lon1 - lon0))
        * r
        * np.cos(np.deg2rad(0.5 * (lat0 + lat1)))
    )
    return np.hypot(de, dn), np.abs(alt1 - alt0)


def flag_gps(
    time,
    lat_deg,
    lon_deg,
    alt_m,
    fix_type,
    *,
    max_speed: float = 150.0,
    max_climb: float = 60.0,
    recover_after: int = 5,
) -> np.ndarray:
    """Flag each GPS fix: usable, no 3-D fix, zero position, or an implausible jump.

    A fix is compared with the last *accepted* fix: a horizontal speed above
    ``max_speed`` (m/s) or a vertical one above ``max_climb`` (m/s) between them
    is a jump. If ``recover_after`` consecutive jumping fixes agree with each
    other, the track is taken to have moved (the earlier anchor was the bad one)
    and they are accepted from then on.

    Parameters
    ----------
    time, lat_deg, lon_deg, alt_m : array_like, shape (M,)
    fix_type : array_like, shape (M,), int
        -1 (unknown) is treated as a 3-D fix.

    Returns
    -------
    flag : ndarray, shape (M,), int
        :data:`GPS_OK`, :data:`GPS_NO_FIX`, :data:`GPS_ZERO`, :data:`GPS_JUMP` or
        :data:`GPS_RANGE` (a coordinate out of range or NaN).
    """
    t = np.asarray(time, dtype=np.float64)
    la = np.asarray(lat_deg, dtype=np.float64)
    lo = np.asarray(lon_deg, dtype=np.float64)
    al = np.asarray(alt_m, dtype=np.float64)
    ft = np.asarray(fix_type)
    flag = np.full(t.shape, GPS_OK, dtype=np.int8)
    flag[(ft >= 0) & (ft < 3)] = GPS_NO_FIX
    bad = ~(np.isfinite(la) & np.isfinite(lo) & np.isfinite(al)) | (np.abs(la) > 90)
    bad |= (lo < -180) | (lo >= 360)
    flag[(flag == GPS_OK) & bad] = GPS_RANGE  # "latitude 999" is out of range, not zero
    flag[(flag == GPS_OK) & (la == 0) & (lo == 0)] = GPS_ZERO
    ok = np.flatnonzero(flag == GPS_OK)
    start = 0
    if ok.shape[0] > 1:
        # each fix against the one before, all at once: up to the first step that is not
        # plausible with room to spare (1e-9 relative: the array arithmetic may round
        # differently from the scalar one below in the last bit), the loop would accept
        # every fix, each becoming the anchor; it starts there
        i0, i1 = ok[:-1], ok[1:]
        dts = np.maximum(t[i1] - t[i0], 1e-3)
        hs, vs = _enu_step(la[i0], lo[i0], al[i0], la[i1], lo[i1], al[i1])
        fine = (hs / dts <= max_speed * (1 - 1e-9)) & (vs / dts <= max_climb * (1 - 1e-9))
        if fine.all():
            return flag
        start = int(np.argmin(fine))  # the first step that is not
    anchor = -1
    pending: list[int] = []
    for i in ok[start:].tolist():
        if anchor < 0:
            anchor = i
            continue
        dt = max(t[i] - t[anchor], 1e-3)
        h, v = _enu_step(la[anchor], lo[anchor], al[anchor], la[i], lo[i], al[i])
        if h / dt <= max_speed and v / dt <= max_climb:
            anchor = i
            pending = []
            continue
        flag[i] = GPS_JUMP
        if pending:
            j = pending[-1]
            dtp = max(t[i] - t[j], 1e-3)
            hp, vp = _enu_step(la[j], lo[j], al[j], la[i], lo[i], al[i])
            if not (hp / dtp <= max_speed and vp / dtp <= max_climb):
                pending = []
        pending.append(i)
        if len(pending) >= recover_after:
            flag[pending] = GPS_OK
            anchor = i
            pending = []
    return flag


def bracketed(t_query, t, max_gap: float) -> np.ndarray:
    """Where a query time is a sample time of ``t`` (increasing) or lies between two samples
    at most ``max_gap`` apart (no extrapolation)."""
    j = np.searchsorted(t, t_query, side="left")  # t[j-1] < tq <= t[j]
    jr = np.clip(j, 0, t.shape[0] - 1)
    jl = np.clip(j - 1, 0, t.shape[0] - 1)
    return (t[jr] == t_query) | ((j > 0) & (j < t.shape[0]) & ((t[jr] - t[jl]) <= max_gap))


def interpolate_positions(t_query, gps: GpsFixes, *, max_gap: float):
    """Usable GPS fixes linearly interpolated onto ``t_query``.

    A query time gets a position only where :func:`bracketed` by usable fixes.

    Returns
    -------
    lat_deg, lon_deg, alt_m : ndarray, shape (N,)
        NaN where not valid.
    valid : ndarray, shape (N,), bool
    """
    tq = np.asarray(t_query, dtype=np.float64)
    u = gps.usable
    tg = gps.time[u]
    n = tq.shape[0]
    nan = np.full(n, np.nan)
    if tg.shape[0] == 0:
        return nan, nan.copy(), nan.copy(), np.zeros(n, dtype=bool)
    lon_unwrapped = np.rad2deg(np.unwrap(np.deg2rad(gps.lon_deg[u])))
    valid = bracketed(tq, tg, max_gap)
    lat = np.where(valid, np.interp(tq, tg, gps.lat_deg[u]), np.nan)
    lon = np.interp(tq, tg, lon_unwrapped)
    lon = np.where(valid, wrap_angle(lon, degrees=True), np.nan)
    alt = np.where(valid, np.interp(tq, tg, gps.alt_m[u]), np.nan)
    return lat, lon, alt, valid
