"""Fuzz the table inputs (docs/errors.md): CSV files for ``filter`` and ``calibrate``,
TOML files for ``--mount-file`` and scenarios. Generated tables hold ragged rows,
duplicate headers, BOMs, quotes, inf/nan/text cells, huge numbers and random bytes;
each run must honour the contract of tests/_fuzz.py, and the library readers must
raise nothing but ValueError naming the file.

Examples per test: STEADYAIM_FUZZ_EXAMPLES (default small); seeded (derandomize).
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import tomli_w
from _fuzz import check_contract, fuzz_settings, run_cli
from hypothesis import given
from hypothesis import strategies as st

from steadyaim._validate import InputError
from steadyaim.estimation.mount import PAIRED_COLUMNS, calibrate_mount
from steadyaim.io.files import read_csv
from steadyaim.io.mountfile import load_mount_file
from steadyaim.io.tables import read_calibration_csv

cell = st.one_of(
    st.floats(-400, 400).map(lambda v: f"{v:.5g}"),
    st.sampled_from(["", "nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e999", "x", " ",
                     '"1"', '"a,b"', "1e-320", "0", "\t3"]),
    st.text(max_size=5),
)


@st.composite
def csv_text(draw, names):
    """A CSV whose header is drawn around ``names`` (dropped, doubled, extra) and whose
    rows are sometimes short or long."""
    header = list(names)
    if draw(st.booleans()):
        header = draw(st.permutations(header))
    if draw(st.integers(0, 5)) == 0 and header:
        header.append(draw(st.sampled_from(header)))  # a duplicate name
    if draw(st.integers(0, 5)) == 0 and header:
        header.pop(draw(st.integers(0, len(header) - 1)))  # a missing column
    if draw(st.integers(0, 5)) == 0:
        header.append("")  # an exporter's trailing comma
    n = draw(st.integers(0, 12))
    lines = [",".join(header)]
    for i in range(n):
        width = len(header) + draw(st.sampled_from([0, 0, 0, 0, -1, 1, -3]))
        cells = [str(i * 0.1) if h == "time" else draw(cell) for h in header]
        cells = (cells + [draw(cell) for _ in range(max(0, width - len(cells)))])[:max(width, 0)]
        lines.append(",".join(cells))
    text = "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n", "\n\n"]))
    if draw(st.integers(0, 6)) == 0:
        text = "\ufeff" + text  # Excel's byte-order mark
    raw = text.encode("utf-8")
    if draw(st.integers(0, 8)) == 0:  # bytes that are not UTF-8 text
        at = draw(st.integers(0, len(raw)))
        raw = raw[:at] + draw(st.binary(min_size=1, max_size=8)) + raw[at:]
    return raw


@fuzz_settings(60)
@given(raw=csv_text(("time", "yaw", "pitch")), model=st.sampled_from(["paper", "cv"]),
       js=st.booleans())
def test_fuzz_filter_csv(raw, model, js, tmp_path_factory):
    p = tmp_path_factory.mktemp("fcsv") / "in.csv"
    p.write_bytes(raw)
    argv = ["filter", str(p), "--model", model] + (["--json"] if js else [])
    r = run_cli(argv, timeout=30)
    check_contract(r, names=[str(p), "in.csv", "--columns", "--time-column", "cv model"])
    if r.rc == 0 and not js:  # CSV on stdout: every cell a finite number or empty
        body = r.out.splitlines()[1:]
        for line in body:
            for c in line.split(","):
                assert c == "" or math.isfinite(float(c)), line


@fuzz_settings(60)
@given(raw=csv_text(PAIRED_COLUMNS), js=st.booleans())
def test_fuzz_calibrate_csv(raw, js, tmp_path_factory):
    p = tmp_path_factory.mktemp("ccsv") / "cal.csv"
    p.write_bytes(raw)
    argv = ["calibrate", str(p), "--kind", "paired"] + (["--json"] if js else [])
    r = run_cli(argv, timeout=30)
    check_contract(r, names=[str(p), "cal.csv", "calibration", "complete rows", "degenerate"])


@fuzz_settings(80)
@given(raw=csv_text(("a", "b", "c")))
def test_read_csv_raises_only_input_errors(raw, tmp_path_factory):
    """The library reader: an InputError naming the file, or a table whose rows all have
    the header's width and whose numeric cells are finite or NaN."""
    p = tmp_path_factory.mktemp("rcsv") / "t.csv"
    p.write_bytes(raw)
    try:
        tab = read_csv(p)
    except InputError as e:
        assert str(p) in str(e)
        return
    assert len(set(h for h in tab.header if h)) == len([h for h in tab.header if h])
    assert all(len(r) == len(tab.header) for r in tab.rows)
    try:
        arr = tab.numeric(range(len(tab.header)))
    except InputError as e:
        assert str(p) in str(e) and "line" in str(e)
        return
    assert not np.any(np.isinf(arr))


def test_identical_calibration_rows_warn_about_the_sigma():
    """60 copies of one row: the 1 sigma from zero scatter is meaningless; say so."""
    row = np.array([0.0, 10.0, 2.0, -1.0, 10.5, 1.6, -0.7])
    table = {c: np.full(60, row[k]) for k, c in enumerate(PAIRED_COLUMNS)}
    table["time"] = np.arange(60.0)
    with pytest.warns(UserWarning, match="same values"):
        res = calibrate_mount(table, kind="paired", degrees=True)
    assert any("same values" in w for w in res.warnings)


def test_calibrate_mount_given_a_path_says_it_wants_a_table(tmp_path):
    with pytest.raises(ValueError, match="mapping.*read_calibration_csv"):
        calibrate_mount(str(tmp_path / "file.csv"), kind="paired")


def test_ragged_duplicate_inf_and_bom(tmp_path):
    """The four malformations of the issue, each with an oracle from the file's text."""
    head = ",".join(PAIRED_COLUMNS)
    good = "0,1,2,3,4,5,6"
    p = tmp_path / "c.csv"
    p.write_text(f"{head}\n{good}\n1,1,2\n")  # line 3 has 3 of 7 cells
    with pytest.warns(UserWarning, match="1 row.*fewer cells.*line 3"):
        t = read_calibration_csv(p, "paired")
    assert np.isnan(t["body_roll"][1]) and t["body_yaw"][1] == 1
    p.write_text(f"{head},body_yaw\n{good},1\n")
    with pytest.raises(ValueError, match="'body_yaw' appears twice"):
        read_calibration_csv(p, "paired")
    p.write_text(f"{head}\n{good}\n1,inf,2,3,4,5,6\n")
    with pytest.raises(ValueError, match="line 3: column body_yaw is infinite"):
        read_calibration_csv(p, "paired")
    p.write_bytes(("\ufeff" + f"{head}\n{good}\n").encode("utf-8"))
    assert read_calibration_csv(p, "paired")["time"].tolist() == [0.0]


# ---------------------------------------------------------------- TOML: mount files

finite = st.floats(-1e6, 1e6)
value = st.one_of(finite, st.integers(-10**20, 10**20), st.booleans(), st.text(max_size=4),
                  st.just(float("nan")), st.just(float("inf")), st.lists(finite, max_size=2))


@st.composite
def mount_doc(draw):
    m = {"sequence": draw(st.sampled_from(["zxy", "ned-zyx", "paper", "xyz", 3])),
         "yaw_deg": draw(finite), "pitch_deg": draw(st.floats(-120, 120)),
         "roll_deg": draw(finite)}
    for k in ("yaw_std_deg", "pitch_std_deg", "roll_std_deg"):
        if draw(st.integers(0, 3)):
            m[k] = draw(st.floats(-1, 1))
    for _ in range(draw(st.integers(0, 2))):  # a misspelt or foreign key, or a bad value
        m[draw(st.sampled_from(["yaw_deg", "pitch_deg", "roll_deg", "yaw_degs", "roll", "x"]))] = \
            draw(value)
    doc = {"mount": m}
    if draw(st.integers(0, 6)) == 0:
        doc["extra"] = {"k": 1}
    return doc


@fuzz_settings(80)
@given(doc=mount_doc(), damage=st.sampled_from([None, None, None, "cut", "bytes"]),
       cut=st.floats(0, 1))
def test_fuzz_mount_file(doc, damage, cut, tmp_path_factory):
    try:
        raw = tomli_w.dumps(doc).encode()
    except (TypeError, ValueError):
        return  # tomli_w refuses NaN in some versions: nothing to write
    if damage == "cut":
        raw = raw[: int(cut * len(raw))]
    elif damage == "bytes":
        raw = raw[: len(raw) // 2] + b"\xa8\x00\xff" + raw[len(raw) // 2:]
    p = tmp_path_factory.mktemp("mnt") / "MOUNT.toml"
    p.write_bytes(raw)
    # the library: a ValueError naming the file, or a spec that obeys the rules
    try:
        spec = load_mount_file(p)
    except ValueError as e:
        assert str(p) in str(e), e
    else:
        m = doc["mount"]
        assert set(m) <= {"sequence", "yaw_deg", "pitch_deg", "roll_deg", "yaw_std_deg",
                          "pitch_std_deg", "roll_std_deg", "meta"}
        assert abs(m["pitch_deg"]) <= 90 and "extra" not in doc
        assert spec.std is None or min(spec.std) >= 0
    r = run_cli(["aim", "--attitude", "0,0,0", "--target", "10,5", "--mount-file", str(p),
                 "--json"], timeout=20)
    check_contract(r, names=[str(p), "--mount-file"])


# ---------------------------------------------------------------- TOML: scenarios


@fuzz_settings(15)
@given(key=st.sampled_from(["simulation.duration_s", "simulation.rate_hz", "simulation.lead_in_s",
                            "uav.attitude_deg", "wind.w20_mps", "simulation.nonsense",
                            "extra.key", "scenario.name", "simulation.substeps"]),
       val=value, damage=st.sampled_from([None, None, "cut"]), cut=st.floats(0, 1))
def test_fuzz_scenario_file(key, val, damage, cut, tmp_path_factory):
    import sys

    from steadyaim.sim.scenario import preset_path

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    doc = tomllib.loads(preset_path("weak").read_text())
    sec, k = key.split(".")
    doc.setdefault(sec, {})
    if isinstance(doc[sec], dict):
        doc[sec][k] = val
    # short flights only (valid but long ones are not what this test is about)
    sim = doc.setdefault("simulation", {})
    for k, cap in (("duration_s", 1.0), ("lead_in_s", 2.0), ("rate_hz", 400.0),
                   ("substeps", 4)):
        v = sim.get(k) if isinstance(sim, dict) else None
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v > cap:
            sim[k] = type(v)(cap)
    try:
        raw = tomli_w.dumps(doc).encode()
    except (TypeError, ValueError):
        return
    if damage == "cut":
        raw = raw[: int(cut * len(raw))]
    p = tmp_path_factory.mktemp("scn") / "scn.toml"
    p.write_bytes(raw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run_cli(["simulate", str(p), "--json", "--duration", "0.2"], timeout=60)
    check_contract(r, names=[str(p), "scn.toml", "--duration"])
    if r.rc == 0:
        assert json.loads(r.out)["samples"] > 0
