"""PX4 ULog reader (pyulog): what is read from which topic is in
docs/replay.md#what-is-read-from-each-format; pyulog's ``file_corruption`` (bytes skipped
to resynchronise: *corrupted*) and a last message running past the end of the file
(*truncated*) are told apart.
"""

from __future__ import annotations

import os
import struct

import numpy as np

from steadyaim.conventions import C_RFU_FROM_FRD
from steadyaim.geometry.rotations import attitude_from_quat
from steadyaim.io.logs._assemble import LogRecords, gimbal_device_record, read_log
from steadyaim.io.logs._series import FlightLog, LogFormatError

__all__ = ["load_ulog", "read_ulog"]

_TOPICS = [
    "vehicle_attitude",
    "vehicle_gps_position",
    "sensor_gps",
    "vehicle_global_position",
    "vehicle_angular_velocity",
    "sensor_combined",
    "gimbal_device_attitude_status",
]


def _dataset(ulog, name):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    for d in ulog.data_list:
        if d.name == name:
            return d.data
    return None


def _truncation(path: str) -> str | None:
    """Walk the ULog message headers; a message running past the end means truncation."""
    with open(path, "rb") as f:
        data = f.read()
    off = 16
    n = len(data)
    while off + 3 <= n:
        msg_size = struct.unpack_from("<H", data, off)[0]
        off += 3 + msg_size
    if off != n:
        return (
            f"ULog ends mid-message after {n} bytes (truncated file); "
            "the partial message is ignored"
        )
    return None


def read_ulog(path, *, progress=None) -> LogRecords:
    """Record reader: the needed ULog topics of ``path`` as arrays."""
    from pyulog import ULog

    p = os.fspath(path)
    warns: list[str] = []
    # our own handle: pyulog opens a path itself and leaves it open when it raises
    with open(p, "rb") as fh:
        try:
            u = ULog(fh, message_name_filter_list=_TOPICS, disable_str_exceptions=True)
        except Exception as e:  # pyulog raises bare Exceptions on corrupt headers
            raise LogFormatError(f"{p}: cannot parse ULog: {e}") from None
    if progress:
        progress(70, 100)
    if getattr(u, "file_corruption", False):
        warns.append(
            "ULog corrupted: pyulog found bytes that are not ULog messages and skipped them "
            "to resynchronise; the messages around the damage may be lost"
        )
    else:
        tw = _truncation(p)
        if tw:
            warns.append(tw)
    att = _dataset(u, "vehicle_attitude")
    if att is None or len(att["timestamp"]) == 0:
        raise LogFormatError(f"{p}: ULog has no vehicle_attitude messages")
    t = att["timestamp"].astype(np.float64) / 1e6
    q = np.stack([att[f"q[{i}]"] for i in range(4)], axis=-1).astype(np.float64)
    norm = np.linalg.norm(q, axis=-1)
    good = np.isfinite(norm) & (norm > 0.5)
    if not good.all():
        warns.append(f"attitude: {int((~good).sum())} invalid quaternion(s) dropped")
        t, q = t[good], q[good]
    C = attitude_from_quat(q, order="wxyz")

    def position(name, g):
        if "latitude_deg" in g:
            lat, lon = g["latitude_deg"].astype(float), g["longitude_deg"].astype(float)
        elif name == "vehicle_global_position":
            lat, lon = g["lat"].astype(float), g["lon"].astype(float)
        else:
            lat, lon = g["lat"] * 1e-7, g["lon"] * 1e-7
        if "altitude_msl_m" in g:
            alt = g["altitude_msl_m"].astype(float)
        elif name == "vehicle_global_position":
            alt = g["alt"].astype(float)
        else:
            alt = g["alt"] * 1e-3
        return dict(time=g["timestamp"] / 1e6, lat_deg=lat, lon_deg=lon, alt_m=alt, source=name)

    gps_raw = None
    alt_label = "gps_msl"
    for name in ("vehicle_gps_position", "sensor_gps", "vehicle_global_position"):
        g = _dataset(u, name)
        if g is None or len(g["timestamp"]) == 0:
            continue
        gps_raw = position(name, g)
        m = gps_raw["lat_deg"].shape[0]
        gps_raw["fix_type"] = g["fix_type"].astype(int) if "fix_type" in g else np.full(m, -1)
        gps_raw["n_sats"] = (
            g["satellites_used"].astype(int) if "satellites_used" in g else np.full(m, -1)
        )
        if name == "vehicle_global_position":
            alt_label = "fused_msl"
        break
    fused = None
    g = _dataset(u, "vehicle_global_position")
    if gps_raw is not None and gps_raw["source"] != "vehicle_global_position" and g is not None:
        if len(g["timestamp"]):
            fused = position("vehicle_global_position", g)

    gyro_raw = None
    for name, key in (("vehicle_angular_velocity", "xyz"), ("sensor_combined", "gyro_rad")):
        g = _dataset(u, name)
        if g is None or f"{key}[0]" not in g or len(g["timestamp"]) == 0:
            continue
        w_frd = np.stack([g[f"{key}[{i}]"] for i in range(3)], axis=-1).astype(np.float64)
        gyro_raw = dict(
            time=g["timestamp"] / 1e6, rates_body=w_frd @ C_RFU_FROM_FRD.T, source=f"{name}.{key}"
        )
        break

    gimbals = []
    for d in u.data_list:
        g = d.data
        if d.name != "gimbal_device_attitude_status" or len(g["timestamp"]) == 0 or "q[0]" not in g:
            continue
        ids = g["gimbal_device_id"] if "gimbal_device_id" in g else np.zeros(len(g["timestamp"]))
        for gid in np.unique(ids):
            sel = ids == gid
            name = f"instance {d.multi_id} gimbal {int(gid)}"
            gimbals.append(gimbal_device_record(
                g["timestamp"][sel] / 1e6,
                np.stack([g[f"q[{i}]"][sel] for i in range(4)], axis=-1).astype(np.float64),
                g["device_flags"][sel] if "device_flags" in g else np.zeros(int(sel.sum())),
                g["delta_yaw"][sel].astype(float) if "delta_yaw" in g else None,
                device=name, source=f"gimbal_device_attitude_status.q ({name})",
            ))

    dropouts = [(d.timestamp / 1e6, d.duration / 1e3) for d in u.dropouts]
    if dropouts:
        warns.append(f"logger dropouts: {len(dropouts)}, total {sum(d for _, d in dropouts):.3f} s")
    info = u.msg_info_dict
    meta = {k: info[k] for k in ("sys_name", "ver_hw", "ver_sw", "sys_os_name") if k in info}
    meta["start_time_s"] = u.start_timestamp / 1e6
    return LogRecords(
        path=p,
        fmt="ulog",
        att_time=t,
        C_body_from_geo=C,
        attitude_source="vehicle_attitude.q (q_ned_from_frd, wxyz)",
        att_name="vehicle_attitude",
        gps=gps_raw,
        fused=fused,
        gyro=gyro_raw,
        gimbals=gimbals,
        dropouts=dropouts,
        warnings=warns,
        meta=meta,
        alt_label=alt_label,
    )


def load_ulog(path, *, progress=None) -> FlightLog:
    """PX4 ULog -> :class:`FlightLog` (``progress`` as in :func:`~steadyaim.io.logs.load_log`).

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
    return read_log(path, "ULog", read_ulog, progress=progress)
