"""Fuzz the structure of inputs (issue 28, classes 6-8; docs/errors.md "Limits").

6. Hostile structure: TOML nested thousands deep (arrays, inline tables, dotted keys, table
   headers) as a mount file, a scenario and a sweep spec; a CSV thousands of columns wide
   for ``filter``, ``calibrate`` and ``ahrs``. Each is exit 2 with one line naming the file
   (a RecursionError, a minute-long run once), within a few seconds of CPU.
7. Huge sparse files: a real ULog, tlog or DataFlash log zero-padded (``truncate``: no disk
   used) to up to 1 GiB, and files that are only zeros. ``info`` and ``replay`` read the
   same log as without the padding and say so; ``ahrs`` likewise, or refuses a file of
   zeros; all within seconds (each once ran for minutes).
8. Damage mistaken for a story: random byte flips in the real 9.76 s DataFlash log: never a
   boot session (no new log header in it) and never a duration beyond the log's own.

Contract as in tests/_fuzz.py; examples per test STEADYAIM_FUZZ_EXAMPLES; seeded.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _fuzz import check_contract, fuzz_settings, run_cli
from hypothesis import event, given
from hypothesis import strategies as st

from steadyaim.io.logs import load_log

DATA = Path(__file__).parent / "data"

# ---------------------------------------------------------------- 6. hostile structure

_KEYS = {  # a valid base per kind of TOML file, and the CLI call that reads it
    "mount": ("[mount]\nyaw_deg = 1.0\npitch_deg = 2.0\nroll_deg = 0.0\n",
              lambda p, d: ["aim", "--attitude", "0,0,0", "--target", "10,5",
                            "--mount-file", p, "--json"]),
    "scenario": ((Path(__file__).parents[1] / "src/steadyaim/scenarios/weak.toml").read_text()
                 if (Path(__file__).parents[1] / "src/steadyaim/scenarios/weak.toml").exists()
                 else "", lambda p, d: ["simulate", p, "--duration", "0.1", "--json"]),
    "sweep": ('base = "weak"\nseeds = 2\n[axes]\n"sensors.gyro_noise" = [0.1, 0.2]\n',
              lambda p, d: ["sweep", p, "--out", d / "out", "--no-figures", "--json"]),
}


def _nested(kind: str, n: int) -> str:
    if kind == "arrays":
        return "deep = " + "[" * n + "]" * n + "\n"
    if kind == "tables":
        return "deep = " + "{a = " * n + "1" + "}" * n + "\n"
    if kind == "mixed":
        return "deep = " + "[{a = " * (n // 2) + "1" + "}]" * (n // 2) + "\n"
    if kind == "dotted":
        return ".".join(["a"] * n) + " = 1\n"
    return "[" + ".".join(["a"] * n) + "]\nb = 1\n"  # a table header


@fuzz_settings(12)
@given(file=st.sampled_from(sorted(_KEYS)),
       kind=st.sampled_from(["arrays", "tables", "mixed", "dotted", "header"]),
       depth=st.integers(65, 5000), where=st.sampled_from(["end", "start"]))
def test_fuzz_deeply_nested_toml_is_one_clean_error(tmp_path_factory, file, kind, depth,
                                                   where):
    d = tmp_path_factory.mktemp("toml")
    base, argv = _KEYS[file]
    deep = _nested(kind, depth)
    p = d / f"{file}.toml"
    # before any table (a top-level key) or after the base's last one
    p.write_text(deep + base if where == "start" else base + deep)
    r = run_cli(argv(p, d), timeout=10)
    event(f"{file} {kind} exit {r.rc}")
    check_contract(r, names=[str(p), p.name])
    assert r.rc == 2, r.err
    assert "64 levels" in r.err, r.err  # the limit, stated


_CSV = {
    "filter": (["time"], lambda p: ["filter", p, "--json"]),
    "calibrate": (["joint_yaw_deg", "joint_pitch_deg", "los_azimuth_deg", "los_pitch_deg"],
                  lambda p: ["calibrate", p, "--kind", "paired", "--json"]),
    "ahrs": (["time", "gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z"],
             lambda p: ["ahrs", p, "--json"]),
}


@fuzz_settings(10)
@given(cmd=st.sampled_from(sorted(_CSV)), width=st.integers(513, 6000),
       rows=st.integers(2, 8), wide_row=st.booleans())
def test_fuzz_very_wide_csv_is_refused_at_once(tmp_path_factory, cmd, width, rows, wide_row):
    need, argv = _CSV[cmd]
    p = tmp_path_factory.mktemp("csv") / "wide.csv"
    rng = np.random.default_rng(width)
    if wide_row:  # a sane header, one row of thousands of cells (empty but for one)
        head = need + [f"c{i}" for i in range(3)]
        body = [",".join(f"{v:.3f}" for v in rng.normal(size=len(head))) for _ in range(rows)]
        body.insert(1, ",".join(["1"] * len(head) + [""] * width + ["9"]))
    else:
        head = need + [f"c{i}" for i in range(width - len(need))]
        body = [",".join(f"{v:.3f}" for v in [0.01 * k, *rng.normal(size=len(head) - 1)])
                for k in range(rows)]
    p.write_text(",".join(head) + "\n" + "\n".join(body) + "\n")
    r = run_cli(argv(p), timeout=10)
    event(f"{cmd} exit {r.rc}")
    check_contract(r, names=[str(p), p.name])
    assert r.rc == 2 and "512" in r.err, r.err


# ---------------------------------------------------------------- 7. huge sparse files

_LOGS = {
    "ulg": DATA / "px4" / "sample_log_small.ulg",
    "tlog": DATA / "ardupilot" / "fs-batt.tlog",
    "bin": DATA / "ardupilot" / "center_0003_first200k.bin",
}
_PLAIN = {k: load_log(p) for k, p in _LOGS.items()}


@pytest.fixture(scope="module")
def compiled_readers():
    """The compiled readers the padded (large) copies take, compiled outside the tests' CPU
    bound: with a cold numba cache (a fresh clone) the tlog kernel alone takes ~9 s of CPU."""
    from steadyaim.io.logs.dataflash import load_dataflash
    from steadyaim.io.logs.tlog import load_tlog

    load_tlog(_LOGS["tlog"], reader="fast")
    load_dataflash(_LOGS["bin"], reader="fast")


@fuzz_settings(10)
@given(fmt=st.sampled_from(sorted(_LOGS)), size=st.sampled_from([1 << 20, 1 << 26, 1 << 30]),
       tail=st.sampled_from([b"", b"\xa3\x95junk", b"ULog"]))
def test_fuzz_zero_padded_logs_are_read_up_to_the_padding(compiled_readers, tmp_path_factory, fmt,
                                                           size, tail):
    p = tmp_path_factory.mktemp("pad") / f"padded.{fmt}"
    raw = _LOGS[fmt].read_bytes()
    with open(p, "wb") as f:
        f.write(raw)
        f.truncate(size - len(tail))  # sparse: no disk
        f.seek(0, 2)
        f.write(tail)
    r = run_cli(["info", p, "--json"], timeout=10)
    check_contract(r, names=[str(p), p.name])
    assert r.rc == 0, r.err
    d = json.loads(r.out)
    assert any(w.startswith("padding:") and str(len(raw)) in w for w in d["warnings"]), d
    # the log is the one without the padding: same samples, same span
    log = load_log(p)
    np.testing.assert_array_equal(log.time, _PLAIN[fmt].time)
    r = run_cli(["replay", p, "--target", "47.0,8.0,400", "--position", "47.0005,8.0,450",
                 "--json"], timeout=60)
    check_contract(r, names=[str(p), p.name])
    assert json.loads(r.out)["rows"] == len(_PLAIN[fmt])
    if fmt in ("ulg",):  # ahrs reads the IMU of a ULog (center_0003 has no IMU records)
        r = run_cli(["ahrs", p, "--json"], timeout=60)
        check_contract(r, names=[str(p), p.name])
        assert r.rc == 0 and any("padding" in w for w in json.loads(r.out)["warnings"]), r.err


@fuzz_settings(6)
@given(suffix=st.sampled_from([".bin", ".ulg", ".tlog", ".csv"]),
       size=st.integers(0, 1 << 20).map(lambda k: (1 << 30) - k))
def test_fuzz_files_of_zeros_are_refused_fast(tmp_path_factory, suffix, size):
    p = tmp_path_factory.mktemp("zeros") / f"zeros{suffix}"
    with open(p, "wb") as f:
        f.truncate(size)
    for cmd in ("info", "ahrs", "replay"):
        argv = [cmd, p, "--json"] + (["--target", "47,8,400"] if cmd == "replay" else [])
        r = run_cli(argv, timeout=3)  # CPU s: `info` refused it in 1 s, ahrs took minutes
        check_contract(r, names=[str(p), p.name])
        assert r.rc == 2, r.err


# ---------------------------------------------------------------- 8. damage is no story

_DF = (DATA / "ardupilot" / "center_0003_first200k.bin").read_bytes()
_DF_SPAN = float(_PLAIN["bin"].time[-1] - _PLAIN["bin"].time[0])  # 9.76 s


@fuzz_settings(40)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(10, 80))
def test_fuzz_flipped_bytes_never_make_boot_sessions(tmp_path_factory, seed, n):
    # n bytes anywhere in the file set to random values (a seeded numpy draw: hypothesis'
    # own integers crowd near 0, the header, which is refused as a whole)
    rng = np.random.default_rng(seed)
    data = bytearray(_DF)
    for i, v in zip(rng.integers(0, len(data), n).tolist(), rng.integers(0, 256, n).tolist()):
        data[i] = v
    p = tmp_path_factory.mktemp("flip") / "flipped.bin"
    p.write_bytes(bytes(data))
    try:
        log = load_log(p)
    except ValueError:  # a damaged header: a clean refusal (the CLI contract: test_fuzz_logs)
        event("refused")
        return
    event(f"{len(log.warnings)} warnings")
    # one log header in the file: one boot session, whatever the time fields say
    assert len(log.sessions) == 1, log.warnings
    # and no time beyond the log's own span
    assert log.time[-1] - log.time[0] <= _DF_SPAN + 1.0, log.warnings


def test_two_logs_in_one_file_are_still_two_sessions(tmp_path):
    # the positive case of the rule (tests/test_logs_sessions.py has the details)
    p = tmp_path / "two.bin"
    p.write_bytes((DATA / "ardupilot" / "pilot_0004.bin").read_bytes() + _DF)
    assert len(load_log(p).sessions) == 2


@pytest.mark.parametrize("rel", ["ardupilot/pilot_0004.bin", "px4/sample_log_small.ulg",
                                 "ardupilot/fs-batt.tlog"])
def test_no_padding_found_in_the_real_logs(data_dir, rel):
    from steadyaim.io.logs._assemble import padding_offset

    assert padding_offset(data_dir / rel) is None
