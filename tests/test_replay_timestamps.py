"""Replay's attitude filter takes the log's time stamps (the time-stamped Kalman filter of
issue 16.3): a gap is stepped by its length, not by one median interval.

Real DJI flight (10 Hz) with 3 s of rows removed, as a logger dropout does; the oracle
for "what the filter should have done" is the same filter over the complete flight.
"""

from __future__ import annotations

import csv

import numpy as np

from steadyaim.analysis.replay import replay, replay_angles
from steadyaim.geometry.aiming import aim
from steadyaim.io.logs import load_log
from steadyaim.io.logs._series import sample_interval

DJI = "dji/phantom4pro_flight_part1.csv"
TARGET = (55.5073, 10.7178, 21.17)
CUT = slice(600, 630)  # 3.0 s of the flight's 10 Hz rows


def _cut_log(data_dir, tmp_path):
    with open(data_dir / DJI, newline="") as f:
        rows = list(csv.reader(f))
    body = rows[1:]
    del body[CUT]
    p = tmp_path / "gap.csv"
    with open(p, "w", newline="") as f:
        csv.writer(f).writerows([rows[0]] + body)
    return load_log(p)


def test_replay_filter_is_the_time_stamped_filter_of_the_attitude(data_dir, tmp_path):
    # oracle: FilterPy's cv filter on the attitude, Φ(dt), Q(dt) of each interval (the gap
    # too), aimed along the replay's line of sight
    from _filterpy_attitude import filterpy_attitude

    log = _cut_log(data_dir, tmp_path)
    assert any(abs(g[1] - 3.1) < 0.05 for g in log.streams["attitude"].gaps)
    res = replay(log, TARGET, filter="cv")
    att = filterpy_attitude(np.c_[log.yaw, log.pitch, log.roll], "cv", t=log.time)
    ref = aim(att[:, 0], att[:, 1], att[:, 2], res.target_azimuth, res.target_pitch)
    np.testing.assert_allclose(res.pitch_filtered, ref[1], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (res.azimuth_filtered - ref[0]))), 0,
                               atol=1e-9)


def test_a_gap_is_stepped_by_its_length(data_dir, tmp_path):
    full = load_log(data_dir / DJI)
    log = _cut_log(data_dir, tmp_path)
    ref = replay(full, TARGET, filter="cv")
    res = replay(log, TARGET, filter="cv")
    # the old way: one fixed step (the median interval) across the gap
    fixed = replay_angles(log.yaw, log.pitch, log.roll, res.target_azimuth, res.target_pitch,
                          filter="cv", dt=sample_interval(log.time))
    after = slice(CUT.start, CUT.start + 20)  # the 2 s after the gap, in the cut log's rows
    full_rows = slice(CUT.stop, CUT.stop + 20)
    np.testing.assert_array_equal(log.time[after], full.time[full_rows])
    err_ts = np.rad2deg(res.pitch_filtered[after] - ref.pitch_filtered[full_rows])
    err_fixed = np.rad2deg(fixed[3][after] - ref.pitch_filtered[full_rows])
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(err_ts) < 0.5 * rms(err_fixed)
    # and far from the gap both agree with the complete flight (the filter has forgotten it)
    late = slice(CUT.start + 200, CUT.start + 300)
    assert np.abs(res.pitch_filtered[late]
                  - ref.pitch_filtered[CUT.stop + 200 : CUT.stop + 300]).max() < np.deg2rad(0.01)
