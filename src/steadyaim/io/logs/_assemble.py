"""Assembly of a :class:`FlightLog` from the records a format reader returns — written once.

Every loader is a format-specific **record reader** (``read_dataflash``, ``read_tlog``,
``read_ulog``, ``read_dji_csv``: a :class:`LogRecords` of plain arrays, times already on
one monotonic timeline) run by :func:`read_log` (path checks, third-party prints captured,
library exceptions as one-line :class:`LogFormatError`), then the shared :func:`assemble`:
time-stamp clean-up per stream, GPS screening, positions and their altitude source on the
attitude times (the rule: docs/replay.md#altitude-which-source-by-which-rule, tolerance
:data:`FUSED_ALT_TOLERANCE_M`), boot sessions, gimbal attitude in the geographic frame.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import io
import os
import re
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from steadyaim.conventions import DEFAULT_SEQUENCE
from steadyaim.geometry.rotations import (
    attitude_from_quat,
    euler_from_matrix,
    wrap_angle,
)
from steadyaim.io.logs._series import (
    GPS_FLAG_NAMES,
    GPS_OK,
    FlightLog,
    GimbalSeries,
    GpsFixes,
    LogFormatError,
    RateSeries,
    StreamStats,
    _time_warning,
    bracketed,
    clean_times,
    flag_gps,
    interpolate_positions,
    median,
)

__all__ = [
    "LogRecords",
    "assemble",
    "read_log",
    "captured_output",
    "boot_sessions",
    "unexplained_drops",
    "place_sessions",
    "gimbal_device_record",
    "padding_offset",
    "without_padding",
    "PADDING_RUN",
    "FUSED_ALT_TOLERANCE_M",
    "ALT_SOURCES",
]

#: A run of at least this many zero bytes is padding (a file preallocated, or zero-filled to
#: a size: a card image, a sparse copy): no log format holds one (every DataFlash record and
#: MAVLink packet starts with a magic byte, a ULog message with its non-zero size). Readers
#: stop at the first one (:func:`without_padding`).
PADDING_RUN = 1 << 16
#: :func:`padding_offset` reads this much at a time, bytes.
_PADDING_CHUNK = 1 << 22

#: A fused altitude further than this (median, m) from the GPS altitude is not MSL: rejected.
FUSED_ALT_TOLERANCE_M = 10.0

#: Values of ``FlightLog.alt_source``.
ALT_SOURCES = {
    "gps_msl": "GPS fix, altitude above mean sea level",
    "fused_msl": "the autopilot's fused position estimate, altitude above mean sea level",
    "takeoff_msl+height": "DJI CSV: takeoff altitude (DETAILS.takeOffAltitude; Airdata: "
    "altitude_above_seaLevel - height_above_takeoff) + barometric height above takeoff",
    "height_above_takeoff": "DJI CSV without a takeoff altitude (or Litchi): height above the "
    "takeoff point",
    "none": "no position",
}


@dataclass
class LogRecords:
    """What a record reader returns: arrays of the needed message types, nothing cleaned yet.

    Times of every stream are seconds on **one monotonic timeline**: the log's own
    boot clock for the first boot session, later sessions shifted onto it (see
    :func:`place_sessions`).

    Attributes
    ----------
    att_time, C_body_from_geo
        Attitude samples, (M,) s and (M, 3, 3).
    att_session : (M,) int or None
        Boot session of each attitude sample (None: one session).
    sessions : list of dict
        Per session: ``index``, ``shift_s`` (timeline = boot clock + shift),
        ``placed_by`` (how the shift was found).
    gps : dict or None
        ``time, lat_deg, lon_deg, alt_m, fix_type, n_sats, source``.
    fused : dict or None
        The autopilot's fused position: ``time, lat_deg, lon_deg, alt_m, source``
        (altitude as the message declares it, MSL).
    gyro : dict or None
        ``time, rates_body, source``.
    gimbals : list of dict
        One per gimbal device: ``time, yaw, pitch, roll, frame, source, device``
        and optionally ``delta_yaw`` (earth yaw minus vehicle-frame yaw, rad),
        ``same_record`` (logged in the attitude records).
    att_name : str
        The attitude stream's name in warnings and stream statistics; default: the
        first word of ``attitude_source``.
    alt_label : str
        :data:`ALT_SOURCES` key for the GPS altitudes (``"gps_msl"``; DJI: its datum).
    """

    path: str
    fmt: str
    att_time: np.ndarray
    C_body_from_geo: np.ndarray
    attitude_source: str
    att_name: str = ""
    att_session: np.ndarray | None = None
    sessions: list = field(default_factory=list)
    gps: dict | None = None
    position_same_record: bool = False
    fused: dict | None = None
    gyro: dict | None = None
    gimbals: list = field(default_factory=list)
    dropouts: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    max_position_gap: float | None = None
    alt_label: str = "gps_msl"

    def __post_init__(self):
        if not self.att_name:
            self.att_name = self.attitude_source.split(" ")[0]


# ---------------------------------------------------------------------------
# the preamble: open, capture what the libraries print, one-line errors


_CAPTURE_LOCK = threading.Lock()
_CAPTURE: dict = {"depth": 0}
#: the process's capture file, kept empty between captures (``pid: file``; a forked child
#: makes its own: the inherited one shares its parent's file offset)
_CAPTURE_FILE: dict = {}


def _capture_file():
    """This process's capture file (created on first use, a few tens of µs a load saved)."""
    f = _CAPTURE_FILE.get(os.getpid())
    if f is None:
        _CAPTURE_FILE.clear()
        f = _CAPTURE_FILE[os.getpid()] = tempfile.TemporaryFile(mode="w+b")
    return f


@functools.lru_cache(maxsize=1)
def _libc():
    """The C library (its ``fflush``), loaded once."""
    return ctypes.CDLL(None)


#: held while a loader runs captured: threads take turns (see :func:`captured_output`)
_TURN = threading.RLock()


def _capture_start() -> tuple[int, int]:
    """Enter the process-wide capture (set it up if first); return where this entrant starts."""
    with _CAPTURE_LOCK:
        st = _CAPTURE
        if st["depth"] == 0:
            st["buf"] = io.StringIO()
            st["py"] = (sys.stdout, sys.stderr)
            st["saved"], st["tmp"] = [], None
            try:
                sys.stdout.flush()
                sys.stderr.flush()
                st["tmp"] = _capture_file()
                st["saved"] = [os.dup(1), os.dup(2)]
                os.dup2(st["tmp"].fileno(), 1)
                os.dup2(st["tmp"].fileno(), 2)
            except (OSError, ValueError, AttributeError):  # no real fds: Python level only
                for fd in st["saved"]:
                    os.close(fd)
                st["saved"] = []
            sys.stdout = sys.stderr = st["buf"]
        st["depth"] += 1
        tmp_pos = os.fstat(st["tmp"].fileno()).st_size if st["tmp"] is not None else 0
        return tmp_pos, len(st["buf"].getvalue())


def _capture_end(start: tuple[int, int]) -> str:
    """Leave the capture (tear it down if last); return what was written since ``start``."""
    with _CAPTURE_LOCK:
        st = _CAPTURE
        if st["saved"]:
            with contextlib.suppress(Exception):
                _libc().fflush(None)  # C stdio buffers
        text = ""
        if st["tmp"] is not None:
            end = os.fstat(st["tmp"].fileno()).st_size
            text = os.pread(st["tmp"].fileno(), end - start[0], start[0]).decode("utf-8", "replace")
        text += st["buf"].getvalue()[start[1]:]
        st["depth"] -= 1
        if st["depth"] == 0:
            sys.stdout, sys.stderr = st["py"]
            if st["saved"]:
                os.dup2(st["saved"][0], 1)
                os.dup2(st["saved"][1], 2)
                for fd in st["saved"]:
                    os.close(fd)
            if st["tmp"] is not None:  # emptied for the next capture
                os.ftruncate(st["tmp"].fileno(), 0)
                os.lseek(st["tmp"].fileno(), 0, os.SEEK_SET)
            _CAPTURE.clear()
            _CAPTURE["depth"] = 0
        return text


@contextlib.contextmanager
def captured_output() -> Iterator[list[str]]:
    """Capture everything written to stdout and stderr, by Python *and* by C code (pymavlink's
    indexer writes to fd 2): the lines are appended to the yielded list when the block ends.
    Threads take turns inside the block, so each gets exactly its own library's output;
    nested blocks of one thread share the capture (docs/replay.md#robustness).
    """
    lines: list[str] = []
    with _TURN:
        start = _capture_start()
        try:
            yield lines
        finally:
            text = _capture_end(start)
            lines.extend(ln.strip() for ln in text.splitlines() if ln.strip())


#: Values of a format's ``reader=`` (DataFlash and tlog: a compiled reader and pymavlink).
READERS = ("auto", "fast", "pymavlink")


def reader_choice(reader, env: str, fmt: str) -> str:
    """``reader`` (None: ``$env``, else ``"auto"``), checked against :data:`READERS`;
    ``ValueError`` naming ``fmt`` and where the bad value came from."""
    how = reader if reader is not None else (os.environ.get(env) or "auto")
    if how not in READERS:
        src = "reader=" if reader is not None else f"${env}"
        raise ValueError(f"{fmt} reader {how!r} ({src}): choose one of {', '.join(READERS)}")
    return how


def padding_offset(path, *, run: int = PADDING_RUN) -> int | None:
    """Offset of the first run of at least ``run`` zero bytes in the file ``path`` (None:
    none). Read in chunks up to there: a valid log padded to 1 GiB costs its own size plus
    one chunk, a sparse file's hole is never read through."""
    zeros = bytes(run)
    with open(os.fspath(path), "rb", buffering=0) as f:
        pos = 0
        while True:
            f.seek(pos)
            chunk = f.read(_PADDING_CHUNK + run - 1)  # overlapping: a run across chunks too
            i = chunk.find(zeros)
            if i >= 0:
                return pos + i
            if len(chunk) < _PADDING_CHUNK + run - 1:
                return None
            pos += _PADDING_CHUNK


@contextlib.contextmanager
def without_padding(path, what: str = "log") -> Iterator[tuple[str, list[str]]]:
    """``(file to read, warnings)`` for the log ``path``: ``path`` itself, or where a run of
    padding (:data:`PADDING_RUN` zero bytes) starts at offset X, a temporary copy of its
    first X bytes (removed afterwards) and the warning that says what was left unread — the
    one rule every log reader (``info``, ``replay``, ``ahrs``) applies. A file that is
    padding from its first byte is a :class:`LogFormatError`."""
    p = os.fspath(path)
    at = padding_offset(p)
    if at is None:
        yield p, []
        return
    size = os.path.getsize(p)
    if at == 0:
        raise LogFormatError(f"{p}: no {what} data: the file starts with a run of zero bytes "
                             f"(padding; {size} bytes in all)")
    warn = (f"padding: the {size - at} byte(s) from offset {at} on start with a run of "
            f"{PADDING_RUN} or more zero bytes and are not read (a preallocated or zero-filled "
            "file); the log ends there")
    suffix = os.path.splitext(p)[1]
    fd, tmp = tempfile.mkstemp(prefix="steadyaim-log-", suffix=suffix)
    try:
        with open(p, "rb") as src, os.fdopen(fd, "wb") as dst:
            left = at
            while left > 0:
                buf = src.read(min(left, _PADDING_CHUNK))
                if not buf:
                    break
                dst.write(buf)
                left -= len(buf)
        try:
            yield tmp, [warn]
        except ValueError as e:  # LogFormatError too: the messages name the file given
            if tmp not in str(e):
                raise
            raise type(e)(str(e).replace(tmp, p)) from None
    finally:
        with contextlib.suppress(OSError):
            os.remove(tmp)


def read_log(
    path,
    what: str,
    reader: Callable[..., LogRecords],
    *,
    progress=None,
    summarize: Callable[[list[str]], list[str]] | None = None,
) -> FlightLog:
    """The shared preamble: run ``reader(path, progress=...)`` and :func:`assemble` its records.

    ``progress(100, 100)`` is called when the reader is done (readers report their percent
    on the way). Third-party prints become warnings: the lines, grouped
    (:func:`group_printed`), and what ``summarize`` reads from them (e.g. the corrupted byte
    range); any other exception than :class:`LogFormatError` becomes one
    (``f"{path}: cannot parse {what}: ..."``).
    """
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(f"no such file: {p}")
    try:
        with without_padding(p, what) as (src, pad), captured_output() as printed:
            rec = reader(src, progress=progress)
            if progress:
                progress(100, 100)
            if src != p:
                rec.path = p
                rec.warnings[:0] = pad
    except LogFormatError:
        raise
    except Exception as e:  # the libraries raise anything on damaged input
        raise LogFormatError(f"{p}: cannot parse {what}: {type(e).__name__}: {e}") from None
    if printed:
        if summarize:
            rec.warnings.extend(summarize(printed))
        rec.warnings.extend(group_printed(printed))
    return assemble(rec)


def construct_closing(cls, *args, **kwargs):
    """``cls(*args, **kwargs)`` for a pymavlink reader class; when its constructor fails on
    a damaged file, the file and memory map it had opened by then (``data_map``,
    ``filehandle`` / ``f``) are closed before the error goes on: the caller never gets an
    object it could close, and pymavlink keeps a reference to it. The traceback's
    pymavlink frames are cleared first: their locals (numpy views of the map, from
    DFReader's fast indexer) would keep the map from closing."""

    class _Closing(cls):
        def __init__(self, *a, **k):
            try:
                super().__init__(*a, **k)
            except BaseException as e:
                import traceback

                traceback.clear_frames(e.__traceback__.tb_next if e.__traceback__ else None)
                for name in ("data_map", "filehandle", "f"):
                    obj = getattr(self, name, None)
                    if obj is not None:
                        try:
                            obj.close()
                        except BufferError:  # still exported elsewhere: garbage collection
                            pass
                raise

    _Closing.__name__ = _Closing.__qualname__ = cls.__name__
    return _Closing(*args, **kwargs)


def group_printed(lines: list[str], source: str = "parser", limit: int = 20,
                  counts: list[int] | None = None) -> list[str]:
    """Printed lines as warnings ``"<source>: <line>"``: lines alike but for their numbers
    are one warning (the first, with ``(and N similar)``), at most ``limit`` kinds — the
    same words as the CLI's own capture (``cli/_inputs.captured_output``). ``counts``: how
    often each line was printed (the fast DataFlash reader counts them; default once)."""
    groups: dict[str, list] = {}
    for line, n in zip(lines, counts or [1] * len(lines)):
        g = groups.setdefault(re.sub(r"\d+", "#", line), [line, 0])
        g[1] += n
    out = []
    for k, (first, count) in enumerate(groups.values()):
        if k == limit:
            out.append(f"{source}: {len(groups) - limit} more kind(s) of message not shown")
            break
        out.append(f"{source}: {first}" + (f" (and {count - 1} similar)" if count > 1 else ""))
    return out


# ---------------------------------------------------------------------------
# gimbal devices: MAVLink GIMBAL_DEVICE_ATTITUDE_STATUS (tlog) and its PX4 topic (ULog)

_YAW_LOCK = 16  # GIMBAL_DEVICE_FLAGS_YAW_LOCK
_YAW_IN_VEHICLE_FRAME = 32  # GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
_YAW_IN_EARTH_FRAME = 64  # GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME


def _gimbal_device_earth_frame(flags) -> np.ndarray:
    """Per ``GIMBAL_DEVICE_ATTITUDE_STATUS``: is the quaternion's yaw relative to North?

    The explicit frame flags win; ``YAW_LOCK`` decides only when neither is set
    (a yaw-locked gimbal may still report its attitude in the vehicle frame).
    """
    f = np.asarray(flags, dtype=np.int64)
    explicit = (f & (_YAW_IN_VEHICLE_FRAME | _YAW_IN_EARTH_FRAME)) != 0
    return np.where(explicit, (f & _YAW_IN_EARTH_FRAME) != 0, (f & _YAW_LOCK) != 0)


def gimbal_device_record(time, q_wxyz, flags, delta_yaw, *, device: str, source: str) -> dict:
    """One gimbal device's ``GIMBAL_DEVICE_ATTITUDE_STATUS`` samples as a
    :attr:`LogRecords.gimbals` entry: ``q_wxyz`` (M, 4) rotates the camera's FRD axes into
    NED or into the vehicle-heading frame as ``flags`` say (``"earth"`` / ``"body"`` when
    every sample agrees, else ``"unknown"``); ``delta_yaw`` (M,) rad or None is kept for a
    body-frame device (:func:`assemble` turns its yaw to the earth frame with it)."""
    y, pt, rl = euler_from_matrix(
        attitude_from_quat(q_wxyz, order="wxyz"), sequence=DEFAULT_SEQUENCE
    )
    earth = _gimbal_device_earth_frame(flags)
    frame = "earth" if earth.all() else ("body" if not earth.any() else "unknown")
    return dict(
        time=time, yaw=y, pitch=pt, roll=rl, frame=frame, device=device,
        delta_yaw=delta_yaw if frame == "body" else None, source=source,
    )


# ---------------------------------------------------------------------------
# boot sessions


#: Without a log header to show it (a tlog), a boot clock that falls back restarts only if it
#: lands within this many seconds of zero: an autopilot's first messages after a reboot.
NEAR_ZERO_S = 120.0


def boot_sessions(boot, *, min_drop_s: float = 2.0, restart=None,
                  near_zero_s: float = NEAR_ZERO_S) -> np.ndarray:
    """Boot-session index (M,) of each boot-clock stamp ``boot`` (M,) s in file order (NaN:
    no time; such a record joins the session of the latest timed one before it).

    A new session starts where the boot clock falls more than ``min_drop_s`` below the
    latest time of the current session **and stays there** (the next stamp is below it
    too) **with evidence of a restart**: ``restart`` (M,) bool, where the reader saw a new
    log begin just before the stamp (DataFlash: the FMT record that defines FMT, the first
    record of every log), or without such a mask (None) the clock landing within
    ``near_zero_s`` of zero. A fall without that evidence is damage, not a reboot: it is
    left to :func:`clean_times` (and counted by :func:`unexplained_drops`).
    """
    b = np.asarray(boot, dtype=np.float64)
    m = b.shape[0]
    out = np.zeros(m, dtype=np.int64)
    fin = np.flatnonzero(np.isfinite(b))
    bf = b[fin]
    if bf.shape[0] < 2 or not np.any(bf[1:] < np.maximum.accumulate(bf)[:-1] - min_drop_s):
        # no stamp falls min_drop_s below every earlier one: one session (the loop below
        # would find none: its running top is this running maximum until a session starts)
        return out
    ok = (np.ones(m, dtype=bool) if restart is None else np.asarray(restart, dtype=bool)) & (
        (b <= near_zero_s) if restart is None else True)
    k, top = 0, -np.inf
    for j, i in enumerate(fin.tolist()):
        t = b[i]
        if t < top - min_drop_s:
            nxt = b[fin[j + 1]] if j + 1 < fin.shape[0] else t
            if nxt < top - min_drop_s and ok[i]:
                k += 1
                top = t
        elif t > top:
            top = t
        out[i] = k
    # records without a time belong to the session of the latest timed record before them
    if fin.shape[0] and fin.shape[0] < m:
        idx = np.maximum(np.searchsorted(fin, np.arange(m), side="right") - 1, 0)
        out = out[fin[idx]]
    return out


def unexplained_drops(boot, session, *, min_drop_s: float = 2.0) -> int:
    """How often the boot clock ``boot`` (M,) s falls more than ``min_drop_s`` below the
    previous stamp of the same boot ``session`` (M,) and stays there: a clock that jumped
    (damage: flipped bytes in a time field), not a restart (:func:`boot_sessions`)."""
    b = np.asarray(boot, dtype=np.float64)
    s = np.asarray(session)
    fin = np.isfinite(b)
    b, s = b[fin], s[fin]
    if b.shape[0] < 3:
        return 0
    fall = (b[1:-1] < b[:-2] - min_drop_s) & (b[2:] < b[:-2] - min_drop_s)
    return int((fall & (s[1:-1] == s[:-2])).sum())


def place_sessions(session, boot, ref=None, *, min_gap_s: float = 1.0) -> list[dict]:
    """Boot sessions (``session``, ``boot`` (M,) s) on one monotonic timeline, ``timeline =
    boot + shift_s``: per session a dict ``index, shift_s, boot_start_s, boot_end_s,
    placed_by``.

    Session 0 keeps its boot clock. A later session's shift is the median of ``ref - boot``
    over it minus that of session 0, ``ref`` (M,) a clock that runs across reboots (a
    tlog's receive wall clock, GPS time; NaN: none for that record). Without a reference,
    or if it would overlap the previous session, it starts ``min_gap_s`` after that one.
    """
    s = np.asarray(session, dtype=np.int64)
    b = np.asarray(boot, dtype=np.float64)
    r = np.full(b.shape, np.nan) if ref is None else np.asarray(ref, dtype=np.float64)
    out: list[dict] = []
    off0 = None
    prev_end = -np.inf
    for k in range(int(s.max()) + 1 if s.size else 1):
        sel = (s == k) & np.isfinite(b)
        bk = b[sel]
        if bk.size == 0:
            continue
        both = sel & np.isfinite(r)
        off = median(r[both] - b[both]) if both.any() else None
        if k == 0 or not out:
            shift, how = 0.0, "its own boot clock"
            off0 = off
        elif off is not None and off0 is not None:
            shift, how = off - off0, "reference clock"
        else:
            shift, how = None, ""
        lo, hi = float(bk.min()), float(bk.max())
        if shift is None or lo + shift <= prev_end:
            if shift is not None:
                how = "after the previous session (the reference clock would overlap it)"
            else:
                how = f"{min_gap_s:g} s after the previous session (no reference clock)"
            shift = prev_end + min_gap_s - lo
        out.append(
            {
                "index": k,
                "shift_s": float(shift),
                "boot_start_s": lo,
                "boot_end_s": hi,
                "placed_by": how,
            }
        )
        prev_end = hi + shift
    return out


def shift_times(boot, session, sessions: list[dict]) -> np.ndarray:
    """Timeline times of boot-clock stamps: ``boot + sessions[session]["shift_s"]``."""
    b = np.asarray(boot, dtype=np.float64)
    s = np.asarray(session, dtype=np.int64)
    shift = np.zeros(int(max([d["index"] for d in sessions], default=0)) + 1)
    for d in sessions:
        shift[d["index"]] = d["shift_s"]
    return b + shift[np.clip(s, 0, shift.shape[0] - 1)]


# ---------------------------------------------------------------------------
# assembly


def _clean(source, t, label, key, warns, streams) -> np.ndarray:
    """:func:`clean_times` of one stream: its warnings and ``streams[key]`` recorded, the
    mask of the kept samples returned."""
    keep, st = clean_times(source, t)
    warns += _time_warning(label, st)
    streams[key] = st
    return keep


def _max_gap(t, floor: float = 2.0) -> float:
    """Longest interval interpolated over: five median intervals of ``t``, at least ``floor``."""
    med = median(t[1:] - t[:-1]) if t.shape[0] > 1 else 1.0
    return max(floor, 5.0 * med)


def _interp_angle(t_query, t, a, max_gap):
    """Angle series ``a(t)`` (rad) linearly interpolated at ``t_query`` through its unwrap."""
    out = np.full(np.shape(t_query), np.nan)
    ok = np.isfinite(a)
    if ok.sum() < 1:
        return out
    t, a = t[ok], np.unwrap(a[ok])
    v = bracketed(t_query, t, max_gap)
    out[v] = np.interp(t_query[v], t, a)
    return out


def _gimbal_series(g: dict, att_t, att_yaw, streams, warns, key, same_keep) -> GimbalSeries:
    if g.get("same_record"):
        keep = same_keep
        streams[key] = replace(streams["attitude"], name=g.get("source", "gimbal"))
    else:
        label = f"gimbal {g.get('device', '')}".strip()
        keep = _clean(g.get("source", "gimbal"), g["time"], label, key, warns, streams)
    t, yaw, pitch, roll = (np.asarray(g[k], float)[keep] for k in ("time", "yaw", "pitch", "roll"))
    frame = g.get("frame", "unknown")
    az: np.ndarray | None
    el: np.ndarray | None
    if frame == "earth":
        az = wrap_angle(yaw)
        el = pitch.copy()
    elif frame == "body":
        # yaw relative to the vehicle heading, pitch/roll relative to the horizon (MAVLink
        # "vehicle frame", ArduPilot YawB): earth yaw = delta_yaw if logged, else heading + yaw
        dy = np.asarray(g["delta_yaw"], float)[keep] if g.get("delta_yaw") is not None else None
        heading = _interp_angle(t, att_t, att_yaw, _max_gap(att_t, 1.0))
        if dy is not None:
            heading = np.where(np.isfinite(dy), dy, heading)
        az = wrap_angle(heading + yaw)
        el = pitch.copy()
    else:
        az = el = None
    return GimbalSeries(
        t, yaw, pitch, roll, frame=frame, source=g.get("source", ""),
        device=str(g.get("device", "")), azimuth_geo=az, pitch_geo=el,
    )


def assemble(rec: LogRecords) -> FlightLog:
    """Clean the records of one log and assemble its :class:`FlightLog` (see the module doc).

    The stages, in order (each adds its warnings and stream statistics, in this order):
    the attitude (:func:`_attitude`), its boot sessions (:func:`_sessions`), positions
    from GPS (:func:`_gps_positions`), the fused position where GPS has none
    (:func:`_fill_from_fused`), gyro (:func:`_gyro`), gimbals (:func:`_gimbals`).
    """
    warns = list(rec.warnings)
    streams: dict[str, StreamStats] = {}
    t, C, keep = _attitude(rec, warns, streams)
    yaw, pitch, roll = euler_from_matrix(C, sequence=DEFAULT_SEQUENCE)
    sess, sessions = _sessions(rec, t, keep, warns)
    gps, pos = _gps_positions(rec, t, keep, warns, streams)
    fused_info = _fill_from_fused(rec, t, gps, pos, warns, streams)
    if not pos.valid.any():
        warns.append(
            "no usable position: every replay row will be invalid (give --position for a bench log)"
        )
    gyro = _gyro(rec, warns, streams)
    gimbals = _gimbals(rec, t, yaw, keep, warns, streams)
    meta = dict(rec.meta or {})
    if fused_info is not None:
        meta["fused_position"] = fused_info
    return FlightLog(
        path=str(rec.path),
        format=rec.fmt,
        time=t,
        C_body_from_geo=C,
        yaw=yaw,
        pitch=pitch,
        roll=roll,
        attitude_source=rec.attitude_source,
        lat_deg=pos.lat,
        lon_deg=pos.lon,
        alt_m=pos.alt,
        position_valid=pos.valid,
        gps=gps,
        gyro=gyro,
        gimbal=gimbals[0] if gimbals else None,
        gimbals=gimbals,
        streams=streams,
        dropouts=list(rec.dropouts),
        warnings=warns,
        meta=meta,
        session=sess,
        sessions=sessions,
        alt_source=pos.src.astype(str),
        euler_sequence=DEFAULT_SEQUENCE,
    )


@dataclass
class _Positions:
    """Positions on the attitude times: NaN and ``src`` ``"none"`` where not ``valid``."""

    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    valid: np.ndarray
    src: np.ndarray

    @classmethod
    def none(cls, n: int) -> _Positions:
        nan = np.full(n, np.nan)
        return cls(nan, nan, nan, np.zeros(n, dtype=bool), np.full(n, "none", dtype=object))

    def fill(self, where, lat, lon, alt, src: str) -> None:
        """Take ``lat, lon, alt`` (source ``src``) where ``where``."""
        self.lat = np.where(where, lat, self.lat)
        self.lon = np.where(where, lon, self.lon)
        self.alt = np.where(where, alt, self.alt)
        self.valid = self.valid | where
        self.src[where] = src


def _fixes(raw: dict, keep, default: str, fix_type, n_sats) -> GpsFixes:
    """The kept fixes of a position stream, flagged by :func:`flag_gps`."""
    cols = [np.asarray(raw[k], dtype=np.float64)[keep] for k in ("time", "lat_deg", "lon_deg",
                                                                   "alt_m")]
    return GpsFixes(*cols, fix_type, n_sats, flag_gps(*cols, fix_type), raw.get("source", default))


def _attitude(rec: LogRecords, warns, streams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(time, C_body_from_geo, keep)``: the attitude samples whose time stamps
    :func:`clean_times` keeps (``keep`` indexes the records)."""
    t = np.asarray(rec.att_time, dtype=np.float64)
    C = np.asarray(rec.C_body_from_geo, dtype=np.float64)
    if t.shape[0] == 0:
        raise LogFormatError(f"{rec.path}: no attitude samples ({rec.att_name})")
    keep = _clean(rec.att_name, t, "attitude", "attitude", warns, streams)
    return t[keep], C[keep], keep


def _sessions(rec: LogRecords, t, keep, warns) -> tuple[np.ndarray, list[dict]]:
    """Boot session of each kept attitude sample and, per session with samples, its
    placement (from the reader) with its sample count and span on the timeline."""
    sess = (
        np.zeros(t.shape[0], dtype=np.int64)
        if rec.att_session is None
        else np.asarray(rec.att_session, dtype=np.int64)[keep]
    )
    sessions = []
    for d in rec.sessions or [{"index": 0, "shift_s": 0.0, "placed_by": "its own boot clock"}]:
        sel = sess == d["index"]
        if not sel.any():
            continue
        sessions.append(
            dict(
                d,
                attitude_samples=int(sel.sum()),
                start_s=float(t[sel][0]),
                end_s=float(t[sel][-1]),
            )
        )
    if len(sessions) > 1:
        warns.append(
            f"{len(sessions)} boot sessions (the autopilot restarted): each keeps all its "
            "samples; later sessions placed on the first one's clock "
            + "; ".join(f"#{d['index']} by {d['placed_by']}" for d in sessions[1:])
        )
    return sess, sessions


def _gps_positions(rec: LogRecords, t, keep, warns, streams) -> tuple[GpsFixes | None, _Positions]:
    """The GPS fixes, screened by :func:`flag_gps`, and the usable ones on the attitude
    times: the fix of the same record (DJI) or interpolated between fixes."""
    pos = _Positions.none(t.shape[0])
    raw = rec.gps
    if raw is None or not len(raw["time"]):
        return None, pos
    if rec.position_same_record:
        gkeep = keep
        streams["gps"] = replace(streams["attitude"], name=raw.get("source", "gps"),
                                 raw_count=len(raw["time"]))
    else:
        gkeep = _clean(raw.get("source", "gps"), raw["time"], "GPS", "gps", warns, streams)
    gps = _fixes(raw, gkeep, "gps", np.asarray(raw["fix_type"]).astype(np.int64)[gkeep],
                 np.asarray(raw["n_sats"]).astype(np.int64)[gkeep])
    flag = gps.flag
    nf = {k: int((flag == v).sum()) for v, k in GPS_FLAG_NAMES.items() if v != GPS_OK}
    if any(nf.values()):
        warns.append(
            "GPS: not used: "
            + ", ".join(f"{c} fix(es) {k.replace('_', ' ')}" for k, c in nf.items() if c)
            + f" (of {flag.shape[0]})"
        )
    if rec.position_same_record:
        pos.fill(gps.usable, gps.lat_deg, gps.lon_deg, gps.alt_m, rec.alt_label)
    else:
        mg = _max_gap(gps.time) if rec.max_position_gap is None else rec.max_position_gap
        lat, lon, alt, valid = interpolate_positions(t, gps, max_gap=mg)
        pos.fill(valid, lat, lon, alt, rec.alt_label)
    return gps, pos


def _fill_from_fused(rec: LogRecords, t, gps, pos: _Positions, warns, streams) -> dict | None:
    """Fill the samples without a GPS position from the fused estimate, if its altitude
    agrees with GPS (the altitude rule of the module doc); ``pos`` is updated. Returns
    what was found (``meta["fused_position"]``), None without a fused stream."""
    if rec.fused is None or not len(rec.fused["time"]):
        return None
    fr = rec.fused
    fkeep = _clean(fr.get("source", "fused"), fr["time"], "fused position", "fused", warns,
                   streams)
    m = int(fkeep.sum())
    ffix = _fixes(fr, fkeep, "fused", np.full(m, -1), np.full(m, -1))
    flat, flon, falt, fvalid = interpolate_positions(t, ffix, max_gap=_max_gap(ffix.time))
    both = fvalid & pos.valid
    fused_info: dict = {"source": ffix.source, "samples": m, "used_rows": 0}
    accept = True
    if both.any():
        d = falt[both] - pos.alt[both]
        d_med = median(d)
        fused_info["minus_gps_alt_m"] = {
            "median": d_med,
            "max_abs": float(np.max(np.abs(d))),
            "rows": int(both.sum()),
        }
        if abs(d_med) > FUSED_ALT_TOLERANCE_M:
            accept = False
            warns.append(
                f"fused altitude ({ffix.source}) differs from GPS by {d_med:+.1f} m "
                f"(median over {int(both.sum())} rows): not MSL, not used"
            )
    fill = fvalid & ~pos.valid
    if accept and fill.any():
        if not (gps is not None and gps.usable.any()):
            warns.append(
                f"positions from the fused estimate ({ffix.source}) without GPS to check "
                "its altitude datum"
            )
        pos.fill(fill, flat, flon, falt, "fused_msl")
        fused_info["used_rows"] = int(fill.sum())
    fused_info["accepted"] = accept
    return fused_info


def _gyro(rec: LogRecords, warns, streams) -> RateSeries | None:
    """The gyro rates at the time stamps :func:`clean_times` keeps."""
    g = rec.gyro
    if g is None or not len(g["time"]):
        return None
    keep = _clean(g.get("source", "gyro"), g["time"], "gyro", "gyro", warns, streams)
    return RateSeries(np.asarray(g["time"])[keep].astype(float),
                      np.asarray(g["rates_body"])[keep].astype(float), g.get("source", ""))


def _gimbals(rec: LogRecords, t, yaw, keep, warns, streams) -> list[GimbalSeries]:
    """Every gimbal device's series (:func:`_gimbal_series`: in the geographic frame where
    its frame is known; a warning names those of unknown frame)."""
    gimbals = []
    raws = [g for g in rec.gimbals if g is not None and len(g["time"])]
    for i, g in enumerate(raws):
        key = "gimbal" if i == 0 else f"gimbal{i + 1}"
        gimbals.append(_gimbal_series(g, t, yaw, streams, warns, key, keep))
    unknown = [g for g in gimbals if g.frame == "unknown"]
    if unknown:
        warns.append(
            "gimbal attitude of unknown frame ("
            + ", ".join(g.source for g in unknown)
            + "): reported, not converted to the geographic frame"
        )
    return gimbals
