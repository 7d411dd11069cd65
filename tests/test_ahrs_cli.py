"""``steadyaim ahrs``: BROAD, CSV, PX4 and ArduPilot inputs; scores, outputs, errors."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import steadyaim.ahrs as ahrs
from steadyaim.cli import main
from steadyaim.io.imu import load_broad


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_broad_trial_scores_as_the_library(data_dir, capsys, tmp_path, saved_figures):
    f = data_dir / "broad" / "25_disturbed_tapping_B.hdf5"
    out, png = tmp_path / "q.csv", tmp_path / "q.png"
    s = _json(capsys, ["ahrs", str(f), "--json", "--out", str(out), "--plot", str(png)])
    t = load_broad(f)
    want = ahrs.broad_rmse(ahrs.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz),
                           t.opt_quat, t.movement)
    for k, v in want.items():
        assert s[k] == pytest.approx(v, rel=1e-12)
    assert s["scored_samples"] == int((t.movement & np.isfinite(t.opt_quat[:, 0])).sum())
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == t.n and float(rows[-1]["qw"]) == pytest.approx(s["final_q_wxyz"][0])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the figure: roll / pitch / yaw in degrees (estimate and the optical reference), then
    # the heading and inclination errors, whose RMS over the scored samples is the JSON's
    axes = saved_figures["q.png"].axes
    assert [a.get_ylabel() for a in axes] == ["roll (deg)", "pitch (deg)", "yaw (deg)",
                                              "error (deg)"]
    assert axes[-1].get_xlabel() == "time (s)"
    for a in axes[:3]:
        est, ref = a.get_lines()
        assert len(est.get_xdata()) == t.n and np.nanmax(np.abs(est.get_ydata())) <= 180.0
    heading, incl = axes[3].get_lines()
    scored = t.movement & np.isfinite(t.opt_quat[:, 0])
    for line, key in ((heading, "heading_rmse_deg"), (incl, "inclination_rmse_deg")):
        y = np.asarray(line.get_ydata())[scored]
        assert np.sqrt(np.mean(y**2)) == pytest.approx(s[key], rel=1e-9)


def test_csv_round_trip_with_reference(tmp_path, capsys):
    rate, n = 100.0, 2000
    t = np.arange(n) / rate
    w = 0.5
    ang = w * t  # constant yaw rate about the vertical from identity
    q = np.column_stack([np.cos(ang / 2), 0 * t, 0 * t, np.sin(ang / 2)])
    mag_enu = np.array([0.0, 20.0, -40.0])
    c, s_ = np.cos(ang), np.sin(ang)
    mag = np.column_stack([c * mag_enu[0] + s_ * mag_enu[1], -s_ * mag_enu[0] + c * mag_enu[1],
                           np.full(n, mag_enu[2])])
    p = tmp_path / "imu.csv"
    with open(p, "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["time", "gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z",
                     "mag_x", "mag_y", "mag_z", "ref_qw", "ref_qx", "ref_qy", "ref_qz"])
        for i in range(n):
            wr.writerow([t[i], 0, 0, w, 0, 0, 9.81, *mag[i], *q[i]])
    s = _json(capsys, ["ahrs", str(p), "--json"])
    assert s["total_rmse_deg"] < 0.05 and s["rate_hz"] == pytest.approx(rate)
    s6 = _json(capsys, ["ahrs", str(p), "--json", "--no-mag"])
    assert s6["heading_free"] and s6["total_rmse_deg"] < 0.05


def test_px4_and_ardupilot_logs(data_dir, capsys):
    s = _json(capsys, ["ahrs", str(data_dir / "px4" / "sample_log_small.ulg"), "--json"])
    assert s["reference"].startswith("vehicle_attitude") and s["sensor_frame"] == "FRD body"
    assert s["inclination_rmse_deg"] < 1.0  # the autopilot's own EKF as the oracle
    s = _json(capsys, ["ahrs", str(data_dir / "ardupilot" /
                                   "uob_2023-07-06_10-12-18_first1200k.bin"), "--json"])
    assert s["reference"].startswith("ATT") and s["samples"] > 500
    assert s["inclination_rmse_deg"] < 8.0  # IMU logged at only 25 Hz in this log
    assert any("declination" in w for w in s["warnings"])


def test_input_errors_exit_2(tmp_path, capsys):
    assert main(["ahrs", str(tmp_path / "none.csv")]) == 2
    assert "none.csv" in capsys.readouterr().err
    p = tmp_path / "bad.csv"
    p.write_text("time,gyr_x\n0,1\n")
    assert main(["ahrs", str(p)]) == 2
    assert "missing column(s) gyr_y" in capsys.readouterr().err
    p = tmp_path / "g.csv"
    p.write_text("time,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z\n" +
                 "".join(f"{i / 100},0,0,0,0,0,1.0\n" for i in range(50)))
    assert main(["ahrs", str(p)]) == 2
    assert "in g" in capsys.readouterr().err
    p = tmp_path / "x.txt"
    p.write_text("hello")
    assert main(["ahrs", str(p)]) == 2
    assert "unsupported input" in capsys.readouterr().err
