"""DJI CSV dialects (issue 25 items 1-3): units from every column suffix, the text flight-time
column, Airdata and Litchi exports, dialect detection and the errors for a CSV that is none.

Oracle: the real DJI flight in ``tests/data`` (metric, DJI's own names) rewritten by these tests
into each dialect from its own columns -- heights and speeds converted to feet and mph with the
header relabelled, the time written as text, the columns renamed and rescaled as Airdata and
Litchi write them. Every rewrite must read back as the metric original within float rounding.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from steadyaim.analysis.replay import replay
from steadyaim.cli import main
from steadyaim.io.logs import LogFormatError, detect_format, load_log

DJI = "dji/phantom4pro_flight_part1.csv"
FT = 0.3048  # metres per international foot (by definition)
MPH = 1609.344 / 3600  # m/s per mile per hour (by definition)
TARGET = (55.5073, 10.7178, 21.17)


@pytest.fixture(scope="module")
def original():
    from conftest import DATA

    with open(DATA / DJI, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:], load_log(DATA / DJI)


def _col(head, body, name):
    j = head.index(name)
    return np.array([float(r[j]) if r[j].strip() else np.nan for r in body])


def _write(path, head, body, first=None):
    with open(path, "w", newline="") as f:
        if first:
            f.write(first + "\n")
        csv.writer(f).writerows([head] + body)
    return path


def _same_flight(log, ref, *, gimbal_atol=1e-9):
    assert log.format == "dji-csv" and len(log) == len(ref)
    np.testing.assert_allclose(log.time, ref.time, rtol=0, atol=1e-9)
    np.testing.assert_allclose(log.C_body_from_geo, ref.C_body_from_geo, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(log.position_valid, ref.position_valid)
    v = ref.position_valid
    np.testing.assert_allclose(log.lat_deg[v], ref.lat_deg[v], rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.lon_deg[v], ref.lon_deg[v], rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.alt_m[v], ref.alt_m[v], rtol=0, atol=1e-9)
    assert log.meta["takeoff_alt_m"] == pytest.approx(ref.meta["takeoff_alt_m"], abs=1e-9)
    g, r = log.gimbal, ref.gimbal
    assert g.frame == r.frame == "earth"
    dy = np.angle(np.exp(1j * (g.yaw - r.yaw)))
    np.testing.assert_allclose(dy, 0, atol=gimbal_atol)
    np.testing.assert_allclose(g.pitch, r.pitch, rtol=0, atol=gimbal_atol)
    # the symptom: range to a target (22-69 m) must not change with the unit system
    a, b = replay(log, TARGET), replay(ref, TARGET)
    np.testing.assert_allclose(a.range_m, b.range_m, rtol=0, atol=1e-6)


# ---------------------------------------------------------------------------
# item 1: units from the suffix


def test_feet_and_mph_export_reads_as_the_metric_original(original, tmp_path):
    head, body, ref = original
    head2, body2 = list(head), [list(r) for r in body]
    for j, h in enumerate(head):
        if h.endswith(" [m]"):
            head2[j] = h[:-4] + " [ft]"
            scale = FT
        elif h.endswith(" [m/s]"):
            head2[j] = h[:-6] + " [MPH]"  # PhantomHelp's spelling
            scale = MPH
        else:
            continue
        for r in body2:
            if r[j] != "":
                r[j] = repr(float(r[j]) / scale)
    assert "OSD.height [ft]" in head2 and "DETAILS.takeOffAltitude [ft]" in head2
    log = load_log(_write(tmp_path / "imperial.csv", head2, body2))
    _same_flight(log, ref)
    assert log.meta["units"] == "imperial" and ref.meta["units"] == "metric"
    assert log.meta["column_units"]["OSD.height [ft]"] == "ft"


def test_unknown_unit_on_a_used_column_is_an_error_naming_it(original, tmp_path):
    head, body, _ = original
    h2 = [("OSD.height [yd]" if h == "OSD.height [m]" else h) for h in head]
    p = _write(tmp_path / "yards.csv", h2, body[:50])
    with pytest.raises(LogFormatError, match=r"OSD\.height \[yd\].*'yd'"):
        load_log(p)
    # the same unknown unit on a column the reader does not use is no error
    h3 = [("CUSTOM.distance [furlong]" if h == "CUSTOM.distance [m]" else h) for h in head]
    assert len(load_log(_write(tmp_path / "furlong.csv", h3, body[:50]))) == 50


def test_a_length_without_a_unit_is_an_error_never_metres(original, tmp_path):
    head, body, _ = original
    h2 = [("OSD.height" if h == "OSD.height [m]" else h) for h in head]
    with pytest.raises(LogFormatError, match=r"'OSD\.height' has no unit"):
        load_log(_write(tmp_path / "bare.csv", h2, body[:50]))


# ---------------------------------------------------------------------------
# item 2: the text flight time


def _text_time(s: float) -> str:
    return f"{int(s // 60)}m {s - 60 * (s // 60):.1f}s"


@pytest.mark.parametrize("name", ["OSD.flyTime", "OSD.flyTime [formatted]"])
@pytest.mark.parametrize("keep_numeric", [True, False])
def test_text_flytime_before_the_numeric_one(original, tmp_path, keep_numeric, name):
    # PhantomHelp / CsvView: "OSD.flyTime" ("1m 2.3s") right before "OSD.flyTime [s]"; the
    # reader took the text one and failed with an IndexError
    head, body, ref = original
    j = head.index("OSD.flyTime [s]")
    t = _col(head, body, "OSD.flyTime [s]")
    h2 = head[:j] + [name] + head[j:]
    b2 = [r[:j] + [_text_time(float(r[j]))] + r[j:] for r in body]
    if not keep_numeric:
        h2 = h2[: j + 1] + h2[j + 2:]
        b2 = [r[: j + 1] + r[j + 2:] for r in b2]
    log = load_log(_write(tmp_path / "phantomhelp.csv", h2, b2))
    assert log.meta["time_column"] == ("OSD.flyTime [s]" if keep_numeric else name)
    np.testing.assert_allclose(log.time, t, rtol=0, atol=1e-9)
    _same_flight(log, ref)


# ---------------------------------------------------------------------------
# item 3: Airdata and Litchi


def _airdata(original, unit: str):
    head, body, ref = original
    c = {n: _col(head, body, n) for n in (
        "OSD.flyTime [s]", "OSD.latitude", "OSD.longitude", "OSD.height [m]",
        "DETAILS.takeOffAltitude [m]", "OSD.yaw", "OSD.pitch", "OSD.roll", "GIMBAL.yaw",
        "GIMBAL.pitch", "GIMBAL.roll", "OSD.gpsNum", "OSD.xSpeed [m/s]")}
    k, su = (FT, "feet") if unit == "imperial" else (1.0, "meters")
    sp, ss = (MPH, "mph") if unit == "imperial" else (1.0, "m/s")
    msl = c["DETAILS.takeOffAltitude [m]"] + c["OSD.height [m]"]
    cols = {  # Airdata's names, with the leading spaces its export writes before some
        "time(millisecond)": np.round(c["OSD.flyTime [s]"] * 1000),
        "datetime(utc)": ["2018-07-04 07:19:31"] * len(body),
        "latitude": c["OSD.latitude"], "longitude": c["OSD.longitude"],
        f"height_above_takeoff({su})": c["OSD.height [m]"] / k,
        f"altitude_above_seaLevel({su})": msl / k,
        f"speed({ss})": c["OSD.xSpeed [m/s]"] / sp, "satellites": c["OSD.gpsNum"],
        f" xSpeed({ss})": c["OSD.xSpeed [m/s]"] / sp,
        " compass_heading(degrees)": np.mod(c["OSD.yaw"], 360),
        " pitch(degrees)": c["OSD.pitch"], " roll(degrees)": c["OSD.roll"],
        "gimbal_heading(degrees)": np.mod(c["GIMBAL.yaw"], 360),
        "gimbal_pitch(degrees)": c["GIMBAL.pitch"], "gimbal_roll(degrees)": c["GIMBAL.roll"],
        "battery_temperature(f)": np.full(len(body), 77.0),
    }
    h = list(cols)
    b = [[v if isinstance(v, str) else repr(float(v)) for v in row] for row in zip(*cols.values())]
    return h, b, ref


@pytest.mark.parametrize("unit", ["imperial", "metric"])
def test_airdata_export_reads_as_the_original(original, tmp_path, unit):
    h, b, ref = _airdata(original, unit)
    p = _write(tmp_path / f"airdata_{unit}.csv", h, b)
    assert detect_format(p) == "dji-csv"
    log = load_log(p)
    assert log.meta["dialect"] == "airdata" and log.meta["units"] == unit
    _same_flight(log, ref)
    assert "altitude_above_seaLevel" in log.meta["altitude_datum"]


def test_airdata_without_a_needed_column_names_it_and_the_dialect(original, tmp_path):
    h, b, _ = _airdata(original, "imperial")
    j = h.index(" compass_heading(degrees)")
    p = _write(tmp_path / "no_heading.csv", h[:j] + h[j + 1:], [r[:j] + r[j + 1:] for r in b])
    with pytest.raises(LogFormatError, match=r"airdata.*compass_heading") as e:
        detect_format(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    r = main(["info", str(p)])
    assert r == 2


def test_a_csv_of_no_dialect_says_what_the_nearest_lacks(tmp_path):
    p = tmp_path / "other.csv"
    p.write_text("latitude,longitude,altitude(m),speed(mps)\n55.5,10.7,3,0\n")
    with pytest.raises(LogFormatError, match=r"unsupported log format.*litchi.*time, yaw"):
        detect_format(p)


def _litchi(original, *, raw_scale=10.0):
    head, body, ref = original
    c = {n: _col(head, body, n) for n in (
        "OSD.flyTime [s]", "OSD.latitude", "OSD.longitude", "OSD.height [m]", "OSD.yaw",
        "OSD.pitch", "OSD.roll", "GIMBAL.yaw", "GIMBAL.pitch", "GIMBAL.roll", "OSD.gpsNum",
        "HOME.latitude", "HOME.longitude")}
    n = len(body)
    yaw = np.angle(np.exp(1j * np.deg2rad(c["OSD.yaw"])), deg=True)
    cols = {  # Litchi's flight-log names (a subset, in its order)
        "latitude": c["OSD.latitude"], "longitude": c["OSD.longitude"],
        "altitude(m)": c["OSD.height [m]"], "ultrasonicHeight(m)": np.zeros(n),
        "speed(mps)": np.zeros(n), "time(millisecond)": np.round(c["OSD.flyTime [s]"] * 1000),
        "datetime(utc)": ["2018-07-04 07:19:31.700"] * n, "satellites": c["OSD.gpsNum"],
        "pressure(Pa)": np.full(n, 101325.0), "temperature(F)": np.full(n, 77.0),
        "home_latitude": c["HOME.latitude"], "home_longitude": c["HOME.longitude"],
        "pitch(deg)": c["OSD.pitch"], "roll(deg)": c["OSD.roll"], "yaw(deg)": yaw,
        "pitchRaw": np.round(c["OSD.pitch"] * raw_scale),
        "gimbalPitchRaw": np.round(c["GIMBAL.pitch"] * 10),
        "gimbalRollRaw": np.round(c["GIMBAL.roll"] * 10),
        "gimbalYawRaw": np.round(c["GIMBAL.yaw"] * 10),
    }
    h = list(cols)
    b = [[v if isinstance(v, str) else repr(float(v)) for v in row] for row in zip(*cols.values())]
    return h, b, ref


def test_litchi_log_reads_as_the_original(original, tmp_path):
    h, b, ref = _litchi(original)
    log = load_log(_write(tmp_path / "litchi.csv", h, b))
    assert log.meta["dialect"] == "litchi" and log.meta["units"] == "metric"
    # Litchi logs no takeoff altitude: heights above takeoff, said so
    assert log.meta["takeoff_alt_m"] == 0.0 and any("not MSL" in w for w in log.warnings)
    ref_alt = ref.alt_m - ref.meta["takeoff_alt_m"]
    np.testing.assert_allclose(log.alt_m, ref_alt, rtol=0, atol=1e-9)
    np.testing.assert_allclose(log.C_body_from_geo, ref.C_body_from_geo, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.time, ref.time, rtol=0, atol=1e-9)
    # the raw gimbal integers are tenths of a degree: within half of one of the original
    g = log.gimbal
    np.testing.assert_allclose(np.angle(np.exp(1j * (g.yaw - ref.gimbal.yaw))), 0,
                               atol=np.deg2rad(0.05) + 1e-12)
    np.testing.assert_allclose(g.pitch, ref.gimbal.pitch, rtol=0, atol=np.deg2rad(0.05) + 1e-12)
    assert log.meta["home_lat_deg"] == ref.meta["home_lat_deg"]


def test_litchi_raw_scale_not_confirmed_drops_the_gimbal_with_a_warning(original, tmp_path):
    h, b, _ = _litchi(original, raw_scale=1.0)
    log = load_log(_write(tmp_path / "litchi_odd.csv", h, b))
    assert log.gimbal is None and any("gimbal*Raw" in w for w in log.warnings)


def test_sep_line_and_padded_names_are_read(original, tmp_path):
    head, body, ref = original
    p = _write(tmp_path / "sep.csv", [" " + h for h in head], body, first="sep=,")
    assert detect_format(p) == "dji-csv"
    _same_flight(load_log(p), ref)


# ---------------------------------------------------------------------------
# the dialect where the user sees it


def test_dialect_in_info_and_replay_json(original, tmp_path, capsys):
    h, b, _ = _airdata(original, "imperial")
    p = str(_write(tmp_path / "airdata.csv", h, b))
    assert main(["info", p, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["format"] == "dji-csv" and d["dialect"] == "airdata"
    assert d["meta"]["units"] == "imperial"
    assert main(["info", p]) == 0
    assert "dji-csv (airdata, imperial units)" in capsys.readouterr().out.splitlines()[0]
    assert main(["replay", p, "--target", ",".join(map(str, TARGET)), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["format"] == "dji-csv" and s["dialect"] == "airdata"
    assert 20 < s["range_m"]["min"] < s["range_m"]["max"] < 75  # metres, not feet


# ---------------------------------------------------------------------------
# a real Airdata export (tests/data/dji/PROVENANCE.md)

AIRDATA = "dji/airdata_mini2_excerpt.csv"


def test_real_airdata_export_altitude_is_its_own_msl_column(data_dir):
    with open(data_dir / AIRDATA, newline="") as f:
        rows = list(csv.reader(f))
    head, body = [h.strip() for h in rows[0]], rows[1:]
    log = load_log(data_dir / AIRDATA)
    assert log.meta["dialect"] == "airdata" and log.meta["units"] == "imperial"
    assert len(log) == len(body) and log.position_valid.all()
    # the reader builds MSL from height_above_takeoff + one takeoff offset; the export's
    # altitude_above_seaLevel(feet) is the oracle, in metres
    msl = _col(head, body, "altitude_above_seaLevel(feet)") * FT
    np.testing.assert_allclose(log.alt_m, msl, rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.time, _col(head, body, "time(millisecond)") / 1000, atol=1e-9)
    yaw = np.deg2rad(_col(head, body, "compass_heading(degrees)"))
    np.testing.assert_allclose(np.angle(np.exp(1j * (log.yaw - yaw))), 0, atol=1e-9)
    np.testing.assert_allclose(log.pitch, np.deg2rad(_col(head, body, "pitch(degrees)")),
                               atol=1e-9)


def test_real_airdata_export_relabelled_metric_reads_the_same(data_dir, tmp_path):
    with open(data_dir / AIRDATA, newline="") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], [list(r) for r in rows[1:]]
    h2 = list(head)
    for j, h in enumerate(head):
        for old, new, k in (("(feet)", "(meters)", FT), ("(mph)", "(m/s)", MPH)):
            if h.endswith(old):
                h2[j] = h[: -len(old)] + new
                for r in body:
                    r[j] = repr(float(r[j]) * k)
    ref = load_log(data_dir / AIRDATA)
    log = load_log(_write(tmp_path / "metric.csv", h2, body))
    assert log.meta["units"] == "metric"
    np.testing.assert_allclose(log.alt_m, ref.alt_m, rtol=0, atol=1e-9)
    np.testing.assert_allclose(log.C_body_from_geo, ref.C_body_from_geo, rtol=0, atol=0)
