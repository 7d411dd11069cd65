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
most :data:`PY_READ_MAX_BYTES` while the fast reader's kernels are not loaded in the process
and it has not yet read that many bytes of such files: :func:`_fast_worth_it`).
"""

from __future__ import annotations

import functools
import math
import os
import struct
import sys
from collections import defaultdict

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
#: The fields read of each type (and ``time_boot_ms`` where a type has it: the timeline).
_USED = {
    "ATTITUDE": ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
    "ATTITUDE_QUATERNION": ("q1", "q2", "q3", "q4"),
    "GPS_RAW_INT": ("lat", "lon", "alt", "fix_type", "satellites_visible"),
    "GLOBAL_POSITION_INT": ("lat", "lon", "alt"),
    "MOUNT_STATUS": ("pointing_a", "pointing_b", "pointing_c", "mount_id"),
    "GIMBAL_DEVICE_ATTITUDE_STATUS": ("q", "flags", "delta_yaw", "gimbal_device_id"),
    "SYSTEM_TIME": (),
    "HEARTBEAT": ("type", "autopilot"),
}
_FIELDS = {t: ("time_boot_ms", *f) for t, f in _USED.items()}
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


#: Bytes of small tlogs ``"auto"`` has read with pymavlink in this process (see
#: :func:`_fast_worth_it`).
_PY_READ = {"bytes": 0}


def _fast_worth_it(size: int) -> bool:
    """For ``"auto"`` on a small tlog of ``size`` bytes: read it with the fast reader? Yes
    once its kernels are loaded, and once this process has read :data:`PY_READ_MAX_BYTES`
    with pymavlink (a process that reads many small tlogs pays the kernels' load once, as it
    would for one big tlog); else no, and the bytes are counted."""
    if _fast_loaded() or _PY_READ["bytes"] >= PY_READ_MAX_BYTES:
        return True
    _PY_READ["bytes"] += size
    return False


def read_tlog(path, *, progress=None, reader=None) -> LogRecords:
    """Record reader: the vehicle's needed MAVLink messages of a tlog, on one timeline.

    The stages, in order: check the stamp + packet sequence (:func:`_check_packets`),
    decode the messages into columns per type (:func:`_decode_fast` or :func:`_decode`, by
    ``reader``: module doc), keep the vehicle's (:func:`_vehicle`), put every message on one
    timeline (:func:`_timeline`), then the streams from the columns of each type
    (:func:`_attitude`, :func:`_gyro`, :func:`_positions`, :func:`_gimbal_devices`,
    :func:`_mounts`).
    """
    p = os.fspath(path)
    how = reader_choice(reader, READER_ENV, "tlog")
    with open(p, "rb") as f:
        data = f.read()
    if how == "auto" and len(data) <= PY_READ_MAX_BYTES and not _fast_worth_it(len(data)):
        how = "pymavlink"
    walk, warns = _check_packets(p, data, fast=how != "pymavlink")
    msgs = None
    if how != "pymavlink":
        try:
            msgs, n = _decode_fast(p, progress)
        except LogFormatError:  # refused: pymavlink reads it (auto), or says why
            if how == "fast":
                raise
        except Exception as e:  # a failure of the fast reader itself: say so, read it anyway
            if how == "fast":
                raise
            warns.append(f"the fast tlog reader failed ({type(e).__name__}: {e}); "
                         "read with pymavlink")
    if msgs is None:
        msgs, n = _decode(p, data, walk, progress)
    msgs, kept, sysid, compid = _vehicle(p, msgs, n, warns)
    time, session, sessions = _timeline(p, msgs, kept, compid)
    meta: dict = {"system_id": int(sysid), "component_id": int(compid), "messages_read": n,
                  "tlog_packets": walk["packets"]}
    idx, C, source = _attitude(msgs)
    gps_raw, fused = _positions(msgs, time, compid)
    hb = msgs.get("HEARTBEAT")
    if hb is not None and (hb["_compid"] == compid).any():
        first = int(np.argmax(hb["_compid"] == compid))
        meta["mav_type"] = int(hb["type"][first])
        meta["autopilot"] = int(hb["autopilot"][first])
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
        gyro=_gyro(msgs, time),
        gimbals=_gimbal_devices(msgs, time, warns) + _mounts(msgs, time, ardupilot),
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


def _decode(p: str, data: bytes, walk: dict, progress) -> tuple[dict, int]:
    """:func:`_decode_fast`'s columns through pymavlink's ``mavmmaplog`` (the messages of
    :func:`_messages`, then :func:`_columns`); the map is closed before this returns."""
    from pymavlink import mavutil

    try:
        m = construct_closing(mavutil.mavmmaplog, p)
    except (AttributeError, IndexError, struct.error):  # pymavlink internals on damage
        raise LogFormatError(
            f"{p}: telemetry log too short or damaged: pymavlink cannot index its "
            f"{walk['packets']} complete packet(s) in {len(data)} byte(s)"
        ) from None
    try:  # the messages are decoded copies: nothing below needs the file or its map
        rows, n = _messages(m, max(len(data), 1), progress)
    finally:
        m.close()
    return _columns(rows), n


def _columns(rows: list[tuple]) -> dict:
    """:func:`_messages`' rows as :func:`_decode_fast`'s columns: per type, the values of
    its :data:`_USED` fields and ``time_boot_ms`` (those it has) and ``_sysid``,
    ``_compid``, ``_timestamp``, ``_seq`` (the row's position)."""
    by: dict[str, list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        by[r[0]].append(i)
    out = {}
    for typ, ii in by.items():
        ms = [rows[i][5] for i in ii]
        cols = {name: np.array([getattr(m, name) for m in ms])
                for name in _FIELDS[typ] if hasattr(ms[0], name)}
        cols["_sysid"] = np.array([rows[i][1] for i in ii], dtype=np.int64)
        cols["_compid"] = np.array([rows[i][2] for i in ii], dtype=np.int64)
        cols["_timestamp"] = np.array([rows[i][3] for i in ii], dtype=np.float64)
        cols["_seq"] = np.array(ii, dtype=np.int64)
        out[typ] = cols
    return out


def _decode_fast(p: str, progress) -> tuple[dict, int]:
    """The messages of :func:`_decode` (the same messages, values and order) through
    :func:`steadyaim.io.logs.tlog_fast.read_records`: its columns per type (those of
    :data:`_USED`, ``time_boot_ms`` and the message's ids, stamp and position)."""
    from steadyaim.io.logs.tlog_fast import read_records

    r = read_records(p, _TYPES, fields=_FIELDS)
    if progress:
        progress(50, 100)
    return r.messages, len(r.order)


def _vehicle(p: str, msgs: dict, n: int, warns: list[str]) -> tuple[dict, int, int, int]:
    """The columns of the vehicle (the system that sent most attitude messages; of equal
    counts the first to send one), renumbered (``_seq``) over the ``kept`` messages, and its
    system and attitude component ids; attitude messages of its other components (a gimbal
    controller's own ``ATTITUDE``) are dropped, with a warning."""
    att = [msgs[t] for t in _ATT if t in msgs]
    if not att:
        raise LogFormatError(f"{p}: telemetry log has no ATTITUDE / ATTITUDE_QUATERNION messages")
    sys_all = np.zeros(n, dtype=np.int64)
    comp_all = np.zeros(n, dtype=np.int64)
    is_att = np.zeros(n, dtype=bool)
    for t, cols in msgs.items():
        sys_all[cols["_seq"]] = cols["_sysid"]
        comp_all[cols["_seq"]] = cols["_compid"]
        is_att[cols["_seq"]] = t in _ATT
    systems = _most_first(sys_all[is_att])
    sysid = systems[0][0]
    keep = sys_all == sysid
    if len(systems) > 1:
        warns.append(f"several vehicles in the log (system ids {sorted(s for s, _ in systems)}); "
                     f"using {sysid}")
    comps = _most_first(comp_all[is_att & keep])
    compid = comps[0][0]
    if len(comps) > 1:
        other = sorted(c for c, _ in comps if c != compid)
        warns.append(
            f"attitude from component {compid} of system {sysid}; "
            f"{sum(k for c, k in comps if c != compid)} ATTITUDE message(s) of component(s) "
            f"{other} ignored"
        )
        keep &= ~is_att | (comp_all == compid)
    if keep.all():
        return msgs, n, sysid, compid
    new = np.cumsum(keep) - 1
    out = {}
    for t, cols in msgs.items():
        k = keep[cols["_seq"]]
        if k.any():
            out[t] = {name: v[k] for name, v in cols.items()}
            out[t]["_seq"] = new[cols["_seq"][k]]
    return out, int(keep.sum()), sysid, compid


def _most_first(ids: np.ndarray) -> list[tuple[int, int]]:
    """``[(id, count), ...]`` of ``ids`` by count, most first, equal counts in order of
    first appearance (``Counter(ids).most_common()``)."""
    if ids.size and (ids == ids[0]).all():  # one vehicle, one component: the usual case
        return [(int(ids[0]), int(ids.size))]
    u, first, counts = np.unique(ids, return_index=True, return_counts=True)
    order = np.lexsort((first, -counts))
    return [(int(u[i]), int(counts[i])) for i in order]


def _timeline(p: str, msgs: dict, n: int, compid: int) -> tuple[np.ndarray, np.ndarray, list]:
    """``(time, session, sessions)`` of each of the ``n`` messages (by ``_seq``): the
    autopilot's boot clock, boot sessions placed by the receive wall clock (module doc)."""
    wall = np.empty(n)
    boot = np.full(n, math.nan)
    for cols in msgs.values():
        wall[cols["_seq"]] = cols["_timestamp"]
        if "time_boot_ms" in cols:
            own = cols["_compid"] == compid
            boot[cols["_seq"][own]] = cols["time_boot_ms"][own] / 1e3
    ap = np.flatnonzero(np.isfinite(boot) & np.isfinite(wall))
    if ap.size == 0:
        raise LogFormatError(f"{p}: no autopilot message with a boot time (time_boot_ms)")
    s_ap = boot_sessions(boot[ap])
    sessions = place_sessions(s_ap, boot[ap], wall[ap])
    tl_ap = shift_times(boot[ap], s_ap, sessions)
    # every other message: the session of the latest autopilot one before it — or of the
    # next one, across a reboot, when its wall time is nearer that — and that one's time
    # plus the wall-clock time between them
    k_of = np.clip(np.searchsorted(ap, np.arange(n), side="right") - 1, 0, None)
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
    before = np.arange(n) < ap[0]  # messages before the first autopilot time
    time[before] = tl_ap[0] + (wall[before] - wall[ap[0]])
    return time, session, sessions


def _attitude(msgs: dict) -> tuple[np.ndarray, np.ndarray, str]:
    """``(message indices, C_body_from_geo, source)``: ``ATTITUDE_QUATERNION``
    (non-degenerate quaternions) if the log has it, else ``ATTITUDE``."""
    aq = msgs.get("ATTITUDE_QUATERNION")
    if aq is not None:
        q = np.column_stack([np.asarray(aq[k], dtype=np.float64) for k in ("q1", "q2", "q3",
                                                                          "q4")])
        good = np.linalg.norm(q, axis=-1) > 0.5
        C = attitude_from_quat(q[good], order="wxyz")
        return aq["_seq"][good], C, "ATTITUDE_QUATERNION q1..q4 (q_ned_from_frd, wxyz)"
    a = msgs["ATTITUDE"]
    C = attitude_matrix(*(np.asarray(a[k], dtype=np.float64) for k in ("yaw", "pitch", "roll")),
                        sequence="ned-zyx")
    return a["_seq"], C, "ATTITUDE roll/pitch/yaw (radians, aerospace ZYX)"


def _gyro(msgs: dict, time: np.ndarray) -> dict | None:
    """``ATTITUDE`` body rates (FRD) turned to x right / y forward / z up."""
    a = msgs.get("ATTITUDE")
    if a is None:
        return None
    w = np.column_stack([np.asarray(a[k], dtype=np.float64)
                         for k in ("rollspeed", "pitchspeed", "yawspeed")])
    return dict(
        time=time[a["_seq"]], rates_body=w @ C_RFU_FROM_FRD.T,
        source="ATTITUDE rollspeed/pitchspeed/yawspeed",
    )


def _position(cols: dict, sel, time: np.ndarray, source: str) -> dict:
    """``lat``/``lon`` (1e-7 deg) and ``alt`` (mm MSL) of ``GPS_RAW_INT`` or
    ``GLOBAL_POSITION_INT`` messages (``sel`` of the type's columns), in degrees and
    metres."""
    return dict(
        time=time[cols["_seq"][sel]],
        lat_deg=cols["lat"][sel] * 1e-7,
        lon_deg=cols["lon"][sel] * 1e-7,
        alt_m=cols["alt"][sel] * 1e-3,
        source=source,
    )


def _positions(msgs: dict, time: np.ndarray, compid: int):
    """``(gps, fused)``: the ``GPS_RAW_INT`` fixes with their fix type and satellites, and
    the autopilot's ``GLOBAL_POSITION_INT`` (None where the log has none)."""
    gps_raw = None
    g = msgs.get("GPS_RAW_INT")
    if g is not None:
        gps_raw = _position(g, slice(None), time, "GPS_RAW_INT")
        gps_raw["fix_type"] = g["fix_type"].astype(int)
        gps_raw["n_sats"] = g["satellites_visible"].astype(int)
    fused = None
    gp = msgs.get("GLOBAL_POSITION_INT")
    if gp is not None and (gp["_compid"] == compid).any():
        fused = _position(gp, gp["_compid"] == compid, time, "GLOBAL_POSITION_INT")
    return gps_raw, fused


def _per_device(msgs: dict, typ: str, id_field: str) -> list:
    """The ``typ`` messages per device, ``[((component, device id), positions in the
    type's columns), ...]`` in order of the pair; a message without ``id_field`` (an older
    dialect) is device 0."""
    cols = msgs.get(typ)
    if cols is None:
        return []
    comp = cols["_compid"]
    dev = cols[id_field] if id_field in cols else np.zeros_like(comp)
    pairs = sorted({(int(c), int(d)) for c, d in zip(comp.tolist(), dev.tolist())})
    return [(pair, np.flatnonzero((comp == pair[0]) & (dev == pair[1]))) for pair in pairs]


def _gimbal_devices(msgs: dict, time: np.ndarray, warns: list[str]) -> list[dict]:
    """One gimbal record per device (source component, ``gimbal_device_id``) of the
    ``GIMBAL_DEVICE_ATTITUDE_STATUS`` messages; those whose quaternion is degenerate (all
    zero: ArduPilot's before the gimbal's attitude is known) are skipped, with a warning."""
    out = []
    cols = msgs.get("GIMBAL_DEVICE_ATTITUDE_STATUS")
    for (comp, gid), ii in _per_device(msgs, "GIMBAL_DEVICE_ATTITUDE_STATUS",
                                       "gimbal_device_id"):
        name = f"component {comp}" + (f" gimbal {gid}" if gid else "")
        good = np.linalg.norm(np.asarray(cols["q"], dtype=np.float64)[ii], axis=-1) > 0.5
        if not good.all():
            warns.append(f"gimbal {name}: {int((~good).sum())} of {ii.size} "
                         "GIMBAL_DEVICE_ATTITUDE_STATUS message(s) with a zero or invalid "
                         "quaternion (attitude not known) skipped")
            ii = ii[good]
            if not ii.size:
                continue
        dy = (np.asarray(cols["delta_yaw"], dtype=np.float64)[ii] if "delta_yaw" in cols
              else np.full(ii.size, math.nan))
        out.append(gimbal_device_record(
            time[cols["_seq"][ii]],
            np.asarray(cols["q"], dtype=np.float64)[ii],
            cols["flags"][ii].astype(np.int64),
            dy,
            device=name, source=f"GIMBAL_DEVICE_ATTITUDE_STATUS q ({name})",
        ))
    return out


def _mounts(msgs: dict, time: np.ndarray, ardupilot: bool) -> list[dict]:
    """One gimbal record per (source component, ``mount_id``) of the ``MOUNT_STATUS``
    messages: body frame from an ArduPilot vehicle, else unknown (module doc)."""
    out = []
    cols = msgs.get("MOUNT_STATUS")
    for (comp, mid), ii in _per_device(msgs, "MOUNT_STATUS", "mount_id"):
        name = f"component {comp} mount {mid}"
        out.append(dict(
            time=time[cols["_seq"][ii]],
            pitch=np.deg2rad(cols["pointing_a"][ii] / 100.0),
            roll=np.deg2rad(cols["pointing_b"][ii] / 100.0),
            yaw=np.deg2rad(cols["pointing_c"][ii] / 100.0),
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
