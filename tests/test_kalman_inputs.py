"""Kalman filter inputs: units, argument names, CLI input files."""

import csv

import numpy as np
import pytest

from steadyaim.cli import main
from steadyaim.estimation.kalman import (
    KalmanFilter,
    adaptive_params,
    filter_angles,
    paper_params,
    paper_state,
)


def test_paper_preset_in_degrees_equals_the_radian_filter():
    # degrees_unit=False is "a filter in degrees"; its innovations used to be wrapped at
    # ±pi (a +9.8° innovation became -2.77°, pulling the estimate the wrong way)
    rng = np.random.default_rng(3)
    z_deg = np.array([120.2, 60.1, 80.0]) + np.array([10.0, -7.0, 4.0]) + rng.normal(
        0, 0.3, (200, 3))
    x0 = [120.2, 60.1, 80.0]
    kd = KalmanFilter(paper_params(degrees_unit=False), paper_state(x0, degrees_unit=False))
    kr = KalmanFilter(paper_params(), paper_state(x0, degrees=True))
    first = kd.step(z_deg[0])
    assert first[0] > 120.2  # moved towards the 130° measurement
    xd = np.vstack([first, kd.run(z_deg[1:]).x])
    xr = np.rad2deg(np.vstack([kr.step(np.deg2rad(z_deg[0])), kr.run(np.deg2rad(z_deg[1:])).x]))
    np.testing.assert_allclose(xd, xr, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "kw, name",
    [({"gate": "a"}, "gate"), ({"alpha": "x"}, "adapt_alpha"), ({"adapt_max": None}, "adapt_max")],
)
def test_non_numeric_parameters_name_the_argument(kw, name):
    with pytest.raises(ValueError, match=f"^{name} must be a number"):
        adaptive_params(3, **kw)


def test_infinite_gyro_rate_names_rates():
    z = np.zeros((5, 2))
    with pytest.raises(ValueError, match="^rates must not contain inf"):
        filter_angles(z, model="cv", dt=0.1, rates=np.full((5, 2), np.inf), gyro_r=1e-4)


def _cli(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_filter_cli_binary_file_is_one_line_naming_it(tmp_path, capsys):
    p = tmp_path / "log.bin"
    p.write_bytes(bytes(range(128, 256)) * 4)
    rc, out, err = _cli(capsys, "filter", str(p))
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "log.bin" in err and "not a text CSV" in err


def test_filter_cli_time_column_is_not_an_angle(tmp_path, capsys):
    p = tmp_path / "in.csv"
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "yaw"])
        w.writerows([[0.0, 1.0], [0.1, 2.0]])
    rc, out, err = _cli(capsys, "filter", str(p), "--columns", "time,yaw")
    assert rc == 2
    assert "time column" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("model", ["paper", "cv"])
def test_filter_cli_adapt_is_rejected_for_models_without_adaptation(tmp_path, capsys, model):
    # "--model paper --adapt R" used to run the paper preset and ignore --adapt silently
    p = tmp_path / "in.csv"
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "yaw"])
        w.writerows([[0.0, 1.0], [0.1, 2.0], [0.2, 2.5]])
    rc, out, err = _cli(capsys, "filter", str(p), "--model", model, "--adapt", "R")
    assert rc == 2
    assert "--adapt" in err and len(err.strip().splitlines()) == 1
    rc, out, err = _cli(capsys, "filter", str(p), "--model", "adaptive", "--adapt", "R", "--json")
    assert rc == 0, err


def test_filter_cli_reads_a_csv_with_a_byte_order_mark(tmp_path, capsys):
    # Excel's "CSV UTF-8" starts with a BOM; the header then read "\ufefftime"
    p = tmp_path / "excel.csv"
    p.write_bytes(b"\xef\xbb\xbftime,yaw\r\n0,1\r\n0.1,2\r\n0.2,3\r\n")
    rc, out, err = _cli(capsys, "filter", str(p))
    assert rc == 0, err
    assert out.splitlines()[0] == "time,yaw,yaw_std"


def test_filter_cli_ignores_the_empty_column_of_a_trailing_comma(tmp_path, capsys):
    p = tmp_path / "trailing.csv"
    p.write_text("time,yaw,\n0,1,\n0.1,2,\n0.2,3,\n")
    rc, out, err = _cli(capsys, "filter", str(p))
    assert rc == 0, err
    assert out.splitlines()[0] == "time,yaw,yaw_std"
    # an unnamed column that holds data is refused: which angle is it? (issue 28)
    q = tmp_path / "unnamed.csv"
    q.write_text("time,yaw,\n0,1,5\n0.1,2,6\n")
    rc, out, err = _cli(capsys, "filter", str(q))
    assert rc == 2 and out == "" and "empty header name" in err, err


def test_filter_cli_cv_predicts_through_missing_samples(tmp_path, capsys):
    # a 10°/s ramp at 10 Hz with single samples missing (0.2 s gaps, as in the DJI log):
    # the cv model used to advance one median dt per gap, i.e. lose 1° at each gap
    rng = np.random.default_rng(5)
    t_full = np.arange(200) * 0.1
    truth = 10.0 * t_full
    keep = np.ones(200, dtype=bool)
    keep[[50, 90, 91, 150]] = False  # gaps of 2, 3 and 2 intervals
    z_full = truth + rng.normal(0, 0.3, 200)
    p = tmp_path / "gaps.csv"
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "yaw"])
        w.writerows(zip(t_full[keep], z_full[keep]))
    out = tmp_path / "out.csv"
    rc, _, err = _cli(capsys, "filter", str(p), "--model", "cv", "--out", str(out), "--json")
    assert rc == 0, err
    with open(out, newline="") as f:
        est = np.array([float(r[1]) for r in list(csv.reader(f))[1:]])
    z_nan = np.where(keep, z_full, np.nan)
    ref = filter_angles(z_nan, model="cv", dt=0.1, degrees=True)[keep]
    np.testing.assert_allclose(est, ref, rtol=0, atol=1e-7)  # CSV keeps 10 digits
    assert np.abs(est - truth[keep])[60:].max() < 1.0
