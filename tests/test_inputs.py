"""The shared input layer (steadyaim._validate, cli/_inputs.py) and the library entry
points of issue 11: each rule with an independent oracle (Python's exact integers,
the file system's own idea of a file, the documented limits)."""

from __future__ import annotations

import math
import os
import socket

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import steadyaim as sa
from steadyaim._validate import (
    InputError,
    finite_number,
    geodetic_point,
    reduce_degrees,
    regular_file,
)
from steadyaim.io.files import read_text

# ---------------------------------------------------------------- exact angle reduction


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_reduce_degrees_is_exact(x):
    """Oracle: exact rational arithmetic. Every float is a dyadic rational, so its
    remainder modulo 360 is computable exactly with integers; the reduced value must
    equal it (shifted into (-180, 180]) with no rounding at all."""
    from fractions import Fraction

    r = Fraction(x) % 360
    if r > 180:
        r -= 360
    got = reduce_degrees(x)
    assert Fraction(got) == r
    assert -180 < got <= 180
    arr = reduce_degrees(np.array([x, -x]))
    assert Fraction(float(arr[0])) == r


def test_reduce_degrees_issue_example():
    assert reduce_degrees(1e20) == -80.0  # 10**20 mod 360 = 280
    assert sa.aim(1e20, 0.0, 0.0, 30.0, 10.0, degrees=True)[0] == pytest.approx(110.0, abs=1e-12)
    arr = sa.aim(np.array([1e20, 280.0]), 0.0, 0.0, 30.0, 10.0, degrees=True)[0]
    assert arr[0] == arr[1]  # the reduced angle IS 280 degrees, bit for bit


# ---------------------------------------------------------------- numbers and positions


@pytest.mark.parametrize("v", ["nan", "inf", "-inf", "1e999", "x", "", None, True])
def test_finite_number_refuses(v):
    with pytest.raises(InputError, match="--opt"):
        finite_number(v, "--opt")


def test_geodetic_ranges():
    assert geodetic_point(90, -180, 0) == (90.0, -180.0, 0.0)
    assert geodetic_point(-90, 359.5, -5) == (-90.0, 359.5, -5.0)
    with pytest.raises(InputError, match="latitude out of range: 999"):
        geodetic_point(999, 0, 0, "target")
    with pytest.raises(InputError, match="longitude out of range: 500"):
        geodetic_point(52.8, 500, 0, "target")
    with pytest.raises(InputError, match="longitude out of range: 360"):
        geodetic_point(0, 360, 0)
    with pytest.raises(InputError, match="altitude must be finite"):
        geodetic_point(0, 0, math.nan)


# ---------------------------------------------------------------- files


def test_target_direction_geodetic_longitude_range():
    """Both conventions name the same meridian; beyond them the input is refused."""
    a = sa.target_direction_geodetic(52.0, 359.0, 0.0, 52.0, -1.0, 100.0, degrees=True)
    assert a.range == pytest.approx(100.0, abs=1e-6)  # 359° E is 1° W
    for lon in (500.0, 360.0, -180.5):
        with pytest.raises(ValueError, match="lon out of range"):
            sa.target_direction_geodetic(52.0, lon, 0.0, 52.0, 0.0, 0.0, degrees=True)


def test_regular_file_kinds(tmp_path):
    """Oracle: os.stat's file type, for each kind of path a user can give."""
    f = tmp_path / "a.csv"
    f.write_text("x\n")
    assert regular_file(f) == f
    os.mkfifo(tmp_path / "fifo")
    s = socket.socket(socket.AF_UNIX)
    try:
        s.bind(str(tmp_path / "sock"))
        cases = {"/dev/zero": "a device", str(tmp_path): "a directory",
                 str(tmp_path / "fifo"): "a FIFO", str(tmp_path / "sock"): "a socket",
                 str(tmp_path / "nope"): "not found", "": "empty path"}
        for path, words in cases.items():
            with pytest.raises(InputError, match=words) as e:
                regular_file(path, "input file")
            if path:
                assert path in str(e.value)
    finally:
        s.close()
    with pytest.raises(InputError, match="limit"):
        regular_file(f, max_bytes=1)


def test_read_text_names_the_file_on_binary_data(tmp_path):
    p = tmp_path / "r.bin"
    p.write_bytes(b"ab\xa8cd")
    with pytest.raises(InputError, match=r"r\.bin is not a text file \(byte 0xa8 at offset 2"):
        read_text(p)
    p.write_bytes(b"ab\x00cd")
    with pytest.raises(InputError, match="NUL byte"):
        read_text(p)
    p.write_bytes("\ufeffhé".encode())
    assert read_text(p) == "hé"


# ---------------------------------------------------------------- library entry points


def test_aim_refuses_pitch_beyond_90_consistently():
    with pytest.raises(ValueError, match="target_pitch must be within ±90°; got 95"):
        sa.aim(0.0, 0.0, 0.0, 0.0, 95.0, degrees=True)
    with pytest.raises(ValueError, match="^pitch must be within"):
        sa.aim(0.0, 95.0, 0.0, 0.0, 10.0, degrees=True)
    with pytest.raises(ValueError, match="target_pitch"):
        sa.aim(np.zeros(3), 0.0, 0.0, 0.0, np.radians([0, 10, 95]))
    with pytest.raises(ValueError, match="target_pitch"):
        sa.Aimer(degrees=True).step(0, 0, 0, 0, -90.5)
    # exactly ±90 is a pitch, not an error
    az, el = sa.aim(0.0, 90.0, 0.0, 0.0, -90.0, degrees=True)
    assert math.isfinite(az) and math.isfinite(el)


def test_simulate_flight_refuses_a_window_shorter_than_two_samples():
    from steadyaim.sim import preset_scenario, simulate_flight

    scn = preset_scenario("weak")
    with pytest.raises(ValueError, match="shorter than two samples at 100 Hz"):
        simulate_flight(scn, seed=0, duration=0.001)


def test_kalman_refuses_measurements_whose_square_overflows():
    from steadyaim.estimation.kalman import KalmanFilter, KalmanState, paper_params

    p = paper_params(k=2)
    kf = KalmanFilter(p, KalmanState(np.zeros(p.n), np.eye(p.n)))
    for z in ([1e308, 0.0], np.array([1e308, 0.0]), np.array([-1e151, 0.0])):
        with pytest.raises(ValueError, match="1e\\+150"):
            kf.step(z)
    with pytest.raises(ValueError, match="1e\\+150"):
        kf.run(np.array([[0.0, 0.0], [1e200, 0.0]]))
    x = kf.step([1e150, 0.0])  # the limit itself is a (silly but) finite measurement
    assert np.all(np.isfinite(x))


def test_replay_refuses_nan_target_and_position():
    from steadyaim.io.logs import load_log

    log = load_log(os.path.join(os.path.dirname(__file__), "data", "ardupilot", "fs-batt.tlog"))
    with pytest.raises(ValueError, match="target latitude must be finite"):
        sa.replay(log, (math.nan, 8.0, 400.0), position=(47.0, 8.0, 450.0))
    with pytest.raises(ValueError, match="position altitude must be finite"):
        sa.replay(log, (47.0, 8.0, 400.0), position=(47.0, 8.0, math.nan))
    with pytest.raises(ValueError, match="target longitude out of range"):
        sa.replay(log, (47.0, 500.0, 400.0), position=(47.0, 8.0, 450.0))
    res = sa.replay(log, (47.0, 8.0, 400.0), position=(47.0005, 8.0, 450.0))
    assert res.valid.all() and np.all(np.isfinite(res.azimuth[res.valid]))


def test_mount_file_rules(tmp_path):
    from steadyaim.io.mountfile import load_mount_file

    base = "[mount]\nyaw_deg = 1.0\npitch_deg = 2.0\nroll_deg = 3.0\n"
    p = tmp_path / "M.toml"
    for extra, words in [("yaw_std = 1\n", "unknown key 'yaw_std'"),
                         ("yaw_std_deg = -1\npitch_std_deg = 1\nroll_std_deg = 1\n", ">= 0"),
                         ("yaw_std_deg = 1\n", "missing"),
                         ("[other]\nx = 1\n", "unknown key 'other'")]:
        p.write_text(base + extra)
        with pytest.raises(ValueError, match=words) as e:
            load_mount_file(p)
        assert str(p) in str(e.value)
    p.write_text(base.replace("2.0", "95.0"))
    with pytest.raises(ValueError, match="pitch_deg must be within ±90°"):
        load_mount_file(p)
    p.write_text(base.replace("1.0", "1e20"))  # yaw reduced exactly: 1e20 mod 360 = 280
    assert math.degrees(load_mount_file(p).yaw) == pytest.approx(-80.0)


def test_dji_csv_without_a_needed_column_names_it(tmp_path):
    """Oracle: the file's own header, with OSD.yaw removed."""
    from pathlib import Path

    from _fuzz import check_contract, run_cli

    src = Path(__file__).parent / "data" / "dji" / "phantom4pro_flight_part1.csv"
    lines = src.read_text(encoding="utf-8").splitlines()[:40]
    drop = lines[0].split(",").index("OSD.yaw")
    out = [",".join(c for k, c in enumerate(line.split(",")) if k != drop) for line in lines]
    p = tmp_path / "noyaw.csv"
    p.write_text("\n".join(out) + "\n")
    r = run_cli(["info", str(p), "--json"])
    check_contract(r, names=[str(p)])
    assert r.rc == 2 and "OSD.yaw" in r.err and "unsupported" not in r.err


def test_gps_latitude_999_is_out_of_range_not_zero(tmp_path):
    """Oracle: the file's own rows with OSD.latitude set to 999 in ten of them."""
    import json
    from pathlib import Path

    from _fuzz import run_cli

    src = Path(__file__).parent / "data" / "dji" / "phantom4pro_flight_part1.csv"
    lines = src.read_text(encoding="utf-8").splitlines()[:120]
    col = lines[0].split(",").index("OSD.latitude")
    rows = [line.split(",") for line in lines[1:]]
    for r in rows[50:60]:
        r[col] = "999"
    p = tmp_path / "lat999.csv"
    p.write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    r = run_cli(["info", str(p), "--json"])
    assert r.rc == 0, r.err
    flags = json.loads(r.out)["gps"]["flags"]
    assert flags["out_of_range"] >= 1 and flags["zero_position"] == 0


def test_gimbal_look_points_refuse_a_nan_ground():
    from pathlib import Path

    from steadyaim.analysis.replay import gimbal_look_points
    from steadyaim.io.logs import load_log

    log = load_log(Path(__file__).parent / "data" / "dji" / "phantom4pro_flight_part1.csv")
    with pytest.raises(ValueError, match="ground_alt_m must be finite"):
        gimbal_look_points(log, ground_alt_m=math.nan)
    la, lo, al, ok = gimbal_look_points(log, ground_alt_m=0.0)
    assert np.all(np.isfinite(la[ok]))


def test_load_log_refuses_a_device():
    """The library too: /dev/zero is not a regular file (it used to be an 'empty file')."""
    from steadyaim.io.logs import load_log

    with pytest.raises(ValueError, match="/dev/zero is not a regular file"):
        load_log("/dev/zero")


def test_filter_window_is_bounded(tmp_path):
    """Found by the fuzz suite: --window 1000000000 allocated its buffer and hung."""
    from _fuzz import check_contract, run_cli

    from steadyaim.estimation.kalman import adaptive_params
    from steadyaim.estimation.kalman.params import MAX_ADAPT_WINDOW

    p = tmp_path / "in.csv"
    p.write_text("time,a\n" + "".join(f"{i * 0.1:.1f},{i % 7}\n" for i in range(30)))
    r = run_cli(["filter", str(p), "--model", "adaptive", "--window", "1000000000", "--json"],
                timeout=10)
    check_contract(r)
    assert r.rc == 2 and "--window must be within 1..30" in r.err
    with pytest.raises(ValueError, match="adapt_window must be <="):
        adaptive_params(k=1, window=MAX_ADAPT_WINDOW + 1)
