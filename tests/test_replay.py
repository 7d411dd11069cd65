"""Replay: geodetic LOS, aiming over real logs, filters, DJI look-point round trip, CLI."""

import csv
import json

import numpy as np
import pytest

from steadyaim.analysis.replay import (
    geodetic_los,
    gimbal_error,
    gimbal_look_points,
    replay,
    replay_angles,
)
from steadyaim.cli import main
from steadyaim.geometry.aiming import Aimer, aim, los_vector, target_direction_geodetic
from steadyaim.geometry.rotations import angle_between, attitude_matrix, mount_matrix
from steadyaim.io.logs import load_log

DJI = "dji/phantom4pro_flight_part1.csv"
PILOT = "ardupilot/pilot_0004.bin"
ULOG = "px4/sample_log_small.ulg"
#: a point on the ground ~30 m east of the DJI flight, at the takeoff altitude (MSL)
DJI_TARGET = (55.5073, 10.7178, 21.17)


@pytest.fixture(scope="module")
def dji():
    from conftest import DATA

    return load_log(DATA / DJI)


def test_geodetic_los_matches_pymap3d(rng):
    n = 2000
    lat = rng.uniform(-89.9, 89.9, n)
    lon = rng.uniform(-180, 180, n)
    alt = rng.uniform(-100, 3000, n)
    tlat = np.clip(lat + rng.normal(0, 0.05, n), -89.99, 89.99)
    tlon = lon + rng.normal(0, 0.05, n)
    talt = rng.uniform(-100, 3000, n)
    az, el, rg = geodetic_los(lat, lon, alt, tlat, tlon, talt)
    ref = target_direction_geodetic(lat, lon, alt, tlat, tlon, talt, degrees=True)
    d_az = (np.rad2deg(az) - ref.azimuth + 180) % 360 - 180
    assert np.abs(d_az).max() < 1e-7
    assert np.abs(np.rad2deg(el) - ref.pitch).max() < 1e-7
    np.testing.assert_allclose(rg, ref.range, rtol=1e-10, atol=1e-6)


def test_replay_equals_stepwise_aimer_and_the_matrix_chain(dji):
    mount = (np.deg2rad(1.5), np.deg2rad(-2.0), np.deg2rad(0.7))
    res = replay(dji, DJI_TARGET, mount=mount)
    assert res.valid.all()
    aimer = Aimer(mount)
    for i in range(0, len(dji), 7):
        a, e, s = aimer.step(
            dji.yaw[i], dji.pitch[i], dji.roll[i], res.target_azimuth[i], res.target_pitch[i]
        )
        assert (a, e) == pytest.approx((res.azimuth[i], res.pitch[i]), abs=1e-12)
    # eqs. 15-19 by plain matrices: I2 = L3 L1 I0, then atan2
    L3 = mount_matrix(mount)
    I0 = los_vector(res.target_azimuth, res.target_pitch)
    I2 = np.einsum("ij,njk,nk->ni", L3, dji.C_body_from_geo, I0)
    np.testing.assert_allclose(np.arctan2(I2[:, 0], I2[:, 1]), res.azimuth, atol=1e-12)
    np.testing.assert_allclose(np.arcsin(I2[:, 2]), res.pitch, atol=1e-12)


def test_dji_look_points_lie_on_the_recorded_gimbal_ray_on_flat_ground(dji):
    # Where the gimbal looked: the look points are on the recorded gimbal line of sight and on
    # the takeoff-altitude plane. (The replayed command for these points is checked against
    # the log's own gimbal record through scipy in test_replay_gimbal.py, which replaced the
    # forward-and-back round trip that let an attitude convention error cancel.)
    lat, lon, alt, ok = gimbal_look_points(dji)
    assert ok.sum() > 1400  # the gimbal looks above the horizon only briefly
    assert np.nanmax(np.abs(alt - 21.17)) < 0.05  # flat ground at the takeoff altitude
    res = replay(dji, (lat, lon, alt))
    np.testing.assert_array_equal(res.valid, ok)
    g = los_vector(dji.gimbal.yaw[ok], dji.gimbal.pitch[ok])
    to_point = los_vector(res.target_azimuth[ok], res.target_pitch[ok])
    assert np.rad2deg(angle_between(g, to_point)).max() < 1e-6
    np.testing.assert_allclose(gimbal_error(dji, res), res.gimbal_error, equal_nan=True)


def test_fixed_target_replay_points_at_the_target_through_scipy(dji):
    from scipy.spatial.transform import Rotation

    res = replay(dji, DJI_TARGET)
    # back to ENU with an independent attitude: scipy from the CSV's aerospace angles
    yaw, pitch, roll = np.rad2deg(dji.yaw), np.rad2deg(dji.pitch), np.rad2deg(dji.roll)
    r_ned_from_frd = Rotation.from_euler("ZYX", np.c_[yaw, pitch, roll], degrees=True)
    I2 = los_vector(res.azimuth, res.pitch)  # turntable = body (no mount), x right y fwd z up
    v_frd = I2[:, [1, 0, 2]] * [1, 1, -1]
    v_ned = r_ned_from_frd.apply(v_frd)
    v_enu = v_ned[:, [1, 0, 2]] * [1, 1, -1]
    ref = target_direction_geodetic(dji.lat_deg, dji.lon_deg, dji.alt_m, *DJI_TARGET, degrees=True)
    assert np.rad2deg(angle_between(v_enu, ref.los_enu)).max() < 1e-7
    assert res.range_m.min() > 20 and res.range_m.max() < 80


def _wrapped_diff(a, b):
    return np.angle(np.exp(1j * (a - b)))


@pytest.mark.parametrize("model", ["paper", "cv"])
def test_filtered_columns_aim_the_filterpy_filtered_attitude(dji, model):
    # the filter runs on the attitude (FilterPy over every row, time-stamped for cv), the
    # filtered columns are eqs. 15-19 of that attitude along the unfiltered line of sight
    from _filterpy_attitude import filterpy_attitude

    lat, lon, alt, ok = gimbal_look_points(dji)  # this replay's azimuth crosses ±180°
    res = replay(dji, (lat, lon, alt), filter=model)
    v = res.valid
    assert (~v).any() and np.isnan(res.azimuth_filtered[~v]).all()
    assert np.abs(np.diff(res.azimuth[v])).max() > np.pi
    att = filterpy_attitude(np.c_[dji.yaw, dji.pitch, dji.roll], model, t=dji.time)
    ref = aim(att[v, 0], att[v, 1], att[v, 2], res.target_azimuth[v], res.target_pitch[v])
    np.testing.assert_allclose(_wrapped_diff(res.azimuth_filtered[v], ref[0]), 0, atol=1e-9)
    np.testing.assert_allclose(res.pitch_filtered[v], ref[1], atol=1e-9)
    assert np.all(res.azimuth_filtered[v] > -np.pi) and np.all(res.azimuth_filtered[v] <= np.pi)


def test_filters_trade_smoothness_for_lag_on_the_real_flight(dji):
    def jerk(a):  # rms second difference, deg per sample^2
        return float(np.sqrt(np.mean(np.diff(np.rad2deg(a), 2) ** 2)))

    raw = replay(dji, DJI_TARGET)
    cv = replay(dji, DJI_TARGET, filter="cv")
    paper = replay(dji, DJI_TARGET, filter="paper")
    # cv follows closely and removes some roughness; Table 1's random walk smooths hard, lags
    assert jerk(cv.pitch_filtered) < jerk(raw.pitch)
    assert jerk(paper.pitch_filtered) < 0.1 * jerk(raw.pitch)
    lag_cv = cv.summary()["filter_minus_raw_rms_deg"]["pitch"]
    lag_paper = paper.summary()["filter_minus_raw_rms_deg"]["pitch"]
    assert lag_cv < 0.5 < 3.0 < lag_paper


@pytest.mark.parametrize("model", ["paper", "cv", "adaptive"])
def test_filter_stage_filters_the_attitude_of_every_row_through_yaw_wraps(model):
    from _filterpy_attitude import filterpy_attitude

    N = 400
    t = np.arange(N) * 0.05
    yaw = np.angle(np.exp(1j * 0.9 * t))  # the attitude's yaw wraps through ±180° 3 times
    pitch = 0.1 * np.sin(0.7 * t)
    roll = 0.05 * np.cos(1.3 * t)
    taz = np.full(N, 0.3)
    tel = np.full(N, -0.2)
    taz[50:61] = np.nan  # no target direction: invalid rows (their attitude is still filtered)
    az, el, azf, elf, sing = replay_angles(yaw, pitch, roll, taz, tel, filter=model, t=t)
    valid = np.isfinite(taz)
    assert np.isnan(azf[~valid]).all() and np.isnan(elf[~valid]).all()
    assert np.isfinite(azf[valid]).all() and np.isfinite(elf[valid]).all()
    assert np.all(azf[valid] > -np.pi) and np.all(azf[valid] <= np.pi)
    if model == "adaptive":  # no FilterPy form; its innovations never trigger here
        return
    att = filterpy_attitude(np.c_[yaw, pitch, roll], model, t=t)
    ref = aim(att[valid, 0], att[valid, 1], att[valid, 2], taz[valid], tel[valid])
    np.testing.assert_allclose(_wrapped_diff(azf[valid], ref[0]), 0, atol=1e-9)
    np.testing.assert_allclose(elf[valid], ref[1], atol=1e-9)


def test_filtering_the_attitude_keeps_a_still_platform_on_a_moving_line_of_sight():
    # a closed form of the placement: with a constant attitude the filtered attitude is
    # that attitude, so the filtered command follows the line of sight without lag (the
    # old filter on the turntable angles lagged the target's motion)
    N = 300
    t = np.arange(N) * 0.1
    att = np.full(N, 0.4), np.full(N, 0.05), np.full(N, -0.03)
    taz = 0.02 * t  # the target sweeps 0.02 rad/s in azimuth
    tel = np.full(N, -0.3)
    az, el, azf, elf, _ = replay_angles(*att, taz, tel, filter="paper", t=t)
    np.testing.assert_allclose(_wrapped_diff(azf, az), 0, atol=1e-12)
    np.testing.assert_allclose(elf, el, atol=1e-12)


def test_filter_params_may_not_override_what_replay_sets():
    z = np.zeros(5)
    with pytest.raises(ValueError, match="^filter_params: unwrap set by replay itself"):
        replay_angles(z, z, z, z, z, filter="paper", filter_params={"unwrap": True})
    with pytest.raises(ValueError, match="unknown parameter"):
        replay_angles(z, z, z, z, z, filter="paper", filter_params={"bogus": 1.0})


def test_replay_angles_rejects_unknown_filter():
    with pytest.raises(ValueError, match="filter must be one of"):
        replay_angles(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), filter="ukf")


def test_invalid_rows_where_gps_unusable_csv_and_json(data_dir, tmp_path, capsys,
                                                      saved_figures):
    out, png = tmp_path / "r.csv", tmp_path / "r.png"
    rc = main(
        [
            "replay",
            str(data_dir / PILOT),
            "--target",
            "51.6418,-2.5253,13",
            "--filter",
            "cv",
            "--out",
            str(out),
            "--plot",
            str(png),
            "--json",
        ]
    )
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    log = load_log(data_dir / PILOT)
    assert s["rows"] == len(log) and s["valid_rows"] == int(log.position_valid.sum())
    assert s["format"] == "dataflash" and s["filter"] == "cv"
    for key in ("time_span_s", "azimuth_deg", "pitch_deg", "sample_rate_hz", "angle_rates"):
        assert key in s
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(log)
    need = [
        "time",
        "lat",
        "lon",
        "alt",
        "azimuth_deg",
        "pitch_deg",
        "azimuth_filtered_deg",
        "pitch_filtered_deg",
        "valid",
    ]
    assert list(rows[0])[: len(need)] == need
    valid = [r for r in rows if r["valid"] == "true"]
    assert len(valid) == s["valid_rows"]
    for r in valid:
        for k in need[4:8]:
            assert np.isfinite(float(r[k]))
    assert all(r["azimuth_deg"] == "" for r in rows if r["valid"] == "false")
    assert rows[0]["valid"] == "false"  # before the first 3-D fix
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the figure shows what the CSV holds: angles (deg) over time, raw and filtered ...
    fig = saved_figures["r.png"]
    ang, track = fig.axes[:2]
    assert ang.get_ylabel() == "turntable angle (deg)" and ang.get_xlabel() == "time (s)"
    lines = {ln.get_label(): ln for ln in ang.get_lines()}
    assert set(lines) == {"azimuth", "pitch", "azimuth, cv filter", "pitch, cv filter"}
    ok = np.array([r["valid"] == "true" for r in rows])
    col = {"azimuth": "azimuth_deg", "pitch": "pitch_deg",
           "azimuth, cv filter": "azimuth_filtered_deg", "pitch, cv filter": "pitch_filtered_deg"}
    for label, name in col.items():
        x, y = lines[label].get_xdata(), lines[label].get_ydata()
        np.testing.assert_allclose(x, [float(r["time"]) for r in rows], atol=1e-6)
        shown = ok & np.isfinite(y)  # the azimuth line is broken where it wraps through ±180°
        assert shown.sum() >= ok.sum() - 10 and not np.isfinite(y[~ok]).any()
        np.testing.assert_allclose(y[shown], [float(rows[i][name]) for i in np.flatnonzero(shown)],
                                   atol=1e-6)
    # ... and the track around the target in metres: pymap3d from the CSV's own positions
    import pymap3d

    assert track.get_xlabel() == "east of the target (m)"
    assert track.get_ylabel() == "north of the target (m)"
    lat, lon, alt = (np.array([float(r[k]) for r in valid]) for k in ("lat", "lon", "alt"))
    e, n, _ = pymap3d.geodetic2enu(lat, lon, alt, 51.6418, -2.5253, 13.0)
    xy = track.collections[0].get_offsets()
    np.testing.assert_allclose(xy[:, 0], e, atol=0.05)
    np.testing.assert_allclose(xy[:, 1], n, atol=0.05)


def test_cli_target_gimbal_reports_reproduction(data_dir, tmp_path, capsys):
    out = tmp_path / "look.csv"
    argv = ["replay", str(data_dir / DJI), "--target", "gimbal", "--json", "--out", str(out)]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["gimbal_error_deg"]["samples"] > 1400 and s["gimbal_error_deg"]["max"] < 1e-6
    got = np.genfromtxt(out, delimiter=",", names=True)
    lat, lon, alt, ok = gimbal_look_points(load_log(data_dir / DJI))
    np.testing.assert_allclose(got["target_lat"][ok], lat[ok], atol=1e-8)
    np.testing.assert_allclose(got["target_alt"][ok], alt[ok], atol=1e-3)
    assert np.isnan(got["target_lat"][~ok]).all()


def test_cli_errors_are_one_line_exit_2(data_dir, capsys):
    cases = [
        (["replay", str(data_dir / ULOG), "--target", "gimbal"], "gimbal attitude in a known"),
        (["replay", str(data_dir / DJI), "--target", "55.5,10.7"], "--target needs 3"),
        (["replay", str(data_dir / DJI), "--target", "95,10.7,0"], "latitude"),
        (
            [
                "replay",
                str(data_dir / DJI),
                "--target",
                "55,10,0",
                "--mount-file",
                "/nonexistent.toml",
            ],
            "mount file",
        ),
    ]
    for argv, msg in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1


def test_bench_log_without_gps_needs_a_position(data_dir, tmp_path, capsys):
    # the bench telemetry log has no GPS fix: no valid row (exit 1) unless a position is given
    p = str(data_dir / "ardupilot/fs-batt.tlog")
    assert main(["replay", p, "--target", "47.0,8.0,400", "--json"]) == 1
    s = json.loads(capsys.readouterr().out)
    assert s["valid_rows"] == 0 and any("no usable position" in w for w in s["warnings"])
    assert (
        main(["replay", p, "--target", "47.0,8.0,400", "--position", "47.0005,8.0,450", "--json"])
        == 0
    )
    s = json.loads(capsys.readouterr().out)
    from pymavlink import mavutil

    ref = mavutil.mavlink_connection(p)  # one row per ATTITUDE message of the log
    n_att = 0
    while ref.recv_match(type="ATTITUDE") is not None:
        n_att += 1
    assert s["valid_rows"] == s["rows"] == n_att > 0
    assert -90 < s["pitch_deg"]["min"] < -30  # target 50 m below and ~56 m away


def test_info_json_lists_streams_gps_and_gimbal(data_dir, capsys):
    assert main(["info", str(data_dir / DJI), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["format"] == "dji-csv" and d["gimbal"]["frame"] == "earth"
    assert d["streams"]["attitude"]["rate_hz"] == pytest.approx(10.0, abs=0.01)
    # the CSV's own record: every row with OSD.isGPSused and a non-zero position
    with open(data_dir / DJI, newline="") as fh:
        used = sum(r["OSD.isGPSused"].strip().lower() == "true"
                   and float(r["OSD.latitude"]) != 0 and float(r["OSD.longitude"]) != 0
                   for r in csv.DictReader(fh))
    assert d["gps"]["usable"] == used > 0 and d["parse_time_s"] > 0
    assert main(["info", str(data_dir / PILOT), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    from pymavlink import DFReader

    ref = DFReader.DFReader_binary(str(data_dir / PILOT))  # GPS.Status < 3: no 3-D fix
    no_fix = 0
    while (msg := ref.recv_match(type="GPS")) is not None:
        no_fix += getattr(msg, "I", 0) == 0 and msg.Status < 3
    assert d["gps"]["flags"]["no_3d_fix"] == no_fix > 0 and d["gimbal"] is None
    assert main(["info", str(data_dir / ULOG)]) == 0
    out = capsys.readouterr().out
    assert "logger dropouts: 1" in out and "vehicle_gps_position" in out


def test_progress_bar_only_on_a_terminal(monkeypatch):
    import io
    import sys

    from steadyaim.cli.info import progress_bar

    cb, close = progress_bar(True, "parsing")
    assert cb is None  # pytest's stderr is not a TTY
    fake = io.StringIO()
    fake.isatty = lambda: True
    monkeypatch.setattr(sys, "stderr", fake)
    cb, close = progress_bar(False, "parsing")  # --json
    assert cb is None
    cb, close = progress_bar(True, "parsing")
    cb(50, 100)
    cb(100, 100)
    close()
    assert "parsing" in fake.getvalue() and "100" in fake.getvalue()


def test_attitude_matrix_of_dji_is_the_log_matrix(dji):
    # replay uses yaw/pitch/roll; they rebuild the log's C_body_from_geo exactly
    C = attitude_matrix(dji.yaw, dji.pitch, dji.roll, sequence="zxy")
    np.testing.assert_allclose(C, dji.C_body_from_geo, atol=1e-12)


def test_mount_file_is_applied(data_dir, tmp_path, capsys):
    from steadyaim.io.mountfile import MountSpec, write_mount_file

    mf = tmp_path / "MOUNT.toml"
    spec = MountSpec(np.deg2rad(3.0), np.deg2rad(-2.0), np.deg2rad(1.0), sequence="paper")
    write_mount_file(mf, spec)
    target = ",".join(str(x) for x in DJI_TARGET)
    out = tmp_path / "m.csv"
    argv = ["replay", str(data_dir / DJI), "--target", target, "--mount-file", str(mf)]
    assert main(argv + ["--out", str(out), "--json"]) == 0
    capsys.readouterr()
    got = np.genfromtxt(out, delimiter=",", names=True)
    log = load_log(data_dir / DJI)
    ref = replay(log, DJI_TARGET, mount=mount_matrix(spec.angles, sequence="paper"))
    np.testing.assert_allclose(got["pitch_deg"], np.rad2deg(ref.pitch), atol=1e-5)
    d = (got["azimuth_deg"] - np.rad2deg(ref.azimuth) + 180) % 360 - 180
    assert np.abs(d).max() < 1e-5
    plain = replay(log, DJI_TARGET)
    assert np.abs(np.rad2deg(plain.pitch - ref.pitch)).max() > 1.0
