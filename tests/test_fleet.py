"""``steadyaim fleet``: every file under the paths is a row, junk included; a real LocalCluster
(127.0.0.1, 2 workers) gives the serial rows; per-log targets; bad input exits 2."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from steadyaim.analysis import fleet as fl
from steadyaim.cli import main

TIMING = ("parse_s", "replay_s")
TARGET = (47.3977, 8.5456, 500.0)


@pytest.fixture
def fleet_dir(tmp_path, data_dir):
    """A fleet folder: real logs of all four formats in nested folders, plus junk."""
    root = tmp_path / "fleet"
    (root / "copter" / "day1").mkdir(parents=True)
    (root / "dji").mkdir()
    for name in ("uob_2023-07-06_10-12-18_first1200k.bin", "truncated_80k.bin"):
        shutil.copy(data_dir / "ardupilot" / name, root / "copter" / "day1" / name)
    shutil.copy(data_dir / "ardupilot" / "fs-batt.tlog", root / "copter" / "fs-batt.tlog")
    shutil.copy(data_dir / "px4" / "sample_log_small.ulg", root / "sample_log_small.ulg")
    shutil.copy(data_dir / "dji" / "phantom4pro_flight_part1.csv", root / "dji" / "p4.csv")
    (root / "notes.txt").write_text("not a log\n")
    (root / "empty.bin").write_bytes(b"")
    # DataFlash magic then garbage: detected as a .bin, fails to load
    (root / "copter" / "broken.bin").write_bytes(b"\xa3\x95\x80" + bytes(range(256)) * 8)
    return root


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_find_logs_is_recursive(fleet_dir):
    files = fl.find_logs([fleet_dir])
    assert len(files) == 8
    assert set(files) == {str(p) for p in fleet_dir.rglob("*") if p.is_file()}
    assert fl.find_logs([fleet_dir / "dji" / "p4.csv", fleet_dir / "dji"]) == [
        str(fleet_dir / "dji" / "p4.csv")] * 2
    with pytest.raises(ValueError, match="no such file or directory"):
        fl.find_logs([fleet_dir / "nope"])


def test_fleet_local_cluster_equals_serial_and_junk_becomes_rows(fleet_dir, tmp_path):
    serial = fl.run_fleet([fleet_dir], tmp_path / "s", target=TARGET, scheduler="none")
    local = fl.run_fleet([fleet_dir], tmp_path / "l", target=TARGET, scheduler="local",
                         workers=2)
    assert serial["logs"] == local["logs"] == 8
    rs = pq.read_table(tmp_path / "s" / "fleet.parquet")
    rl = pq.read_table(tmp_path / "l" / "fleet.parquet")
    assert tuple(rs.column_names) == fl.COLUMNS
    assert _strip(rs.to_pylist()) == _strip(rl.to_pylist())
    rows = {r["file"].rsplit("/", 1)[-1]: r for r in rs.to_pylist()}
    for junk in ("notes.txt", "empty.bin", "broken.bin"):
        assert rows[junk]["error"], junk
        assert rows[junk]["rows"] is None
    assert "empty" in rows["empty.bin"]["error"]
    assert serial["failed"] == 3
    # the good rows against the log itself (loaded here, independently of the fleet code)
    from steadyaim.io.logs import load_log

    for name, fmt in (("uob_2023-07-06_10-12-18_first1200k.bin", "dataflash"),
                      ("sample_log_small.ulg", "ulog"), ("p4.csv", "dji-csv"),
                      ("fs-batt.tlog", "tlog")):
        r = rows[name]
        assert r["error"] is None and r["format"] == fmt
        log = load_log(r["file"])
        assert r["attitude_samples"] == len(log) == r["rows"]
        assert r["duration_s"] == log.duration
        assert r["size_bytes"] == (fleet_dir / r["file"].split(str(fleet_dir) + "/")[1]).stat(
        ).st_size
        assert r["rows_valid"] == int(log.position_valid.sum())
    # the uob flight has 21 satellites and a fix throughout (PROVENANCE.md)
    assert rows["uob_2023-07-06_10-12-18_first1200k.bin"]["gps_sats_median"] == 21
    assert rows["uob_2023-07-06_10-12-18_first1200k.bin"]["gps_usable_fraction"] == 1.0
    # recorded_gimbal_error_deg only where the log has the gimbal's record (the DJI GIMBAL.*):
    # the RMS of the replay result's per-sample error, recomputed here
    from steadyaim.analysis.replay import replay

    res = replay(load_log(rows["p4.csv"]["file"]), TARGET)
    e = np.rad2deg(res.recorded_gimbal_error)
    e = e[np.isfinite(e)]
    assert e.size > 1000
    assert rows["p4.csv"]["recorded_gimbal_error_deg"] == pytest.approx(
        np.sqrt(np.mean(e**2)), rel=1e-12)
    assert rows["sample_log_small.ulg"]["recorded_gimbal_error_deg"] is None


def test_targets_file_and_cli(fleet_dir, tmp_path, capsys):
    csvp = tmp_path / "targets.csv"
    csvp.write_text("file,lat,lon,alt\n"
                    "copter/day1/truncated_80k.bin,47.0,8.0,400\n"
                    "p4.csv,22.5,113.9,0\n")
    out = tmp_path / "o"
    assert main(["fleet", str(fleet_dir), "--targets", str(csvp), "--out", str(out),
                 "--scheduler", "none", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["logs"] == 8
    rows = {r["file"].rsplit("/", 1)[-1]: r for r in pq.read_table(out / "fleet.parquet")
            .to_pylist()}
    assert (rows["truncated_80k.bin"]["target_lat_deg"], rows["truncated_80k.bin"][
        "target_alt_m"]) == (47.0, 400.0)
    assert rows["p4.csv"]["target_lat_deg"] == 22.5 and rows["p4.csv"]["error"] is None
    # a log without a target (no '*' row) is a row with its error, not an abort
    assert "no target for this log" in rows["sample_log_small.ulg"]["error"]


@pytest.mark.parametrize("text, needle", [
    ("name,lat,lon,alt\nx,1,2,3\n", "header file,lat,lon,alt"),
    ("file,lat,lon,alt\nx,1,2\n", "line 2: needs 4 columns"),
    ("file,lat,lon,alt\nx,north,2,3\n", "line 2: lat must be a number"),
    ("file,lat,lon,alt\nx,91,2,3\n", "line 2: lat must be within ±90"),
    ("file,lat,lon,alt\nx,1,2,3\nx,1,2,3\n", "line 3: 'x' is listed twice"),
])
def test_bad_targets_exit_2(fleet_dir, tmp_path, capsys, text, needle):
    csvp = tmp_path / "t.csv"
    csvp.write_text(text)
    assert main(["fleet", str(fleet_dir), "--targets", str(csvp), "--out",
                 str(tmp_path / "o"), "--scheduler", "none"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"steadyaim: error: --targets {csvp}") and needle in err


def test_bad_arguments_exit_2(fleet_dir, tmp_path, capsys):
    o = str(tmp_path / "o")
    assert main(["fleet", str(fleet_dir), "--target", "95,8,0", "--out", o]) == 2
    assert "--target latitude" in capsys.readouterr().err
    assert main(["fleet", str(tmp_path / "missing"), "--target", "45,8,0", "--out", o,
                 "--scheduler", "none"]) == 2
    assert "no such file or directory" in capsys.readouterr().err
    assert main(["fleet", str(fleet_dir), "--target", "45,8,0", "--out", o, "--scheduler",
                 "none", "--workers", "2"]) == 2
    assert "--workers applies to --scheduler local only" in capsys.readouterr().err


def test_non_regular_entries_of_a_folder_are_rows_not_hangs(tmp_path, data_dir):
    """A FIFO and a dangling link inside a fleet folder are listed and become rows with
    their error (the loaders refuse them before reading: a FIFO would block forever)."""
    from _fuzz import watchdog

    root = tmp_path / "fleet"
    root.mkdir()
    shutil.copy(data_dir / "ardupilot" / "fs-batt.tlog", root / "a.tlog")
    os.mkfifo(root / "pipe")
    (root / "gone.bin").symlink_to(tmp_path / "nowhere.bin")
    with watchdog(30):
        res = fl.run_fleet([root], tmp_path / "o", target=TARGET, scheduler="none")
    rows = {os.path.basename(r["file"]): r for r in res["rows"]}
    assert set(rows) == {"a.tlog", "pipe", "gone.bin"}
    assert rows["a.tlog"]["error"] is None and rows["a.tlog"]["format"] == "tlog"
    assert "not a regular file" in rows["pipe"]["error"]
    assert "no such file" in rows["gone.bin"]["error"]


def test_unreadable_log_is_a_row_and_unlistable_folder_an_error(data_dir):
    """Permission denied (mode 000; as root, checked as ``nobody``): a log that cannot be
    opened is a row with that error; a folder that cannot be listed is refused by name
    (os.walk would skip it silently)."""
    from _fuzz import unreadable

    blob = (data_dir / "ardupilot" / "fs-batt.tlog").read_bytes()
    fl.replay_one(fl.FleetTask("missing.tlog", TARGET))  # imports, before the block
    with unreadable("flight.tlog", blob) as p:
        row = fl.replay_one(fl.FleetTask(str(p), TARGET))
    assert row["file"] == str(p) and row["size_bytes"] == len(blob)
    assert "permission denied" in row["error"].lower()
    with unreadable("logs", blob, directory=True) as d:
        with pytest.raises(ValueError, match=f"PATH {d}: the directory cannot be listed"):
            fl.find_logs([d])


def test_empty_folder_warns(tmp_path, capsys):
    (tmp_path / "logs").mkdir()
    assert main(["fleet", str(tmp_path / "logs"), "--target", "45,8,0", "--out",
                 str(tmp_path / "o"), "--scheduler", "none", "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["logs"] == 0
    assert cap.err == f"steadyaim: warning: no files under {tmp_path / 'logs'}\n"
