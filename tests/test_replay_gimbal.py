"""The recorded gimbal attitude: geographic frame, real pointing error vs the target, devices.

Oracles: the DJI log's own ``GIMBAL.*`` record turned into a direction by hand and the
target direction by pymap3d; scipy ``Rotation`` for the body-frame angles; pymavlink's
own decoding of the real ``fs-batt.tlog``. ArduPilot ``MNT``, MAVLink
``GIMBAL_DEVICE_ATTITUDE_STATUS`` and PX4's topic exist in no shared real log: ``MNT`` and
the PX4 topic are written into real logs (uob, sample_log_small.ulg), the MAVLink message
into tlogs written with pymavlink's encoder, with the expected angles in closed form.
"""

from __future__ import annotations

import csv
import json
import struct

import numpy as np
import pymap3d
import pytest
from scipy.spatial.transform import Rotation

from steadyaim.analysis.replay import gimbal_look_points, recorded_gimbal_error, replay
from steadyaim.cli import main
from steadyaim.io.logs import load_log

DJI = "dji/phantom4pro_flight_part1.csv"
TLOG = "ardupilot/fs-batt.tlog"
DJI_TARGET = (55.5073, 10.7178, 21.17)


def _cols(path, names):
    with open(path, newline="") as f:
        r = csv.reader(f)
        head = [h.split(" [")[0] for h in next(r)]
        rows = list(r)
    return {n: np.array([float(x[head.index(n)]) for x in rows]) for n in names}


def _enu(az_deg, el_deg):
    a, e = np.deg2rad(az_deg), np.deg2rad(el_deg)
    return np.stack([np.cos(e) * np.sin(a), np.cos(e) * np.cos(a), np.sin(e)], -1)


@pytest.fixture(scope="module")
def dji():
    from conftest import DATA

    return load_log(DATA / DJI), _cols(
        DATA / DJI,
        ["GIMBAL.yaw", "GIMBAL.pitch", "OSD.yaw", "OSD.pitch", "OSD.roll", "OSD.latitude",
         "OSD.longitude", "OSD.height", "DETAILS.takeOffAltitude"],
    )


def test_recorded_gimbal_error_against_the_target_from_the_csv_itself(dji, data_dir, tmp_path,
                                                                       capsys):
    log, c = dji
    res = replay(log, DJI_TARGET)
    # oracle: the CSV's gimbal direction vs pymap3d's direction from the CSV's position
    alt = c["DETAILS.takeOffAltitude"] + c["OSD.height"]
    e, n, u = pymap3d.geodetic2enu(*DJI_TARGET, c["OSD.latitude"], c["OSD.longitude"], alt)
    to_target = np.stack([e, n, u], -1)
    to_target /= np.linalg.norm(to_target, axis=-1, keepdims=True)
    g = _enu(c["GIMBAL.yaw"], c["GIMBAL.pitch"])
    ref = np.rad2deg(np.arccos(np.clip(np.sum(g * to_target, -1), -1, 1)))
    got = np.rad2deg(res.recorded_gimbal_error)
    np.testing.assert_allclose(got, ref, atol=1e-6)
    assert 40 < np.median(ref) < 70  # the pilot was not filming this point (docs: 54.7°)
    out = tmp_path / "r.csv"
    argv = ["replay", str(data_dir / DJI), "--target", ",".join(map(str, DJI_TARGET)),
            "--json", "--out", str(out)]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    k = s["recorded_gimbal_error_deg"]
    assert k["samples"] == len(log)
    assert k["rms"] == pytest.approx(np.sqrt(np.mean(ref**2)), rel=1e-9)
    assert k["p95"] == pytest.approx(np.percentile(ref, 95), rel=1e-9)
    assert k["max"] == pytest.approx(ref.max(), rel=1e-9)
    assert k["source"].startswith("GIMBAL.")
    col = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    np.testing.assert_allclose(col["recorded_gimbal_error_deg"], ref, atol=1e-5)
    assert set(col["alt_source"]) == {"takeoff_msl+height"}


def test_look_point_replay_matches_the_gimbal_record_through_scipy(dji):
    # Replaces the forward-and-back round trip (where a convention error in the attitude
    # would cancel): steadyaim's turntable command for the ground point the gimbal looked at
    # must be the recorded gimbal direction expressed in the body axes by scipy from the
    # CSV's own OSD yaw/pitch/roll (aerospace ZYX, FRD -> NED).
    log, c = dji
    lat, lon, alt, ok = gimbal_look_points(log)
    res = replay(log, (lat, lon, alt))
    r = Rotation.from_euler("ZYX", np.c_[c["OSD.yaw"], c["OSD.pitch"], c["OSD.roll"]],
                            degrees=True)
    g_enu = _enu(c["GIMBAL.yaw"], c["GIMBAL.pitch"])
    g_frd = r.inv().apply(g_enu[:, [1, 0, 2]] * [1, 1, -1])  # ENU -> NED -> body FRD
    az = np.rad2deg(np.arctan2(g_frd[:, 1], g_frd[:, 0]))  # right of the nose
    el = np.rad2deg(np.arcsin(-g_frd[:, 2]))
    d_az = (np.rad2deg(res.azimuth[ok]) - az[ok] + 180) % 360 - 180
    steep = np.abs(el[ok]) > 89.0  # azimuth is undefined looking straight down
    assert np.abs(d_az[~steep]).max() < 1e-5
    np.testing.assert_allclose(np.rad2deg(res.pitch[ok]), el[ok], atol=1e-6)
    # the log's own GIMBAL.mode is YawFollow: the camera yaw follows the nose, so the
    # command's azimuth is small wherever the camera is not looking nearly straight down
    level = ok & (c["GIMBAL.pitch"] > -60)
    assert level.sum() > 50
    assert np.percentile(np.abs(np.rad2deg(res.azimuth[level])), 95) < 10.0
    # and the recorded gimbal points exactly at its own look points
    assert np.nanmax(np.rad2deg(res.recorded_gimbal_error[ok])) < 1e-6


def test_mount_status_of_an_ardupilot_vehicle_is_turned_into_the_geographic_frame(data_dir):
    from pymavlink import mavutil

    log = load_log(data_dir / TLOG)
    g = log.gimbal
    assert g.frame == "body" and g.azimuth_geo is not None
    # oracle: pymavlink's own decoding; geographic azimuth = vehicle yaw + pointing_c
    m = mavutil.mavmmaplog(str(data_dir / TLOG))
    yaw, pc, pa = [], [], []
    last_yaw = None
    while (msg := m.recv_match(type=["ATTITUDE", "MOUNT_STATUS"])) is not None:
        if msg.get_type() == "ATTITUDE":
            last_yaw = msg.yaw
        elif last_yaw is not None:
            yaw.append(last_yaw)
            pc.append(msg.pointing_c / 100.0)
            pa.append(msg.pointing_a / 100.0)
    n = len(pc)
    ref = (np.rad2deg(yaw) + np.array(pc) + 180) % 360 - 180
    got = np.rad2deg(g.azimuth_geo[-n:])
    # the loader interpolates the heading to the MOUNT_STATUS time (ATTITUDE comes within
    # ms of it); NaN only where no attitude brackets it (outside the span, the 9.6 s gap)
    d = (got - ref + 180) % 360 - 180
    fin = np.isfinite(d)
    assert fin.sum() >= 20 and np.abs(d[fin]).max() < 0.01
    t = g.time[-n:][~fin]
    gap_start, gap_len = log.streams["attitude"].gaps[0]
    assert np.all((t < log.time[0]) | (t > log.time[-1])
                  | ((t > gap_start) & (t < gap_start + gap_len)))
    np.testing.assert_allclose(np.rad2deg(g.pitch_geo[-n:]), pa)


def _tlog(path, devices):
    """Attitude plus GIMBAL_DEVICE_ATTITUDE_STATUS from several gimbal components."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = {c: mavlink2.MAVLink(None, srcSystem=1, srcComponent=c) for c in (1, *devices)}
    out = bytearray()
    for k in range(40):
        tb = 1000 + 100 * k
        q = Rotation.from_euler("ZYX", [0.05 * k, 0.02, -0.01]).as_quat()  # xyzw
        msgs = [(1, mav[1].attitude_quaternion_encode(tb, q[3], q[0], q[1], q[2], 0, 0, 0))]
        for comp, (yaw_rel, pitch, flags, delta) in devices.items():
            gq = Rotation.from_euler("ZYX", [yaw_rel, pitch, 0.0]).as_quat()
            msgs.append((comp, mav[comp].gimbal_device_attitude_status_encode(
                0, 0, tb + 3, flags, [gq[3], gq[0], gq[1], gq[2]], 0, 0, 0, 0,
                delta if delta is not None else float("nan"), float("nan"), 0)))
        for j, (comp, msg) in enumerate(msgs):
            out += struct.pack(">Q", 1_700_000_000_000_000 + tb * 1000 + 10 * j)
            out += msg.pack(mav[comp])
    path.write_bytes(bytes(out))


def test_vehicle_frame_gimbal_devices_are_separated_and_put_in_the_earth_frame(tmp_path):
    p = tmp_path / "two_gimbals.tlog"
    # component 154: yaw 0.3 rad right of the nose (vehicle frame, flag 32), pitch -0.4;
    # component 155: earth frame (flag 64), yaw 1.0 from North, pitch -0.2
    _tlog(p, {154: (0.3, -0.4, 32, None), 155: (1.0, -0.2, 64, None)})
    log = load_log(p)
    assert [g.device for g in log.gimbals] == ["component 154", "component 155"]
    g0, g1 = log.gimbals
    assert g0.frame == "body" and g1.frame == "earth"
    heading = 0.05 * np.arange(40)
    # vehicle frame: earth azimuth = the vehicle's heading at the status time (3 ms after the
    # attitude sample, interpolated) + the relative yaw
    h = np.interp(g0.time, log.time, heading)
    d = np.angle(np.exp(1j * (g0.azimuth_geo - (h + 0.3))))
    np.testing.assert_allclose(d[:-1], 0, atol=1e-5)
    assert np.isnan(d[-1])  # after the last attitude sample: no heading, no extrapolation
    np.testing.assert_allclose(g0.pitch_geo, -0.4, atol=1e-6)
    np.testing.assert_allclose(g1.azimuth_geo, 1.0, atol=1e-6)
    # the replay reports each device; the primary one in the CSV / JSON
    res = replay(log, (47.0, 8.001, 400.0), position=(47.0, 8.0, 450.0))
    s = res.summary()
    assert [d["device"] for d in s["recorded_gimbal_devices"]] == ["component 154",
                                                                   "component 155"]
    assert s["recorded_gimbal_error_deg"]["source"].endswith("(component 154)")
    err1 = recorded_gimbal_error(log, res, gimbal=g1)
    # device 155 looks at azimuth 1 rad, -0.2 rad: compare with the target direction
    tgt = np.stack([np.cos(res.target_pitch) * np.sin(res.target_azimuth),
                    np.cos(res.target_pitch) * np.cos(res.target_azimuth),
                    np.sin(res.target_pitch)], -1)
    gv = np.array([np.cos(-0.2) * np.sin(1.0), np.cos(-0.2) * np.cos(1.0), np.sin(-0.2)])
    ok = np.isfinite(err1)
    assert ok.sum() >= 38
    np.testing.assert_allclose(err1[ok], np.arccos(np.clip(tgt[ok] @ gv, -1, 1)), atol=1e-6)


def test_delta_yaw_when_logged_turns_the_vehicle_frame_into_the_earth_frame(tmp_path):
    p = tmp_path / "delta.tlog"
    _tlog(p, {154: (0.3, -0.4, 32, 2.0)})  # delta_yaw = 2.0 rad, whatever the heading
    g = load_log(p).gimbal
    np.testing.assert_allclose(g.azimuth_geo, 2.3, atol=1e-6)


def _uob_with_mnt(src, dst):
    """The real uob log with two MNT instances written after every ATT record (4.3 layout).

    Instance 0 reports an earth-frame yaw (YawE 30°, pitch -20°), instance 1 only its yaw
    relative to the vehicle (YawB 10°, YawE NaN, pitch -45°), as AP_Mount logs them.
    """
    from pymavlink import DFReader

    data = src.read_bytes()
    m = DFReader.DFReader_binary(str(src))
    att = m.name_to_id["ATT"]
    alen = m.formats[att].len
    out = bytearray(b"\xa3\x95\x80" + struct.pack(
        "<BB4s16s64s", 240, 44, b"MNT", b"QBffffffff",
        b"TimeUS,I,DRoll,Roll,DPitch,Pitch,DYawB,YawB,DYawE,YawE"))
    prev = 0
    nan = float("nan")
    for off in m.offsets[att]:
        end = off + alen
        out += data[prev:end]
        t = struct.unpack_from("<Q", data, off + 3)[0] + 1000
        for inst, (pitch, yb, ye) in enumerate(((-20.0, nan, 30.0), (-45.0, 10.0, nan))):
            out += b"\xa3\x95\xf0" + struct.pack("<QBffffffff", t, inst, 0, 0.5, pitch, pitch,
                                                 yb, yb, ye, ye)
        prev = end
    out += data[prev:]
    dst.write_bytes(bytes(out))


def test_ardupilot_mnt_instances_earth_and_vehicle_frame(data_dir, tmp_path):
    from pymavlink import DFReader

    src = data_dir / "ardupilot/uob_2023-07-06_10-12-18_first1200k.bin"
    p = tmp_path / "uob_mnt.bin"
    _uob_with_mnt(src, p)
    log = load_log(p)
    plain = load_log(src)
    np.testing.assert_array_equal(log.time, plain.time)  # the real records are untouched
    assert [g.device for g in log.gimbals] == ["MNT[0]", "MNT[1]"]
    g0, g1 = log.gimbals
    assert g0.frame == "earth" and g1.frame == "body"
    np.testing.assert_allclose(np.rad2deg(g0.azimuth_geo), 30.0, atol=1e-5)
    np.testing.assert_allclose(np.rad2deg(g0.pitch_geo), -20.0, atol=1e-5)
    np.testing.assert_allclose(np.rad2deg(g0.roll), 0.5, atol=1e-5)
    # instance 1: heading (ATT.Yaw, read by pymavlink, 1 ms earlier) + YawB
    m = DFReader.DFReader_binary(str(src))
    ty = []
    while (a := m.recv_match(type="ATT")) is not None:
        ty.append((a.TimeUS / 1e6 + 1e-3, a.Yaw))
    ty = np.array(ty)
    fin = np.isfinite(g1.azimuth_geo)
    assert fin.sum() > 0.9 * len(ty)
    ref = ty[np.searchsorted(ty[:, 0], g1.time[fin]), 1] + 10.0
    d = (np.rad2deg(g1.azimuth_geo[fin]) - ref + 180) % 360 - 180
    assert np.abs(d).max() < 0.1  # ATT is the trimmed XKQ attitude to 0.01°, 1 ms apart
    res = replay(log, (52.808, -2.7, 80.0))
    assert len(res.summary()["recorded_gimbal_devices"]) == 2


def _ulog_with_gimbal(src, dst, t_us):
    """The real PX4 ULog with a ``gimbal_device_attitude_status`` topic written in.

    ULog layout (PX4 docs): after the 16-byte header come definition messages ('F' formats)
    and then the data section; the format goes in before the first subscription ('A'), the
    subscription and its data messages ('D') at the end. Two gimbal ids: 1 reports in the
    earth frame (device_flags 64, yaw 40°), 2 in the vehicle frame (flags 32, yaw 15°).
    """
    b = src.read_bytes()
    off = 16
    while True:
        size, typ = struct.unpack_from("<HB", b, off)
        if chr(typ) == "A":
            break
        off += 3 + size

    def msg(kind, payload):
        return struct.pack("<HB", len(payload), ord(kind)) + payload

    fmt = msg("F", b"gimbal_device_attitude_status:uint64_t timestamp;uint16_t device_flags;"
                   b"float[4] q;float delta_yaw;uint8_t gimbal_device_id;")
    tail = msg("A", struct.pack("<BH", 0, 900) + b"gimbal_device_attitude_status")
    for t in t_us:
        for gid, (yaw, pitch, flags) in ((1, (40.0, -30.0, 64)), (2, (15.0, -60.0, 32))):
            q = Rotation.from_euler("ZYX", [yaw, pitch, 0], degrees=True).as_quat()  # xyzw
            tail += msg("D", struct.pack("<HQH4ffB", 900, int(t), flags, q[3], q[0], q[1], q[2],
                                         float("nan"), gid))
    dst.write_bytes(b[:off] + fmt + b[off:] + tail)


def test_px4_gimbal_device_attitude_status_two_gimbal_ids(data_dir, tmp_path):
    src = data_dir / "px4/sample_log_small.ulg"
    plain = load_log(src)
    t_us = np.round(np.linspace(plain.time[10], plain.time[-10], 60) * 1e6)
    p = tmp_path / "gimbal.ulg"
    _ulog_with_gimbal(src, p, t_us)
    log = load_log(p)
    np.testing.assert_array_equal(log.time, plain.time)
    assert not any("corrupt" in w or "truncat" in w for w in log.warnings)
    assert [g.device for g in log.gimbals] == ["instance 0 gimbal 1", "instance 0 gimbal 2"]
    g1, g2 = log.gimbals
    assert g1.frame == "earth" and g2.frame == "body"
    np.testing.assert_allclose(np.rad2deg(g1.azimuth_geo), 40.0, atol=1e-4)
    np.testing.assert_allclose(np.rad2deg(g2.pitch_geo), -60.0, atol=1e-4)
    # vehicle frame: + the vehicle's heading (vehicle_attitude, interpolated; pyulog's own)
    from pyulog import ULog

    att = ULog(str(src), ["vehicle_attitude"]).get_dataset("vehicle_attitude").data
    q = np.stack([att[f"q[{i}]"] for i in range(4)], -1)
    yaw = np.unwrap(Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")[:, 0])
    ref = np.rad2deg(np.interp(g2.time, att["timestamp"] / 1e6, yaw)) + 15.0
    d = (np.rad2deg(g2.azimuth_geo) - ref + 180) % 360 - 180
    assert np.abs(d).max() < 1e-3


def _swinging_tlog(path, *, rel_yaw=0.3, pitch=-0.4):
    """A vehicle swinging its heading 60° at 0.4 Hz (ATTITUDE_QUATERNION at 20 Hz, GPS fix
    and fused position at 5 Hz, 60 m up) with a gimbal fixed to the body in yaw
    (vehicle-frame GIMBAL_DEVICE_ATTITUDE_STATUS at ~3 Hz: yaw ``rel_yaw`` right of the
    nose, ``pitch`` to the horizon, no ``delta_yaw``). Truth on every attitude row: the
    camera's azimuth is that row's heading + ``rel_yaw``."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = {c: mavlink2.MAVLink(None, srcSystem=1, srcComponent=c) for c in (1, 154)}
    out = bytearray()
    lat, lon, alt = 47.0, 8.0, 510.0

    def put(comp, msg, tb, j=0):
        out.extend(struct.pack(">Q", 1_700_000_000_000_000 + tb * 1000 + 10 * j))
        out.extend(msg.pack(mav[comp]))

    for k in range(200):  # 10 s
        tb = 1000 + 50 * k
        heading = np.deg2rad(60.0) * np.sin(2 * np.pi * 0.4 * tb / 1e3)
        q = Rotation.from_euler("ZYX", [heading, 0.0, 0.0]).as_quat()
        put(1, mav[1].attitude_quaternion_encode(tb, q[3], q[0], q[1], q[2], 0, 0, 0), tb)
        if k % 4 == 0:
            put(1, mav[1].gps_raw_int_encode(tb * 1000, 3, int(lat * 1e7), int(lon * 1e7),
                                             int(alt * 1e3), 100, 100, 0, 0, 12), tb, 1)
            put(1, mav[1].global_position_int_encode(tb, int(lat * 1e7), int(lon * 1e7),
                                                     int(alt * 1e3), 60_000, 0, 0, 0, 0),
                tb, 2)
        if k % 7 == 0:  # ~2.9 Hz
            gq = Rotation.from_euler("ZYX", [rel_yaw, pitch, 0.0]).as_quat()
            put(154, mav[154].gimbal_device_attitude_status_encode(
                0, 0, tb + 3, 32, [gq[3], gq[0], gq[1], gq[2]], 0, 0, 0, 0,
                float("nan"), float("nan"), 0), tb, 3)
    path.write_bytes(bytes(out))
    return lat, lon, alt


def test_body_frame_gimbal_is_combined_with_each_rows_heading(tmp_path):
    """Issue 25 item 4: the vehicle-frame gimbal's own angles go to the row's time and meet
    that row's heading there (truth: heading + 0.3 rad on every row); the combination formed
    at the gimbal's ~3 Hz times and interpolated (the old way) is off by degrees."""
    from steadyaim.analysis.replay import _gimbal_on_attitude_times

    p = tmp_path / "swing.tlog"
    _swinging_tlog(p)
    log = load_log(p)
    g = log.gimbal
    assert g.frame == "body"
    az, el = _gimbal_on_attitude_times(log, g, geo=True)
    inside = (log.time >= g.time[0]) & (log.time <= g.time[-1])
    assert inside.sum() > 150
    # the heading on each row, from the row's own quaternion by scipy
    truth = np.angle(np.exp(1j * (log.yaw + 0.3)))
    np.testing.assert_allclose(np.angle(np.exp(1j * (az[inside] - truth[inside]))), 0,
                               atol=1e-5)
    np.testing.assert_allclose(el[inside], -0.4, atol=1e-6)
    old = np.interp(log.time, g.time, np.unwrap(g.azimuth_geo))
    assert np.rad2deg(np.abs(np.angle(np.exp(1j * (old - truth))))[inside]).max() > 3.0


def test_target_gimbal_takes_a_body_frame_record(tmp_path, capsys):
    """Issue 25 item 5: ``--target gimbal`` on a vehicle-frame record; the look points lie
    along the gimbal's direction at each row (pymap3d back to ENU) and replaying towards
    them reproduces it (recorded gimbal error ~0)."""
    p = tmp_path / "swing.tlog"
    lat, lon, alt = _swinging_tlog(p)
    log = load_log(p)
    ground = alt - 60.0
    la, lo, al, ok = gimbal_look_points(log, ground_alt_m=ground)
    assert ok.sum() > 150
    e, n, u = pymap3d.geodetic2enu(la[ok], lo[ok], al[ok], log.lat_deg[ok], log.lon_deg[ok],
                                   log.alt_m[ok])
    v = np.stack([e, n, u], -1)
    v /= np.linalg.norm(v, axis=1)[:, None]
    want = _enu(np.rad2deg(log.yaw[ok] + 0.3), np.full(ok.sum(), np.rad2deg(-0.4)))
    assert np.rad2deg(np.arccos(np.clip((v * want).sum(1), -1, 1))).max() < 1e-4
    res = replay(log, (la, lo, al))
    assert np.nanmax(np.rad2deg(res.recorded_gimbal_error[ok])) < 1e-4
    assert np.nanmax(np.rad2deg(res.gimbal_error[ok])) < 1e-4
    rc = main(["replay", str(p), "--target", "gimbal", "--ground-alt", str(ground), "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["valid_rows"] > 150 and s["recorded_gimbal_error_deg"]["max"] < 1e-4
