"""Log reading edge cases: what a user's own logs hit (frame flags, appended data, odd stamps)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from steadyaim.io.logs import load_log


def _gimbal_tlog(path, flags: int) -> None:
    """A tlog (pymavlink encoder) with attitude and one gimbal status per sample, given flags."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    out = bytearray()
    gq = Rotation.from_euler("ZYX", [0.3, -0.5, 0.0]).as_quat()  # xyzw
    for k in range(20):
        tb = 1000 + 100 * k
        q = Rotation.from_euler("ZYX", [0.1 * k, 0.05, -0.02]).as_quat()
        msgs = [
            mav.attitude_quaternion_encode(tb, q[3], q[0], q[1], q[2], 0.0, 0.0, 0.0),
            mav.gimbal_device_attitude_status_encode(
                0, 0, tb + 5, flags, [gq[3], gq[0], gq[1], gq[2]], 0, 0, 0, 0
            ),
        ]
        for j, msg in enumerate(msgs):
            out += struct.pack(">Q", 1_700_000_000_000_000 + tb * 1000 + 10 * j) + msg.pack(mav)
    path.write_bytes(bytes(out))


@pytest.mark.parametrize(
    "flags, frame",
    [
        (16, "earth"),  # legacy: YAW_LOCK alone means earth frame
        (0, "body"),  # legacy: no lock, vehicle frame
        (16 | 32, "body"),  # yaw-locked gimbal reporting in the VEHICLE frame (explicit flag wins)
        (64, "earth"),  # explicit earth frame without yaw lock (follow mode, earth-frame report)
        (16 | 64, "earth"),
    ],
)
def test_gimbal_device_frame_follows_the_explicit_frame_flags(tmp_path, flags, frame):
    # MAVLink GIMBAL_DEVICE_ATTITUDE_STATUS: YAW_IN_VEHICLE_FRAME / YAW_IN_EARTH_FRAME decide the
    # quaternion's frame; YAW_LOCK only when neither is set. A vehicle-frame attitude taken as
    # earth frame would put every DJI-style look point off by the vehicle heading.
    p = tmp_path / "gimbal.tlog"
    _gimbal_tlog(p, flags)
    log = load_log(p)
    assert log.gimbal is not None and log.gimbal.frame == frame
    np.testing.assert_allclose(log.gimbal.yaw, 0.3, atol=1e-6)


def test_ulog_with_appended_data_sections_is_read_whole_without_a_false_truncation(data_dir):
    # pyulog's edge-case file: data appended at three offsets after the first section; the
    # loader's own message-header walk must not call that a truncated file
    from pyulog import ULog

    p = data_dir / "px4" / "sample_appended_multiple.ulg"
    log = load_log(p)
    ref = ULog(str(p), ["vehicle_attitude"])
    assert ref.has_data_appended
    d = next(x.data for x in ref.data_list if x.name == "vehicle_attitude" and x.multi_id == 0)
    np.testing.assert_array_equal(log.time, d["timestamp"] / 1e6)
    q = np.stack([d[f"q[{i}]"] for i in range(4)], 1)
    ypr = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")
    np.testing.assert_allclose(np.angle(np.exp(1j * (log.yaw - ypr[:, 0]))), 0, atol=1e-12)
    np.testing.assert_allclose(log.pitch, ypr[:, 1], atol=1e-12)
    np.testing.assert_allclose(log.roll, ypr[:, 2], atol=1e-12)
    assert not any("truncat" in w or "mid-message" in w for w in log.warnings), log.warnings


def test_rate_of_alternating_intervals_is_the_mean_not_the_median():
    # PX4 publishes vehicle_attitude at alternating 8 ms / 12 ms (sample.ulg): 100 samples/s
    # over the log, which the median interval (12 ms) reported as 83.3 Hz
    from steadyaim.analysis.replay import replay
    from steadyaim.geometry.rotations import attitude_matrix
    from steadyaim.io.logs._assemble import LogRecords, assemble
    from steadyaim.io.logs._series import clean_times

    t = 100.0 + np.cumsum(np.tile([0.008, 0.012], 200))
    keep, st = clean_times("vehicle_attitude", t)
    assert keep.all() and st.gaps == ()
    assert st.rate_hz == pytest.approx(100.0, rel=1e-3)
    n = t.shape[0]
    log = assemble(LogRecords(
        path="synthetic",
        fmt="ulog",
        att_time=t,
        C_body_from_geo=attitude_matrix(np.zeros(n), np.zeros(n), np.zeros(n)),
        attitude_source="synthetic",
        att_name="vehicle_attitude",
    ))
    assert log.streams["attitude"].rate_hz == pytest.approx(100.0, rel=1e-3)
    s = replay(log, (47.001, 8.0, 400.0), position=(47.0, 8.0, 450.0)).summary()
    assert s["sample_rate_hz"] == pytest.approx(100.0, rel=1e-3)
    # a real gap (here 1 s) is still left out of the rate, and reported
    t2 = np.concatenate([t, t[-1] + 1.0 + 0.01 * np.arange(1, 50)])
    _, st2 = clean_times("vehicle_attitude", t2)
    assert len(st2.gaps) == 1 and st2.rate_hz == pytest.approx(100.0, rel=1e-3)


def test_replay_says_it_does_not_apply_a_pitch_encoder_zero_from_the_mount_file(
    data_dir, tmp_path, capsys
):
    import json

    from steadyaim.cli import main
    from steadyaim.io.mountfile import MountSpec, write_mount_file

    with_zero = tmp_path / "with_zero.toml"
    write_mount_file(
        with_zero, MountSpec(0.01, -0.02, 0.005, meta={"joint_pitch_offset_deg": 0.29})
    )
    plain = tmp_path / "plain.toml"
    write_mount_file(plain, MountSpec(0.01, -0.02, 0.005))
    dji = str(data_dir / "dji" / "phantom4pro_flight_part1.csv")
    target = "55.5073,10.7178,21.17"
    got = {}
    for f in (with_zero, plain):
        assert main(["replay", dji, "--target", target, "--mount-file", str(f), "--json"]) == 0
        got[f.name] = json.loads(capsys.readouterr().out)
    assert any("pitch-encoder zero of +0.2900" in w for w in got["with_zero.toml"]["warnings"])
    assert not any("encoder" in w for w in got["plain.toml"]["warnings"])
    # the angles themselves are the same: the zero is reported, not folded in
    assert got["with_zero.toml"]["pitch_deg"] == got["plain.toml"]["pitch_deg"]


@pytest.mark.parametrize("jump", [0.05, 0.5, 5.0])
def test_a_single_stamp_jumping_ahead_costs_one_sample_not_all_it_overtook(jump):
    from steadyaim.io.logs import clean_times

    t = 10.0 + 0.005 * np.arange(400)  # 200 Hz
    t_bad = t.copy()
    t_bad[150] += jump
    keep, st = clean_times("vehicle_attitude", t_bad)
    expect = np.ones(400, dtype=bool)
    expect[150] = False
    np.testing.assert_array_equal(keep, expect)
    assert st.n_spikes == 1 and st.n_backwards == 0
    # a stamp that steps back and stays (clock step) is still the later one dropped
    t_step = t.copy()
    t_step[150:] -= 0.0075
    keep2, st2 = clean_times("vehicle_attitude", t_step)
    assert st2.n_spikes == 0 and np.flatnonzero(~keep2).tolist() == [150]


def test_tlog_attitude_of_another_component_of_the_vehicle_is_not_mixed_in(tmp_path):
    # a gimbal controller (component 154) with the vehicle's system id sending its own ATTITUDE
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    ap = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    gimbal = mavlink2.MAVLink(None, srcSystem=1, srcComponent=154)
    out = bytearray()
    for k in range(40):
        tb = 1000 + 100 * k
        msgs = [(ap, ap.attitude_encode(tb, 0.02, 0.05, 0.1 * k, 0.0, 0.0, 0.0))]
        if k % 2 == 0:
            msgs.append((gimbal, gimbal.attitude_encode(tb + 50, 0.0, -1.2, 2.5, 0.0, 0.0, 0.0)))
        for j, (sender, msg) in enumerate(msgs):
            out += struct.pack(">Q", 1_700_000_000_000_000 + tb * 1000 + 10 * j) + msg.pack(sender)
    p = tmp_path / "two_components.tlog"
    p.write_bytes(bytes(out))
    log = load_log(p)
    assert len(log) == 40
    np.testing.assert_allclose(log.pitch, 0.05, atol=1e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (log.yaw - 0.1 * np.arange(40)))), 0, atol=1e-6)
    assert any("component(s) [154] ignored" in w for w in log.warnings)


def test_median_is_numpys_median():
    # the loaders' one-partition median: numpy's own value on odd / even / tiny / empty
    # arrays, with NaN (NaN) and infinities
    from steadyaim.io.logs._series import median

    rng = np.random.default_rng(4)
    for n in [0, 1, 2, 3, 4, 5, 10, 11, 1000, 1001]:
        for k in range(30):
            x = rng.normal(size=n) * [1.0, 1e-3, 1e6][k % 3]
            if n and k % 5 == 1:
                x[rng.integers(n)] = np.nan
            if n and k % 4 == 2:
                x[rng.integers(n)] = -np.inf
            ref = float(np.median(x)) if n else float("nan")
            got = median(x)
            assert got == ref or (np.isnan(got) and np.isnan(ref)), (n, k)


def test_successive_captures_each_get_their_own_output():
    # the capture file is kept between captures: each capture sees only what was written
    # during it, at the fd level and by Python
    import os

    from steadyaim.io.logs._assemble import captured_output

    with captured_output() as first:
        os.write(1, b"one\n")
        print("py one")
    with captured_output() as second:
        os.write(2, b"two\n")
    with captured_output() as outer:
        os.write(1, b"three\n")
        with captured_output() as inner:
            os.write(1, b"four\n")
    assert first == ["one", "py one"] and second == ["two"]
    assert inner == ["four"] and outer == ["three", "four"]


def test_a_clean_stream_is_reported_as_the_full_clean_up_reports_it():
    # clean_times answers a finite strictly increasing stream at once; the full clean-up
    # (made to run by a NaN stamp appended, which it drops and counts) reports the same
    from steadyaim.io.logs._series import clean_times

    rng = np.random.default_rng(8)
    for k in range(40):
        n = int(rng.integers(2, 400))
        t = 100.0 + np.cumsum(rng.exponential(0.05, n) + 1e-6)
        if k % 3 == 0:
            t[rng.integers(1, n):] += rng.uniform(1.0, 30.0)  # a gap
        keep, st = clean_times("s", t)
        keep2, st2 = clean_times("s", np.append(t, np.nan))
        assert keep.all() and keep2[:-1].all() and not keep2[-1]
        assert (st.count, st.raw_count, st.n_backwards, st.n_spikes) == (n, n, 0, 0)
        assert (st2.raw_count, st2.n_backwards) == (n + 1, 1)
        assert (st.start, st.end, st.rate_hz, st.gaps) == (st2.start, st2.end, st2.rate_hz,
                                                           st2.gaps)


def test_gimbal_statuses_with_a_zero_quaternion_are_skipped_not_fatal(tmp_path):
    # ArduPilot sends GIMBAL_DEVICE_ATTITUDE_STATUS with q = 0 until the gimbal's attitude
    # is known (the shared SITL gcs tlog has 22 such); the load failed on them
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    out = bytearray()
    gq = Rotation.from_euler("ZYX", [0.3, -0.5, 0.0]).as_quat()  # xyzw
    zero = [k for k in range(20) if k < 3 or k == 11]
    for k in range(20):
        tb = 1000 + 100 * k
        q = Rotation.from_euler("ZYX", [0.1 * k, 0.05, -0.02]).as_quat()
        g = [0.0] * 4 if k in zero else [gq[3], gq[0], gq[1], gq[2]]
        msgs = [mav.attitude_quaternion_encode(tb, q[3], q[0], q[1], q[2], 0.0, 0.0, 0.0),
                mav.gimbal_device_attitude_status_encode(0, 0, tb + 5, 16, g, 0, 0, 0, 0)]
        for j, msg in enumerate(msgs):
            out += struct.pack(">Q", 1_700_000_000_000_000 + tb * 1000 + 10 * j) + msg.pack(mav)
    p = tmp_path / "zero_q.tlog"
    p.write_bytes(bytes(out))
    for reader in ("fast", "pymavlink"):
        from steadyaim.io.logs import load_tlog

        log = load_tlog(p, reader=reader)
        assert len(log) == 20 and len(log.gimbal.time) == 20 - len(zero)
        assert np.allclose(log.gimbal.yaw, 0.3) and np.allclose(log.gimbal.pitch, -0.5)
        assert any(f"{len(zero)} of 20 GIMBAL_DEVICE_ATTITUDE_STATUS" in w for w in log.warnings)
