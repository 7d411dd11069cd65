"""MAVLink telemetry log (``.tlog``) reader, through pymavlink's ``mavmmaplog``.

A tlog is a sequence of ``(8-byte big-endian µs receive wall-clock stamp, MAVLink
packet)``. Only the vehicle's packets are used: the system that sent most attitude
messages, its attitude from the component that sent most of them (a gimbal controller
with the vehicle's system id may send its own ``ATTITUDE``). What is read from which
message, the time base of messages without ``time_boot_ms`` and the boot sessions (placed
by the wall clock): docs/replay.md#what-is-read-from-each-format and the sections after it.

Two message readers, one result (``reader=``, else ``$STEADYAIM_TLOG_READER``, else
``"auto"``): ``"fast"`` (:func:`steadyaim.io.logs.tlog_fast.read_records`, compiled, the
same messages as pymavlink's), ``"pymavlink"`` (its ``mavmmaplog``, message by message)
and ``"auto"`` (the fast reader; pymavlink where it refuses or fails, and for a file of at
most :data:`PY_READ_MAX_BYTES` while the fast reader's kernels are not loaded in the process).
"""

from __future__ import annotations

import functools
import math
import os
import struct
import sys
from collections import Counter, defaultdict

import numpy as np

from steadyaim.conventions import C_RFU_FROM_FRD
from steadyaim.geometry.rotations import attitude_from_quat, attitude_matrix
from steadyaim.io.logs._assemble import (
    READERS,
    LogRecords,
    boot_sessions,
    construct_closing,
    gimbal_device_record,
    place_sessions,
    read_log,
    reader_choice,
    shift_times,
)
from steadyaim.io.logs._series import FlightLog, LogFormatError

__all__ = ["load_tlog", "read_tlog", "walk_tlog", "READERS", "READER_ENV"]

_TYPES = [
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "GPS_RAW_INT",
    "GLOBAL_POSITION_INT",
    "MOUNT_STATUS",
    "GIMBAL_DEVICE_ATTITUDE_STATUS",
    "SYSTEM_TIME",
    "HEARTBEAT",
]
_ATT = ("ATTITUDE", "ATTITUDE_QUATERNION")
_MAV_AUTOPILOT_ARDUPILOTMEGA = 3
#: Environment variable giving the default ``reader`` (e.g. ``pymavlink`` to compare).
READER_ENV = "STEADYAIM_TLOG_READER"
#: ``"auto"`` reads a tlog up to this size with pymavlink while the fast reader's kernels are
#: not loaded: loading them costs a fresh process ~0.5 s, pymavlink ~0.3-0.7 µs a byte (as
#: :data:`steadyaim.io.logs.dataflash_fast.PY_SCAN_MAX_BYTES` does for DataFlash).
PY_READ_MAX_BYTES = 2**19


def _packet_size(data: bytes, off: int) -> int | None:
    """Length of the MAVLink packet starting at ``data[off]`` (None: not a packet start)."""
    magic = data[off]
    if magic == 0xFE and off + 1 < len(data):
        return 6 + data[off + 1] + 2
    if magic == 0xFD and off + 2 < len(data):
        return 10 + data[off + 1] + 2 + (13 if data[off + 2] & 0x01 else 0)
    return None


def walk_tlog(data: bytes) -> dict:
    """Walk ``(stamp, packet)`` records: complete packets, truncated tail, corrupt regions.

    Returns
    -------
    dict
        ``packets`` (complete records), ``end`` (offset after the last complete
        one), ``truncated`` (bytes of a last record cut by the end of the file),
        ``corrupt`` (list of ``(offset, bytes skipped)`` where no record started).
    """
    n = len(data)
    off, packets, corrupt = 0, 0, []
    skip_from = None
    while off + 9 < n:
        size = _packet_size(data, off + 8)
        if size is not None and 0 < struct.unpack_from(">Q", data, off)[0] < 4.2e15:
            if off + 8 + size > n:  # a well-formed start whose packet runs past the end
                break  # truncated
            if skip_from is not None:
                corrupt.append((skip_from, off - skip_from))
                skip_from = None
            off += 8 + size
            packets += 1
            continue
        if skip_from is None:
            skip_from = off
        off += 1
    if skip_from is not None:
        corrupt.append((skip_from, off - skip_from))
    return {"packets": packets, "end": off, "truncated": n - off, "corrupt": corrupt}


def _messages(m, size: int, progress) -> tuple[list[tuple], int]:
    """The :data:`_TYPES` messages of an open ``mavmmaplog``, as rows ``(type, sysid,
    compid, wall s, boot s or nan, msg)``, and how many were read (reading stops at the
    first message pymavlink cannot decode)."""
    rows: list[tuple] = []
    n = 0
    while True:
        try:
            msg = m.recv_match(type=_TYPES)
        except Exception:
            break
        if msg is None:
            break
        n += 1
        if progress and n % 2048 == 0:
            progress(min(95, round(100 * getattr(m, "offset", 0) / size)), 100)
        boot = getattr(msg, "time_boot_ms", None)
        rows.append(
            (
                msg.get_type(),
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                float(getattr(msg, "_timestamp", math.nan)),
                boot / 1e3 if boot is not None else math.nan,
                msg,
            )
        )
    return rows, n


def _fast_loaded() -> bool:
    """Whether this process has loaded (or compiled) the fast reader's kernels already."""
    mod = sys.modules.get("steadyaim.io.logs.tlog_fast")
    return mod is not None and bool(mod._read.signatures)


def read_tlog(path, *, progress=None, reader=None) -> LogRecords:
    """Record reader: the vehicle's needed MAVLink messages of a tlog, on one timeline.

    The stages, in order: check the stamp + packet sequence (:func:`_check_packets`),
    decode the messages (:func:`_decode_fast` or :func:`_decode`, by ``reader``: module
    doc), keep the vehicle's (:func:`_vehicle_rows`), put every row on one timeline
    (:func:`_timeline`), then the streams from the rows of each type (:func:`_attitude`,
    :func:`_gyro`, :func:`_positions`, :func:`_gimbal_devices`, :func:`_mounts`).
    """
    p = os.fspath(path)
    how = reader_choice(reader, READER_ENV, "tlog")
    with open(p, "rb") as f:
        data = f.read()
    if how == "auto" and len(data) <= PY_READ_MAX_BYTES and not _fast_loaded():
        how = "pymavlink"
    walk, warns = _check_packets(p, data, fast=how != "pymavlink")
    rows = None
    if how != "pymavlink":
        try:
            rows, n = _decode_fast(p, progress)
        except LogFormatError:  # refused: pymavlink reads it (auto), or says why
            if how == "fast":
                raise
        except Exception as e:  # a failure of the fast reader itself: say so, read it anyway
            if how == "fast":
                raise
            warns.append(f"the fast tlog reader failed ({type(e).__name__}: {e}); "
                         "read with pymavlink")
    if rows is None:
        rows, n = _decode(p, data, walk, progress)
    rows, sysid, compid = _vehicle_rows(p, rows, warns)
    time, session, sessions = _timeline(p, rows, compid)
    meta: dict = {"system_id": int(sysid), "component_id": int(compid), "messages_read": n,
                  "tlog_packets": walk["packets"]}
    by: dict[str, list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        by[r[0]].append(i)
    idx, C, source = _attitude(rows, by)
    gps_raw, fused = _positions(rows, by, time, compid)
    hb = [rows[i][5] for i in by.get("HEARTBEAT", []) if rows[i][2] == compid]
    if hb:
        meta["mav_type"] = int(hb[0].type)
        meta["autopilot"] = int(hb[0].autopilot)
    ardupilot = meta.get("autopilot") == _MAV_AUTOPILOT_ARDUPILOTMEGA
    return LogRecords(
        path=p,
        fmt="tlog",
        att_time=time[idx],
        C_body_from_geo=C,
        attitude_source=source,
        att_session=session[idx],
        sessions=sessions,
        gps=gps_raw,
        fused=fused,
        gyro=_gyro(rows, by, time),
        gimbals=_gimbal_devices(rows, by, time) + _mounts(rows, by, time, ardupilot),
        warnings=warns,
        meta=meta,
    )


def _check_packets(p: str, data: bytes, fast: bool = False) -> tuple[dict, list[str]]:
    """:func:`walk_tlog` of the file's bytes (``fast``: its compiled twin
    :func:`steadyaim.io.logs.tlog_fast.walk`) and the warnings it gives (truncation,
    corruption); :class:`LogFormatError` if not one packet is complete."""
    if fast:
        from steadyaim.io.logs.tlog_fast import walk as walk_fast

        packets, end, corrupt = walk_fast(np.frombuffer(data, dtype=np.uint8))
        walk = {"packets": int(packets), "end": int(end), "truncated": len(data) - int(end),
                "corrupt": [tuple(c) for c in corrupt.tolist()]}
    else:
        walk = walk_tlog(data)
    if walk["packets"] == 0:
        raise LogFormatError(
            f"{p}: telemetry log too short or damaged: no complete MAVLink packet in "
            f"{len(data)} byte(s)"
        )
    warns: list[str] = []
    if walk["corrupt"]:
        nb = sum(b for _, b in walk["corrupt"])
        warns.append(
            f"corrupted log: {nb} byte(s) in {len(walk['corrupt'])} place(s) are not "
            f"time-stamped MAVLink packets (first at offset {walk['corrupt'][0][0]}); skipped"
        )
    if walk["truncated"]:
        warns.append(
            f"log truncated: the last {walk['truncated']} byte(s) are an incomplete packet "
            "(the file was cut); ignored"
        )
    return walk, warns


def _decode(p: str, data: bytes, walk: dict, progress) -> tuple[list[tuple], int]:
    """The :data:`_TYPES` rows of the file through pymavlink's ``mavmmaplog`` (see
    :func:`_messages`); the map is closed before this returns."""
    from pymavlink import mavutil

    try:
        m = construct_closing(mavutil.mavmmaplog, p)
    except (AttributeError, IndexError, struct.error):  # pymavlink internals on damage
        raise LogFormatError(
            f"{p}: telemetry log too short or damaged: pymavlink cannot index its "
            f"{walk['packets']} complete packet(s) in {len(data)} byte(s)"
        ) from None
    try:  # the messages are decoded copies: nothing below needs the file or its map
        return _messages(m, max(len(data), 1), progress)
    finally:
        m.close()


@functools.lru_cache(maxsize=32)
def _record_type(typ: str, names: tuple):
    from collections import namedtuple

    return namedtuple(typ, names)


def _decode_fast(p: str, progress) -> tuple[list[tuple], int]:
    """The rows of :func:`_decode` (the same messages, values and order) through
    :func:`steadyaim.io.logs.tlog_fast.read_records`; each ``msg`` is a named tuple of
    the message's fields."""
    from steadyaim.io.logs.tlog_fast import read_records

    r = read_records(p, _TYPES)
    if progress:
        progress(50, 100)
    rows: list = [None] * len(r.order)
    for typ, cols in r.messages.items():
        names = [k for k in cols if not k.startswith("_")]
        msgs = map(_record_type(typ, tuple(names))._make,
                   zip(*(cols[k].tolist() for k in names)))
        boot = (cols["time_boot_ms"] / 1e3).tolist() if "time_boot_ms" in cols else None
        for j, (i, s, c, t, m) in enumerate(zip(cols["_seq"].tolist(), cols["_sysid"].tolist(),
                                                cols["_compid"].tolist(),
                                                cols["_timestamp"].tolist(), msgs)):
            rows[i] = (typ, s, c, t, boot[j] if boot is not None else math.nan, m)
    return rows, len(rows)


def _vehicle_rows(p: str, rows: list[tuple], warns: list[str]) -> tuple[list[tuple], int, int]:
    """The rows of the vehicle (the system that sent most attitude messages) and its
    system and attitude component ids; attitude rows of its other components (a gimbal
    controller's own ``ATTITUDE``) are dropped, with a warning."""
    counts = Counter(r[1] for r in rows if r[0] in _ATT)
    if not counts:
        raise LogFormatError(f"{p}: telemetry log has no ATTITUDE / ATTITUDE_QUATERNION messages")
    sysid = counts.most_common(1)[0][0]
    rows = [r for r in rows if r[1] == sysid]
    if len(counts) > 1:
        warns.append(f"several vehicles in the log (system ids {sorted(counts)}); using {sysid}")
    comps = Counter(r[2] for r in rows if r[0] in _ATT)
    compid = comps.most_common(1)[0][0]
    if len(comps) > 1:
        other = sorted(c for c in comps if c != compid)
        warns.append(
            f"attitude from component {compid} of system {sysid}; "
            f"{sum(comps[c] for c in other)} ATTITUDE message(s) of component(s) {other} ignored"
        )
        rows = [r for r in rows if r[0] not in _ATT or r[2] == compid]
    return rows, sysid, compid


def _timeline(p: str, rows: list[tuple], compid: int) -> tuple[np.ndarray, np.ndarray, list]:
    """``(time, session, sessions)`` of every row: the autopilot's boot clock, boot
    sessions placed by the receive wall clock (module doc)."""
    wall = np.array([r[3] for r in rows])
    boot = np.array([r[4] if r[2] == compid else math.nan for r in rows])
    ap = np.flatnonzero(np.isfinite(boot) & np.isfinite(wall))
    if ap.size == 0:
        raise LogFormatError(f"{p}: no autopilot message with a boot time (time_boot_ms)")
    s_ap = boot_sessions(boot[ap])
    sessions = place_sessions(s_ap, boot[ap], wall[ap])
    tl_ap = shift_times(boot[ap], s_ap, sessions)
    # every other row: the session of the latest autopilot row before it — or of the next
    # one, across a reboot, when its wall time is nearer that — and that row's time plus
    # the wall-clock time between them
    k_of = np.clip(np.searchsorted(ap, np.arange(len(rows)), side="right") - 1, 0, None)
    nxt = np.minimum(k_of + 1, ap.size - 1)
    across = (
        ~np.isfinite(boot)
        & (s_ap[nxt] != s_ap[k_of])
        & (wall > 0.5 * (wall[ap[k_of]] + wall[ap[nxt]]))
    )
    k_of = np.where(across, nxt, k_of)
    session = s_ap[k_of]
    time = np.where(
        np.isfinite(boot),
        shift_times(boot, session, sessions),
        tl_ap[k_of] + (wall - wall[ap[k_of]]),
    )
    before = np.arange(len(rows)) < ap[0]  # rows before the first autopilot time
    time[before] = tl_ap[0] + (wall[before] - wall[ap[0]])
    return time, session, sessions


def _attitude(rows: list[tuple], by: dict) -> tuple[np.ndarray, np.ndarray, str]:
    """``(row indices, C_body_from_geo, source)``: ``ATTITUDE_QUATERNION`` (non-degenerate
    quaternions) if the log has it, else ``ATTITUDE``."""
    if by.get("ATTITUDE_QUATERNION"):
        idx = np.array(by["ATTITUDE_QUATERNION"])
        q = np.array([[rows[i][5].q1, rows[i][5].q2, rows[i][5].q3, rows[i][5].q4] for i in idx])
        good = np.linalg.norm(q, axis=-1) > 0.5
        idx, q = idx[good], q[good]
        C = attitude_from_quat(q, order="wxyz")
        return idx, C, "ATTITUDE_QUATERNION q1..q4 (q_ned_from_frd, wxyz)"
    idx = np.array(by["ATTITUDE"])
    ypr = np.array([[rows[i][5].yaw, rows[i][5].pitch, rows[i][5].roll] for i in idx])
    C = attitude_matrix(ypr[:, 0], ypr[:, 1], ypr[:, 2], sequence="ned-zyx")
    return idx, C, "ATTITUDE roll/pitch/yaw (radians, aerospace ZYX)"


def _gyro(rows: list[tuple], by: dict, time: np.ndarray) -> dict | None:
    """``ATTITUDE`` body rates (FRD) turned to x right / y forward / z up."""
    if not by.get("ATTITUDE"):
        return None
    ia = np.array(by["ATTITUDE"])
    w = np.array([[rows[i][5].rollspeed, rows[i][5].pitchspeed, rows[i][5].yawspeed] for i in ia])
    return dict(
        time=time[ia], rates_body=w @ C_RFU_FROM_FRD.T,
        source="ATTITUDE rollspeed/pitchspeed/yawspeed",
    )


def _position(msgs: list, time: np.ndarray, source: str) -> dict:
    """``lat``/``lon`` (1e-7 deg) and ``alt`` (mm MSL) of ``GPS_RAW_INT`` or
    ``GLOBAL_POSITION_INT`` messages, in degrees and metres."""
    return dict(
        time=time,
        lat_deg=np.array([x.lat for x in msgs]) * 1e-7,
        lon_deg=np.array([x.lon for x in msgs]) * 1e-7,
        alt_m=np.array([x.alt for x in msgs]) * 1e-3,
        source=source,
    )


def _positions(rows: list[tuple], by: dict, time: np.ndarray, compid: int):
    """``(gps, fused)``: the ``GPS_RAW_INT`` fixes with their fix type and satellites, and
    the autopilot's ``GLOBAL_POSITION_INT`` (None where the log has none)."""
    gps_raw = None
    if by.get("GPS_RAW_INT"):
        ig = np.array(by["GPS_RAW_INT"])
        g = [rows[i][5] for i in ig]
        gps_raw = _position(g, time[ig], "GPS_RAW_INT")
        gps_raw["fix_type"] = np.array([x.fix_type for x in g], dtype=int)
        gps_raw["n_sats"] = np.array([x.satellites_visible for x in g], dtype=int)
    fused = None
    gp = [i for i in by.get("GLOBAL_POSITION_INT", []) if rows[i][2] == compid]
    if gp:
        fused = _position([rows[i][5] for i in gp], time[gp], "GLOBAL_POSITION_INT")
    return gps_raw, fused


def _per_device(rows: list[tuple], by: dict, typ: str, id_field: str) -> list:
    """The ``typ`` rows per device, ``[((component, device id), row indices), ...]`` in
    order of the pair; a message without ``id_field`` (an older dialect) is device 0."""
    dev: dict[tuple, list[int]] = defaultdict(list)
    for i in by.get(typ, []):
        dev[(rows[i][2], int(getattr(rows[i][5], id_field, 0) or 0))].append(i)
    return sorted(dev.items())


def _gimbal_devices(rows: list[tuple], by: dict, time: np.ndarray) -> list[dict]:
    """One gimbal record per device (source component, ``gimbal_device_id``) of the
    ``GIMBAL_DEVICE_ATTITUDE_STATUS`` rows."""
    out = []
    devices = _per_device(rows, by, "GIMBAL_DEVICE_ATTITUDE_STATUS", "gimbal_device_id")
    for (comp, gid), ii in devices:
        g = [rows[i][5] for i in ii]
        name = f"component {comp}" + (f" gimbal {gid}" if gid else "")
        out.append(gimbal_device_record(
            time[ii],
            np.array([list(x.q) for x in g], dtype=np.float64),
            [int(x.flags) for x in g],
            np.array([float(getattr(x, "delta_yaw", math.nan)) for x in g]),
            device=name, source=f"GIMBAL_DEVICE_ATTITUDE_STATUS q ({name})",
        ))
    return out


def _mounts(rows: list[tuple], by: dict, time: np.ndarray, ardupilot: bool) -> list[dict]:
    """One gimbal record per (source component, ``mount_id``) of the ``MOUNT_STATUS``
    rows: body frame from an ArduPilot vehicle, else unknown (module doc)."""
    out = []
    for (comp, mid), ii in _per_device(rows, by, "MOUNT_STATUS", "mount_id"):
        g = [rows[i][5] for i in ii]
        name = f"component {comp} mount {mid}"
        out.append(dict(
            time=time[ii],
            pitch=np.deg2rad([x.pointing_a / 100.0 for x in g]),
            roll=np.deg2rad([x.pointing_b / 100.0 for x in g]),
            yaw=np.deg2rad([x.pointing_c / 100.0 for x in g]),
            frame="body" if ardupilot else "unknown", device=name,
            source="MOUNT_STATUS pointing_a/b/c (pitch/roll/yaw, cdeg"
            + (", ArduPilot: yaw relative to the vehicle)" if ardupilot else ")"),
        ))
    return out


def load_tlog(path, *, progress=None, reader=None) -> FlightLog:
    """MAVLink ``.tlog`` -> :class:`FlightLog` (``progress`` as in
    :func:`~steadyaim.io.logs.load_log`; ``reader`` as in :func:`read_tlog`, the result
    is the same).

    Examples
    --------
    Time is the ``ATTITUDE`` message's ``time_boot_ms``, as pymavlink decodes it:

    >>> from pathlib import Path
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> from pymavlink import mavutil
    >>> p = data / "ardupilot" / "fs-batt.tlog"
    >>> first = mavutil.mavlink_connection(str(p)).recv_match(type="ATTITUDE")
    >>> log = sa.load_tlog(p)
    >>> bool(log.time[0] == first.time_boot_ms / 1e3), bool(log.pitch[0] == first.pitch)
    (True, True)
    """
    # an unknown reader is the caller's error, not a damaged log
    reader_choice(reader, READER_ENV, "tlog")
    return read_log(path, "MAVLink telemetry log", functools.partial(read_tlog, reader=reader),
                    progress=progress)
