"""Fuzz the flight-log inputs (docs/errors.md): byte-level damage (truncate, flip,
splice, zero a run, insert junk) of every shared log format in tests/data, read by
``info --json`` and ``replay --json``. Each run honours the contract of tests/_fuzz.py:
exit 0/1 with pure, parseable JSON on stdout (a parser's own prints become warnings)
or exit 2 with one line naming the file; never a traceback; bounded.

What the loaders SAY about the damage (truncation/corruption warnings) is the loaders'
business (issue 11 item 6, tests/test_logs*.py); this suite checks the CLI contract.

Examples per test: STEADYAIM_FUZZ_EXAMPLES (default small); seeded (derandomize).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from _fuzz import check_contract, fuzz_settings, run_cli
from hypothesis import event, given
from hypothesis import strategies as st

DATA = Path(__file__).parent / "data"


def _dji_head(rows: int = 300) -> bytes:
    with open(DATA / "dji" / "phantom4pro_flight_part1.csv", "rb") as f:
        return b"".join(line for _, line in zip(range(rows + 1), f))


#: One small log per shared format (the suffix is what a user's file would have).
BASES = {
    "ulg": (DATA / "px4" / "sample_log_small.ulg").read_bytes(),
    "bin": (DATA / "ardupilot" / "truncated_80k.bin").read_bytes(),
    "tlog": (DATA / "ardupilot" / "fs-batt.tlog").read_bytes(),
    "csv": _dji_head(),
}


@st.composite
def damaged(draw):
    fmt = draw(st.sampled_from(sorted(BASES)))
    data = bytearray(BASES[fmt])
    n = len(data)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "splice", "zeros", "junk", "head"]))
        n = len(data)
        if n == 0:
            break
        at = int(draw(st.floats(0, 1)) * (n - 1))
        if kind == "truncate":
            del data[at:]
        elif kind == "head":  # the first bytes only: header damage
            del data[draw(st.integers(0, 64)):]
        elif kind == "flip":
            for _ in range(draw(st.integers(1, 16))):
                i = int(draw(st.floats(0, 1)) * (len(data) - 1))
                data[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "splice":  # a chunk copied from elsewhere over this place
            src = int(draw(st.floats(0, 1)) * (n - 1))
            ln = draw(st.integers(1, 4096))
            data[at:at + ln] = data[src:src + ln]
        elif kind == "zeros":
            ln = draw(st.integers(1, 4096))
            data[at:at + ln] = bytes(min(ln, n - at))
        else:
            data[at:at] = draw(st.binary(min_size=1, max_size=64))
    return fmt, bytes(data)


@fuzz_settings(40)
@given(case=damaged())
def test_fuzz_info_on_damaged_logs(case, tmp_path_factory):
    fmt, data = case
    p = tmp_path_factory.mktemp("log") / f"damaged.{fmt}"
    p.write_bytes(data)
    r = run_cli(["info", str(p), "--json"], timeout=60)
    event(f"{fmt} exit {r.rc}")
    check_contract(r, names=[str(p), "damaged"])
    if r.rc == 0:
        d = json.loads(r.out)
        assert isinstance(d["warnings"], list)


@fuzz_settings(15)
@given(case=damaged())
def test_fuzz_replay_on_damaged_logs(case, tmp_path_factory):
    fmt, data = case
    p = tmp_path_factory.mktemp("log") / f"damaged.{fmt}"
    p.write_bytes(data)
    r = run_cli(["replay", str(p), "--target", "47.4,8.5,400", "--position", "47.39,8.5,450",
                 "--filter", "paper", "--json"], timeout=60)
    event(f"{fmt} exit {r.rc}")
    check_contract(r, names=[str(p), "damaged"])
    if r.rc in (0, 1):
        s = json.loads(r.out)
        assert s["valid_rows"] <= s["rows"]


@pytest.mark.parametrize("at, junk", [(74162, "279e9851d5814204"), (300000, "00" * 64)])
def test_parser_prints_never_reach_stdout(tmp_path, at, junk):
    """Eight bytes at 74162 of the small ULog make pyulog print "File corruption detected
    while reading file data!" on stdout (found by a seeded search); with --json stdout
    must stay exactly one JSON object and the corruption be among the warnings."""
    data = bytearray(BASES["ulg"])
    raw = bytes.fromhex(junk)
    data[at:at + len(raw)] = raw
    p = tmp_path / "corrupt.ulg"
    p.write_bytes(bytes(data))
    r = run_cli(["info", str(p), "--json"], timeout=60)
    check_contract(r, names=[str(p)])
    assert r.rc == 0
    d = json.loads(r.out)  # the whole of stdout
    if at == 74162:
        assert any("corrupt" in w.lower() for w in d["warnings"]), d["warnings"]


def test_captured_output_turns_prints_into_warnings():
    """The capture itself, with an oracle: exactly what was printed, line by line."""
    import sys

    from steadyaim.cli._inputs import captured_output

    sink: list[str] = []
    real = io.StringIO()
    old = sys.stdout
    sys.stdout = real
    try:
        with captured_output("lib", sink):
            print("File corruption detected at 123")
            print("bad header", file=sys.stderr)
            print("File corruption detected at 123")
            sys.stdout.write("no newline at the end")
    finally:
        sys.stdout = old
    assert real.getvalue() == ""
    assert sink == ["lib: File corruption detected at 123 (and 1 similar)", "lib: bad header",
                    "lib: no newline at the end"]


def test_captured_output_takes_what_compiled_code_prints(capfd):
    """fds=True: writes to file descriptors 1 and 2 (C printf) become warnings too."""
    import os

    from steadyaim.cli._inputs import captured_output

    sink: list[str] = []
    with captured_output("lib", sink, fds=True):
        for k in range(3):
            os.write(2, f"bad header 0x0000 at {100 + k}\n".encode())
        os.write(1, b"from C on stdout\n")
    assert capfd.readouterr() == ("", "")
    assert sink == ["lib: bad header 0x0000 at 100 (and 2 similar)", "lib: from C on stdout"]


def test_subprocess_damaged_dataflash_keeps_streams_clean(tmp_path):
    """Zeros over 2 kB of a DataFlash log: pymavlink's compiled indexer prints one
    "bad header" line per byte on the file descriptor; none may reach stderr or stdout
    (the loader's own warning, or the captured lines summarised, report the damage)."""
    import subprocess
    import sys

    data = bytearray(BASES["bin"])
    data[2600:4600] = bytes(2000)
    p = tmp_path / "zeros.bin"
    p.write_bytes(bytes(data))
    r = subprocess.run([sys.executable, "-m", "steadyaim", "info", str(p), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert r.stderr == ""
    assert any(("corrupt" in w or "bad header" in w) for w in d["warnings"]), d["warnings"]


@fuzz_settings(12)
@given(case=damaged().filter(lambda c: c[0] in ("ulg", "bin")),
       rate=st.sampled_from([None, "nan", "-1", "0", "1e300", "inf", "200", "x"]),
       method=st.sampled_from(["mekf", "madgwick"]))
def test_fuzz_ahrs_on_damaged_logs(case, rate, method, tmp_path_factory):
    """The IMU path of the same logs (raw gyro + accelerometer), with odd --rate values."""
    fmt, data = case
    p = tmp_path_factory.mktemp("imu") / f"damaged.{fmt}"
    p.write_bytes(data)
    argv = ["ahrs", str(p), "--method", method, "--json"]
    if rate is not None:
        argv += ["--rate", rate]
    r = run_cli(argv, timeout=60)
    event(f"{fmt} exit {r.rc}")
    check_contract(r, names=[str(p), "damaged", "--rate"])
