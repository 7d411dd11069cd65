"""MAVLink telemetry log (``.tlog``) reader (pymavlink ``mavmmaplog``).

A tlog is a sequence of ``(8-byte big-endian µs wall-clock stamp, MAVLink packet)``:
the ground station's receive time of every message. Only packets from the
vehicle are used: the system id that sent most ``ATTITUDE``/``ATTITUDE_QUATERNION``
packets, and for the attitude the component of that system that sent most of
them (the autopilot; a gimbal controller with the vehicle's system id may send
its own ``ATTITUDE``).

* time: the autopilot's ``time_boot_ms`` / 1e3. Messages without it
  (``GPS_RAW_INT`` carries GPS time, ``MOUNT_STATUS`` none) and messages of other
  components (a gimbal device's own boot clock) get the autopilot time of the
  latest autopilot message plus the wall-clock time since.
* **boot sessions**: when the autopilot's boot clock falls back and stays back
  (it rebooted while the ground station kept logging) a new session starts.
  Sessions are put on one timeline through the wall clock: session *k*'s times
  are its boot clock + (median wall − boot of session *k*) − (that of session 0).
  No sample of any session is dropped for the reset.
* attitude: ``ATTITUDE_QUATERNION`` ``q1..q4`` (``q_ned_from_frd``, ``wxyz``) if
  present, else ``ATTITUDE`` ``roll/pitch/yaw`` (radians, aerospace ZYX).
* position: ``GPS_RAW_INT`` (``fix_type``, ``lat``/``lon`` 1e-7 deg, ``alt`` mm MSL,
  ``satellites_visible``); fused: ``GLOBAL_POSITION_INT`` (``alt`` mm MSL), used
  only where GPS is missing (rule in ``_assemble``).
* gyro: ``ATTITUDE`` ``rollspeed/pitchspeed/yawspeed`` (FRD rad/s) rotated to body
  x right / y forward / z up.
* gimbal, one series per device (source component and ``gimbal_device_id``):
  ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (quaternion; earth frame when
  ``YAW_IN_EARTH_FRAME`` (64) is set, vehicle frame — yaw relative to the
  heading, pitch/roll to the horizon — when ``YAW_IN_VEHICLE_FRAME`` (32) is;
  only with neither, the legacy rule: earth frame if ``YAW_LOCK`` (16)); in the
  vehicle frame ``delta_yaw`` (if finite) or the vehicle's heading turns it to the
  earth frame. ``MOUNT_STATUS`` (``pointing_a/b/c`` = pitch/roll/yaw, cdeg): from an
  ArduPilot vehicle (``HEARTBEAT.autopilot`` = 3) pitch and roll are relative to
  the horizon and yaw to the vehicle (ArduPilot's ``AP_Mount`` sends its
  body-frame yaw); from others the frame is unknown.
* damage: the loader walks the stamp + packet sequence itself: a last packet
  running past the end of the file is a truncation warning; bytes that are not
  packets are reported as corruption; a file without one complete packet is a
  one-line :class:`LogFormatError`.
"""

from __future__ import annotations

import math
import os
import struct
from collections import Counter, defaultdict

import numpy as np

from steadyaim.conventions import C_RFU_FROM_FRD, DEFAULT_SEQUENCE
from steadyaim.geometry.rotations import (
    attitude_from_quat,
    attitude_matrix,
    euler_from_matrix,
)
from steadyaim.io.logs._assemble import (
    LogRecords,
    boot_sessions,
    construct_closing,
    place_sessions,
    read_log,
)
from steadyaim.io.logs._series import FlightLog, LogFormatError

__all__ = ["load_tlog", "read_tlog", "walk_tlog"]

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
_YAW_LOCK = 16  # GIMBAL_DEVICE_FLAGS_YAW_LOCK
_YAW_IN_VEHICLE_FRAME = 32  # GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
_YAW_IN_EARTH_FRAME = 64  # GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
_MAV_AUTOPILOT_ARDUPILOTMEGA = 3


def _gimbal_device_earth_frame(flags) -> np.ndarray:
    """Per ``GIMBAL_DEVICE_ATTITUDE_STATUS``: is the quaternion's yaw relative to North?

    The explicit frame flags win; ``YAW_LOCK`` decides only when neither is set
    (a yaw-locked gimbal may still report its attitude in the vehicle frame).
    """
    f = np.asarray(flags, dtype=np.int64)
    explicit = (f & (_YAW_IN_VEHICLE_FRAME | _YAW_IN_EARTH_FRAME)) != 0
    return np.where(explicit, (f & _YAW_IN_EARTH_FRAME) != 0, (f & _YAW_LOCK) != 0)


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
            progress(min(0.95, getattr(m, "offset", 0) / size))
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


def read_tlog(path, *, progress=None) -> LogRecords:
    """Record reader: the vehicle's needed MAVLink messages of a tlog, on one timeline."""
    from pymavlink import mavutil

    p = os.fspath(path)
    with open(p, "rb") as f:
        data = f.read()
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

    # -- one timeline: the autopilot's boot clock, sessions placed by the wall clock
    wall = np.array([r[3] for r in rows])
    boot = np.array([r[4] if r[2] == compid else math.nan for r in rows])
    ap = np.flatnonzero(np.isfinite(boot) & np.isfinite(wall))
    if ap.size == 0:
        raise LogFormatError(f"{p}: no autopilot message with a boot time (time_boot_ms)")
    s_ap = boot_sessions(boot[ap])
    sessions = place_sessions(s_ap, boot[ap], wall[ap])
    shift = {d["index"]: d["shift_s"] for d in sessions}
    tl_ap = boot[ap] + np.array([shift[int(k)] for k in s_ap])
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
        boot + np.array([shift[int(k)] for k in session]),
        tl_ap[k_of] + (wall - wall[ap[k_of]]),
    )
    before = np.arange(len(rows)) < ap[0]  # rows before the first autopilot time
    time[before] = tl_ap[0] + (wall[before] - wall[ap[0]])
    meta: dict = {"system_id": int(sysid), "component_id": int(compid), "messages_read": n,
                  "tlog_packets": walk["packets"]}

    by: dict[str, list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        by[r[0]].append(i)

    gyro_raw = None
    if by.get("ATTITUDE_QUATERNION"):
        idx = np.array(by["ATTITUDE_QUATERNION"])
        q = np.array([[rows[i][5].q1, rows[i][5].q2, rows[i][5].q3, rows[i][5].q4] for i in idx])
        good = np.linalg.norm(q, axis=-1) > 0.5
        idx, q = idx[good], q[good]
        C = attitude_from_quat(q, order="wxyz")
        source = "ATTITUDE_QUATERNION q1..q4 (q_ned_from_frd, wxyz)"
    else:
        idx = np.array(by["ATTITUDE"])
        ypr = np.array([[rows[i][5].yaw, rows[i][5].pitch, rows[i][5].roll] for i in idx])
        C = attitude_matrix(ypr[:, 0], ypr[:, 1], ypr[:, 2], sequence="ned-zyx")
        source = "ATTITUDE roll/pitch/yaw (radians, aerospace ZYX)"
    t_att, s_att = time[idx], session[idx]
    if by.get("ATTITUDE"):
        ia = np.array(by["ATTITUDE"])
        w = np.array(
            [[rows[i][5].rollspeed, rows[i][5].pitchspeed, rows[i][5].yawspeed] for i in ia]
        )
        gyro_raw = dict(
            time=time[ia], rates_body=w @ C_RFU_FROM_FRD.T,
            source="ATTITUDE rollspeed/pitchspeed/yawspeed",
        )

    gps_raw = None
    if by.get("GPS_RAW_INT"):
        ig = np.array(by["GPS_RAW_INT"])
        g = [rows[i][5] for i in ig]
        gps_raw = dict(
            time=time[ig],
            lat_deg=np.array([x.lat for x in g]) * 1e-7,
            lon_deg=np.array([x.lon for x in g]) * 1e-7,
            alt_m=np.array([x.alt for x in g]) * 1e-3,
            fix_type=np.array([x.fix_type for x in g], dtype=int),
            n_sats=np.array([x.satellites_visible for x in g], dtype=int),
            source="GPS_RAW_INT",
        )
    fused = None
    gp = [i for i in by.get("GLOBAL_POSITION_INT", []) if rows[i][2] == compid]
    if gp:
        g = [rows[i][5] for i in gp]
        fused = dict(
            time=time[gp],
            lat_deg=np.array([x.lat for x in g]) * 1e-7,
            lon_deg=np.array([x.lon for x in g]) * 1e-7,
            alt_m=np.array([x.alt for x in g]) * 1e-3,
            source="GLOBAL_POSITION_INT",
        )

    hb = [rows[i][5] for i in by.get("HEARTBEAT", []) if rows[i][2] == compid]
    if hb:
        meta["mav_type"] = int(hb[0].type)
        meta["autopilot"] = int(hb[0].autopilot)
    gimbals = []
    dev: dict[tuple, list[int]] = defaultdict(list)
    for i in by.get("GIMBAL_DEVICE_ATTITUDE_STATUS", []):
        dev[(rows[i][2], int(getattr(rows[i][5], "gimbal_device_id", 0) or 0))].append(i)
    for (comp, gid), ii in sorted(dev.items()):
        g = [rows[i][5] for i in ii]
        q = np.array([list(x.q) for x in g], dtype=np.float64)
        # q rotates camera FRD into NED (earth frame) or into the vehicle-heading frame
        y, pt, rl = euler_from_matrix(
            attitude_from_quat(q, order="wxyz"), sequence=DEFAULT_SEQUENCE
        )
        earth = _gimbal_device_earth_frame([int(x.flags) for x in g])
        frame = "earth" if earth.all() else ("body" if not earth.any() else "unknown")
        dy = np.array([float(getattr(x, "delta_yaw", math.nan)) for x in g])
        name = f"component {comp}" + (f" gimbal {gid}" if gid else "")
        gimbals.append(dict(
            time=time[ii], yaw=y, pitch=pt, roll=rl, frame=frame, device=name,
            delta_yaw=dy if frame == "body" else None,
            source=f"GIMBAL_DEVICE_ATTITUDE_STATUS q ({name})",
        ))
    mnt: dict[tuple, list[int]] = defaultdict(list)
    for i in by.get("MOUNT_STATUS", []):
        mnt[(rows[i][2], int(getattr(rows[i][5], "mount_id", 0) or 0))].append(i)
    ardupilot = meta.get("autopilot") == _MAV_AUTOPILOT_ARDUPILOTMEGA
    for (comp, mid), ii in sorted(mnt.items()):
        g = [rows[i][5] for i in ii]
        name = f"component {comp} mount {mid}"
        gimbals.append(dict(
            time=time[ii],
            pitch=np.deg2rad([x.pointing_a / 100.0 for x in g]),
            roll=np.deg2rad([x.pointing_b / 100.0 for x in g]),
            yaw=np.deg2rad([x.pointing_c / 100.0 for x in g]),
            frame="body" if ardupilot else "unknown", device=name,
            source="MOUNT_STATUS pointing_a/b/c (pitch/roll/yaw, cdeg"
            + (", ArduPilot: yaw relative to the vehicle)" if ardupilot else ")"),
        ))
    if progress:
        progress(1.0)
    return LogRecords(
        path=p,
        fmt="tlog",
        att_time=t_att,
        C_body_from_geo=C,
        attitude_source=source,
        att_name=source.split(" ")[0],
        att_session=s_att,
        sessions=sessions,
        gps=gps_raw,
        fused=fused,
        gyro=gyro_raw,
        gimbals=gimbals,
        warnings=warns,
        meta=meta,
    )


def load_tlog(path, *, progress=None) -> FlightLog:
    """Load a MAVLink telemetry log into a :class:`~steadyaim.io.logs.FlightLog`.

    Parameters
    ----------
    path : str or path-like
    progress : callable(float) or None
        Called with the fraction done (0..1).
    """
    return read_log(path, "MAVLink telemetry log", read_tlog, progress=progress)
