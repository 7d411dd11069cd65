"""`steadyaim replay --attitude-std`: the per-row 1σ pointing uncertainty at the command line.

The numbers come from :func:`steadyaim.analysis.uncertainty.replay_uncertainty`, which
``tests/test_uncertainty.py`` checks against a Monte-Carlo of perturbed attitudes on the
same DJI log; here: the CLI passes the options through in the right units (degrees,
metres, milliseconds, the MOUNT.toml 1σ), the CSV columns and the JSON summary agree with
the function, the columns obey the geometry of a 2×2 covariance, and bad input is a
one-line error (exit 2).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from steadyaim.cli import main
from steadyaim.io.mountfile import MountSpec, write_mount_file
from steadyaim.report.replay import CSV_COLUMNS, UNCERTAINTY_COLUMNS

LOG = Path(__file__).parent / "data" / "dji" / "phantom4pro_flight_part1.csv"
TARGET = "55.5073,10.7178,21.17"
D = math.pi / 180


def _read(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return rows


def _col(rows, name):
    return np.array([float(r[name]) if r[name] else np.nan for r in rows])


def test_replay_cli_uncertainty_columns_and_summary(tmp_path, capsys):
    from steadyaim.analysis.replay import replay
    from steadyaim.analysis.uncertainty import replay_uncertainty
    from steadyaim.io.logs import load_log

    mf = tmp_path / "MOUNT.toml"
    mount = (0.4 * D, -0.2 * D, 0.1 * D)
    mstd = (0.05 * D, 0.08 * D, 0.03 * D)
    write_mount_file(mf, MountSpec(*mount, std=mstd))
    out = tmp_path / "r.csv"
    rc = main(["replay", str(LOG), "--target", TARGET, "--mount-file", str(mf),
               "--attitude-std", "0.5,0.3,0.3", "--position-std", "2,2,4",
               "--latency-std", "20", "--out", str(out), "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0
    rows = _read(out)
    header = list(rows[0].keys())
    assert header[: len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    assert header[-len(UNCERTAINTY_COLUMNS):] == list(UNCERTAINTY_COLUMNS)

    log = load_log(LOG)
    from steadyaim.geometry.rotations import mount_matrix

    res = replay(log, (55.5073, 10.7178, 21.17), mount=mount_matrix(np.array(mount)))
    u = replay_uncertainty(res, attitude_std=np.array([0.5, 0.3, 0.3]) * D, mount=mount,
                           mount_std=mstd, position_std=(2.0, 2.0, 4.0), latency_std=0.020,
                           sequence=log.euler_sequence)
    sig = _col(rows, "sigma_mrad")
    az, el = _col(rows, "sigma_az_mrad"), _col(rows, "sigma_el_mrad")
    ma, mi = _col(rows, "ellipse_major_mrad"), _col(rows, "ellipse_minor_mrad")
    assert np.isfinite(sig).sum() == int(res.valid.sum()) > 100
    np.testing.assert_allclose(sig, u.sigma * 1e3, rtol=0, atol=1e-6)  # %.6f in the CSV
    np.testing.assert_allclose(az, u.sigma_az * 1e3, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ma, u.major * 1e3, rtol=0, atol=1e-6)
    ok = np.isfinite(sig)
    # geometry of a 2x2 covariance: trace = sum of eigenvalues = sum of diagonal
    np.testing.assert_allclose(sig[ok] ** 2, az[ok] ** 2 + el[ok] ** 2, rtol=1e-5)
    np.testing.assert_allclose(sig[ok] ** 2, ma[ok] ** 2 + mi[ok] ** 2, rtol=1e-5)
    assert np.all(ma[ok] + 1e-6 >= np.maximum(az[ok], el[ok]))
    assert np.all(mi[ok] - 1e-6 <= np.minimum(az[ok], el[ok]))

    pu = s["pointing_uncertainty"]
    assert pu["rows"] == int(ok.sum())
    assert pu["sigma_mrad"]["median"] == pytest.approx(np.median(sig[ok]), abs=1e-5)
    assert pu["sigma_mrad"]["max"] == pytest.approx(np.max(sig[ok]), abs=1e-5)
    assert pu["sigma_mrad"]["rms"] == pytest.approx(math.sqrt(np.mean(sig[ok] ** 2)), abs=1e-5)
    assert pu["mount_std_deg"] == pytest.approx([0.05, 0.08, 0.03])
    assert pu["latency_std_ms"] == 20.0
    assert pu["attitude_std_deg"] == [0.5, 0.3, 0.3]

    # each source adds variance: without the mount std, position and latency it is smaller,
    # and the attitude-only σ is the function's with the attitude term alone
    rc = main(["replay", str(LOG), "--target", TARGET, "--attitude-std", "0.5,0.3,0.3",
               "--json"])
    s0 = json.loads(capsys.readouterr().out)["pointing_uncertainty"]
    u0 = replay_uncertainty(res, attitude_std=np.array([0.5, 0.3, 0.3]) * D,
                            sequence=log.euler_sequence)
    assert s0["sigma_mrad"]["max"] == pytest.approx(float(np.nanmax(u0.sigma)) * 1e3, rel=1e-9)
    assert s0["sigma_mrad"]["max"] < pu["sigma_mrad"]["max"]
    assert s0["mount_std_deg"] is None and s0["position_std_m"] is None


@pytest.mark.parametrize("argv, needle", [
    (["--attitude-std", "0.5,-0.3,0.3"], "--attitude-std must be >= 0"),
    (["--attitude-std", "0.5,0.3"], "--attitude-std"),
    (["--position-std", "1,1,1"], "go with --attitude-std"),
    (["--attitude-std", "0.5,0.3,0.3", "--latency-std", "-1"], "--latency-std"),
    (["--attitude-std", "0.5,0.3,0.3", "--position-std", "1,nan,1"], "--position-std"),
])
def test_replay_cli_uncertainty_bad_options(capsys, argv, needle):
    rc = main(["replay", str(LOG), "--target", TARGET, *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err and len(err.strip().splitlines()) == 1, err


def test_replay_cli_reads_the_mount_file_once(tmp_path, capsys, monkeypatch):
    """Its angles (the command), its 1σ (the uncertainty) and its pitch-encoder zero (a
    warning) all come from one read of ``--mount-file``."""
    import steadyaim.io.mountfile as mountfile

    mf = tmp_path / "MOUNT.toml"
    write_mount_file(mf, MountSpec(0.4 * D, -0.2 * D, 0.1 * D, std=(0.05 * D,) * 3,
                                   meta={"joint_pitch_offset_deg": 0.25}))
    reads = []
    real = mountfile.load_mount_file
    monkeypatch.setattr(mountfile, "load_mount_file", lambda p: reads.append(p) or real(p))
    rc = main(["replay", str(LOG), "--target", TARGET, "--mount-file", str(mf),
               "--attitude-std", "0.5,0.3,0.3", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and reads == [str(mf)]
    assert s["pointing_uncertainty"]["mount_std_deg"] == pytest.approx([0.05] * 3)
    assert any("pitch-encoder zero of +0.2500" in w for w in s["warnings"])


def test_replay_cli_refuses_a_mount_std_in_another_sequence_before_reading_the_log(
        tmp_path, capsys, monkeypatch):
    import steadyaim.cli.info as info

    mf = tmp_path / "MOUNT.toml"
    write_mount_file(mf, MountSpec(0.4 * D, -0.2 * D, 0.1 * D, sequence="paper",
                                   std=(0.05 * D,) * 3))

    def no_log(*a, **k):
        raise AssertionError("the log was read before the options were checked")

    monkeypatch.setattr(info, "load_with_progress", no_log)
    rc = main(["replay", str(LOG), "--target", TARGET, "--mount-file", str(mf),
               "--attitude-std", "0.5,0.3,0.3"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f"--attitude-std with {mf}: its std is in sequence paper" in err
