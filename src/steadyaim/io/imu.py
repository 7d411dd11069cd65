"""Raw IMU recordings for ``steadyaim ahrs``: BROAD trials, CSV, PX4 ULog, ArduPilot DataFlash.

Every reader returns an :class:`ImuRecording` with gyro (rad/s), accelerometer
(m/s²) and optionally magnetometer samples on one time base, and the reference
orientation when the file has one (BROAD's optical ``opt_quat``; the autopilot's
own EKF attitude in a flight log), as wxyz ``q_enu_from_sensor``. In flight logs
the sensor frame is the autopilot's body frame FRD (x forward, y right, z down);
the magnetometer's samples are placed at the next IMU sample (NaN in between: the
filter treats NaN as "no new magnetometer sample"). The autopilot's attitude is
relative to *true* North; ours to *magnetic* North, so their heading differs by the
local declination.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from steadyaim.estimation.ahrs.broad import BroadTrial
from steadyaim.geometry.rotations import attitude_matrix, quat_from_attitude, quat_multiply
from steadyaim.io.files import read_csv

__all__ = ["ImuRecording", "load_broad", "load_imu", "load_imu_csv", "load_imu_ulog",
           "load_imu_dataflash"]

# q_enu_from_ned: 180° about (x + y)/√2
_Q_ENU_FROM_NED = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])


@dataclass
class ImuRecording:
    time: np.ndarray  #: (N,) s
    gyr: np.ndarray  #: (N, 3) rad/s
    acc: np.ndarray  #: (N, 3) m/s²
    mag: np.ndarray | None  #: (N, 3) any unit, NaN where no new sample
    rate_hz: float
    ref_q: np.ndarray | None = None  #: (N, 4) wxyz q_enu_from_sensor
    ref_name: str = ""
    movement: np.ndarray | None = None  #: (N,) bool: samples to score (BROAD)
    frame: str = "sensor"
    source: str = ""
    warnings: list = field(default_factory=list)  #: what the reader noticed (padding, ...)


def _rate(t: np.ndarray, what: str) -> float:
    dt = np.diff(t)
    dt = dt[dt > 0]
    if dt.size == 0:
        raise ValueError(f"{what}: fewer than two distinct time stamps")
    return 1.0 / float(np.median(dt))


def _interp_q(t_src, q_src, t):
    """Nearest-sample reference quaternions (NaN outside the source's span)."""
    if len(t_src) == 0:
        return None
    idx = np.clip(np.searchsorted(t_src, t), 0, len(t_src) - 1)
    prev = np.clip(idx - 1, 0, len(t_src) - 1)
    use_prev = np.abs(t_src[prev] - t) < np.abs(t_src[idx] - t)
    idx = np.where(use_prev, prev, idx)
    q = q_src[idx].astype(float)
    gap = np.abs(t_src[idx] - t) > 0.1
    q[gap | (t < t_src[0]) | (t > t_src[-1])] = np.nan
    return q


def _place(t_src, v_src, t):
    """Put each source sample at the first IMU sample at or after it; NaN elsewhere."""
    out = np.full((len(t), 3), np.nan)
    if len(t_src) == 0:
        return out
    idx = np.searchsorted(t, t_src)
    ok = idx < len(t)
    out[idx[ok]] = v_src[ok]
    return out


def load_broad(path) -> BroadTrial:
    """Read a BROAD trial from its ``.hdf5`` or ``.mat`` file.

    Raises ``ValueError`` naming the file and the missing field if it is not a
    BROAD trial.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    fields = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement")
    suffix = path.suffix.lower()
    if suffix in (".hdf5", ".h5"):
        import h5py

        try:
            f = h5py.File(path, "r")
        except OSError as e:
            raise ValueError(f"{path}: not a readable HDF5 file ({e})") from None
        with f:
            missing = [k for k in fields if k not in f]
            missing += [] if "sampling_rate" in f.attrs else ["sampling_rate"]
            if missing:
                raise ValueError(f"{path}: not a BROAD trial (missing {', '.join(missing)})")
            try:  # a damaged dataset fails only here ("filter returned failure during read")
                data = {k: np.asarray(f[k][()]) for k in fields}
                rate = float(np.asarray(f.attrs["sampling_rate"]).squeeze())
            except (OSError, KeyError, TypeError, ValueError) as e:
                raise ValueError(f"{path}: damaged HDF5 file, cannot read its data ({e})"
                                 ) from None
    elif suffix == ".mat":
        import scipy.io as spio

        try:
            m = spio.loadmat(path)
        except Exception as e:  # scipy raises several types for a non-.mat file
            raise ValueError(f"{path}: not a readable .mat file ({e})") from None
        missing = [k for k in (*fields, "sampling_rate") if k not in m]
        if missing:
            raise ValueError(f"{path}: not a BROAD trial (missing {', '.join(missing)})")
        data = {k: np.asarray(m[k]) for k in fields}
        rate = float(np.asarray(m["sampling_rate"]).squeeze())
    else:
        raise ValueError(f"{path}: a BROAD trial is a .hdf5 or .mat file")
    n = data["imu_gyr"].shape[0]
    for k in ("imu_gyr", "imu_acc", "imu_mag"):
        if data[k].shape != (n, 3):
            raise ValueError(f"{path}: {k} has shape {data[k].shape}, expected ({n}, 3)")
    if data["opt_quat"].shape != (n, 4):
        raise ValueError(f"{path}: opt_quat has shape {data['opt_quat'].shape}, expected ({n}, 4)")
    movement = data["movement"].reshape(-1).astype(bool)
    if movement.shape != (n,):
        raise ValueError(f"{path}: movement has {movement.size} samples, expected {n}")
    return BroadTrial(
        name=path.stem,
        rate_hz=rate,
        gyr=np.ascontiguousarray(data["imu_gyr"], dtype=np.float64),
        acc=np.ascontiguousarray(data["imu_acc"], dtype=np.float64),
        mag=np.ascontiguousarray(data["imu_mag"], dtype=np.float64),
        opt_quat=np.ascontiguousarray(data["opt_quat"], dtype=np.float64),
        movement=movement,
    )


def load_imu_csv(path) -> ImuRecording:
    """CSV with a header: ``time`` (s), ``gyr_x gyr_y gyr_z`` (rad/s), ``acc_x acc_y
    acc_z`` (m/s²), optionally ``mag_x mag_y mag_z`` and a reference ``ref_qw ref_qx
    ref_qy ref_qz`` (wxyz, q_enu_from_sensor). Empty cells are NaN (dropouts); read by
    :func:`steadyaim.io.files.read_csv` (the shared rules: errors name the line)."""
    p = Path(path)
    tab = read_csv(p, "IMU CSV")
    need = ["time", "gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z"]
    missing = [c for c in need if c not in tab.header]
    if missing:
        shown = ", ".join(tab.header[:8]) + (", ..." if len(tab.header) > 8 else "")
        raise ValueError(f"{p}: missing column(s) {', '.join(missing)} (header: {shown})")

    def cols(names):
        if not all(c in tab.header for c in names):
            return None
        return tab.numeric([tab.index(c) for c in names])

    t = tab.column("time")
    if len(t) < 2:
        raise ValueError(f"{p}: needs at least two samples")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"{p}: the time column must be finite and increasing")
    ref = cols(("ref_qw", "ref_qx", "ref_qy", "ref_qz"))
    return ImuRecording(t, cols(need[1:4]), cols(need[4:7]), cols(("mag_x", "mag_y", "mag_z")),
                        _rate(t, str(p)), ref, "ref_q" if ref is not None else "", None,
                        "sensor", f"CSV {p.name}")


def load_imu_ulog(path) -> ImuRecording:
    """PX4 ULog: ``sensor_combined`` (gyro, accelerometer, FRD), ``vehicle_magnetometer``
    (else ``sensor_mag``), reference ``vehicle_attitude.q`` (wxyz, NED from FRD)."""
    from pyulog import ULog

    p = os.fspath(path)
    try:
        u = ULog(p, ["sensor_combined", "vehicle_magnetometer", "sensor_mag",
                     "vehicle_attitude"])
    except Exception as e:
        raise ValueError(f"{p}: cannot parse ULog: {e}") from None
    ds = {}
    for d in u.data_list:
        if d.multi_id == 0:
            ds[d.name] = d.data
    if "sensor_combined" not in ds:
        raise ValueError(f"{p}: no sensor_combined topic (raw gyro + accelerometer)")
    sc = ds["sensor_combined"]
    t = sc["timestamp"] * 1e-6
    gyr = np.column_stack([sc[f"gyro_rad[{i}]"] for i in range(3)]).astype(float)
    acc = np.column_stack([sc[f"accelerometer_m_s2[{i}]"] for i in range(3)]).astype(float)
    mag = None
    if "vehicle_magnetometer" in ds:
        m = ds["vehicle_magnetometer"]
        mag = _place(m["timestamp"] * 1e-6,
                     np.column_stack([m[f"magnetometer_ga[{i}]"] for i in range(3)]), t)
    elif "sensor_mag" in ds:
        m = ds["sensor_mag"]
        mag = _place(m["timestamp"] * 1e-6, np.column_stack([m[k] for k in "xyz"]), t)
    ref = None
    if "vehicle_attitude" in ds:
        a = ds["vehicle_attitude"]
        q_ned = np.column_stack([a[f"q[{i}]"] for i in range(4)]).astype(float)
        ref = _interp_q(a["timestamp"] * 1e-6, quat_multiply(_Q_ENU_FROM_NED, q_ned), t)
    return ImuRecording(t, gyr, acc, mag, _rate(t, p), ref, "vehicle_attitude (PX4 EKF)", None,
                        "FRD body", f"PX4 ULog {Path(p).name}")


def load_imu_dataflash(path) -> ImuRecording:
    """ArduPilot DataFlash ``.bin``: ``IMU`` instance 0 (gyro, accelerometer, FRD),
    ``MAG`` instance 0, reference ``ATT`` roll/pitch/yaw (degrees, NED from FRD); records
    without ``TimeUS`` are left out. Read by
    :func:`steadyaim.io.logs.dataflash_fast.read_records` (pymavlink's values)."""
    from steadyaim.io.logs.dataflash_fast import read_records

    p = os.fspath(path)
    msgs = read_records(p, ("IMU", "MAG", "ATT")).messages

    def rows(typ, names, first_instance=True) -> np.ndarray:
        """``TimeUS`` s and ``names`` of the ``typ`` records (of instance 0)."""
        c = msgs.get(typ, {})
        if "TimeUS" not in c:
            return np.empty((0, len(names) + 1))
        a = np.column_stack([c["TimeUS"] * 1e-6] + [c[k].astype(float) for k in names])
        return a[c["I"] == 0] if first_instance and "I" in c else a

    a = rows("IMU", ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"))
    if len(a) < 2:
        raise ValueError(f"{p}: no IMU messages (raw gyro + accelerometer)")
    a = a[np.argsort(a[:, 0], kind="stable")]
    a = a[np.concatenate([[True], np.diff(a[:, 0]) > 0])]
    t = a[:, 0]
    mm = rows("MAG", ("MagX", "MagY", "MagZ"))
    magv = _place(mm[:, 0], mm[:, 1:4], t) if len(mm) else None
    ref = None
    aa = rows("ATT", ("Roll", "Pitch", "Yaw"), first_instance=False)
    if len(aa):
        # aerospace ZYX (NED from FRD) = steadyaim's zxy, same angles
        C = attitude_matrix(aa[:, 3], aa[:, 2], aa[:, 1], sequence="ned-zyx", degrees=True)
        q_ned = quat_from_attitude(C)  # q_ned_from_frd, wxyz
        ref = _interp_q(aa[:, 0], quat_multiply(_Q_ENU_FROM_NED, q_ned), t)
    return ImuRecording(t, a[:, 1:4].copy(), a[:, 4:7].copy(), magv, _rate(t, p), ref,
                        "ATT (ArduPilot EKF)", None, "FRD body", f"DataFlash {Path(p).name}")


def load_imu(path) -> ImuRecording:
    """Any supported input, chosen by extension (``.hdf5``/``.h5``/``.mat`` BROAD,
    ``.csv``, ``.ulg``, ``.bin``)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a directory")
    ext = p.suffix.lower()
    if ext in (".hdf5", ".h5", ".mat"):
        t = load_broad(p)
        time = np.arange(t.n) / t.rate_hz
        return ImuRecording(time, t.gyr, t.acc, t.mag, t.rate_hz, t.opt_quat,
                            "opt_quat (optical motion capture)", t.movement, "IMU",
                            f"BROAD {t.name}")
    if ext == ".csv":
        return load_imu_csv(p)
    if ext in (".ulg", ".bin"):
        # the flight-log readers' rules: a regular file, read up to the first run of padding
        from steadyaim._validate import regular_file
        from steadyaim.io.logs._assemble import without_padding

        regular_file(p, "input file")
        with without_padding(p, "PX4 ULog" if ext == ".ulg" else "DataFlash log") as (src,
                                                                                    pad):
            rec = (load_imu_ulog if ext == ".ulg" else load_imu_dataflash)(src)
        if src != str(p):
            rec.source = rec.source.replace(Path(src).name, p.name)
        rec.warnings[:0] = pad
        return rec
    raise ValueError(f"{p}: unsupported input (expected .hdf5/.mat BROAD, .csv, .ulg or .bin)")
