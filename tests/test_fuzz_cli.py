"""Fuzz the CLI's arguments (docs/errors.md): whatever the numbers, angles, positions,
paths and options, each run is exit 0/1 with valid output or exit 2 with one line
naming the input; never a traceback or an internal error; bounded; --json parses.

Examples per test: STEADYAIM_FUZZ_EXAMPLES (default small); seeded (derandomize).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _fuzz import check_contract, fuzz_settings, run_cli, unreadable
from hypothesis import given
from hypothesis import strategies as st

import steadyaim as sa

DATA = Path(__file__).parent / "data"
DJI = DATA / "dji" / "phantom4pro_flight_part1.csv"

# ---------------------------------------------------------------- strategies of arguments

#: Numbers as a user types them, the awkward ones on purpose.
special = st.sampled_from([
    "0", "-0", "1", "-1", "90", "-90", "90.0000001", "95", "180", "-180", "360", "720",
    "1e20", "-1e20", "1e300", "1e308", "-1e308", "1e-320", "1e999", "nan", "NaN", "inf",
    "-inf", "Infinity", "", " ", "x", "1,2", "0x10", "1_000", "١", "--1", "1e", "+5", ".5",
])
number_text = st.one_of(
    special,
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-400, 400).map(lambda v: f"{v:.6g}"),
    st.integers(-10**30, 10**30).map(str),
)


def joined(n_lo=1, n_hi=4):
    return st.lists(number_text, min_size=n_lo, max_size=n_hi).map(",".join)


#: A plausible or implausible geodetic point.
geodetic = st.one_of(
    joined(1, 4),
    st.tuples(st.floats(-100, 100), st.floats(-200, 400), st.floats(-1e4, 1e5)).map(
        lambda p: f"{p[0]:.6f},{p[1]:.6f},{p[2]:.1f}"),
)


# ---------------------------------------------------------------- aim (cheap: many examples)


@fuzz_settings(120)
@given(
    attitude=st.one_of(joined(1, 4), st.tuples(st.floats(-1e25, 1e25), st.floats(-100, 100),
                                                 st.floats(-1e25, 1e25)).map(
        lambda t: ",".join(repr(x) for x in t))),
    target=st.one_of(joined(1, 3), st.tuples(st.floats(-1e25, 1e25), st.floats(-100, 100)).map(
        lambda t: ",".join(repr(x) for x in t))),
    mount=st.none() | joined(2, 4),
    seq=st.sampled_from(["zxy", "ned-zyx", "paper"]),
    js=st.booleans(),
)
def test_fuzz_aim_angles(attitude, target, mount, seq, js):
    argv = ["aim", "--attitude", attitude, "--target", target, "--sequence", seq]
    if mount is not None:
        argv += ["--mount", mount]
    if js:
        argv.append("--json")
    r = run_cli(argv, timeout=20)
    check_contract(r)
    if r.rc == 0 and js:
        d = json.loads(r.out)
        assert -180 < d["azimuth_deg"] <= 180 and -90 <= d["pitch_deg"] <= 90


@fuzz_settings(50)
@given(position=geodetic, target=geodetic, arm=st.none() | joined(2, 4))
def test_fuzz_aim_geodetic(position, target, arm):
    argv = ["aim", "--attitude", "10,2,-3", "--target-geodetic", target, "--position", position,
            "--json"]
    if arm is not None:
        argv += ["--lever-arm", arm]
    r = run_cli(argv, timeout=20)
    check_contract(r)
    if r.rc == 0:  # accepted: both points were in range
        lat, lon, _ = (float(x) for x in target.split(","))
        assert abs(lat) <= 90 and -180 <= lon < 360


@fuzz_settings(40)
@given(
    yaw=st.floats(-1e300, 1e300), roll=st.floats(-1e300, 1e300),
    taz=st.floats(-1e300, 1e300), tel=st.floats(-90, 90), pitch=st.floats(-90, 90),
)
def test_huge_angles_are_reduced_exactly(yaw, roll, taz, tel, pitch):
    """Oracle: Python's exact integer arithmetic. A float >= 2**53 is an integer, so its
    angle modulo 360 is ``int(x) % 360``; the CLI's answer equals aim() at the reduced
    angles, which are ordinary numbers."""

    def exact(x):
        if abs(x) < 2**53:
            return math.fmod(x, 360.0)
        return float(int(x) % 360)

    r = run_cli(["aim", "--attitude", f"{yaw!r},{pitch!r},{roll!r}", "--target",
                 f"{taz!r},{tel!r}", "--json"])
    check_contract(r)
    assert r.rc == 0
    got = json.loads(r.out)
    ref = sa.aim(exact(yaw), pitch, exact(roll), exact(taz), tel, degrees=True)
    d_az = math.remainder(got["azimuth_deg"] - float(ref[0]), 360.0)
    if not ref.singular:
        assert abs(d_az) < 1e-9
    assert got["pitch_deg"] == pytest.approx(float(ref[1]), abs=1e-9)


# ---------------------------------------------------------------- numeric options of the rest


@fuzz_settings(25)
@given(duration=number_text, seed=number_text, js=st.booleans())
def test_fuzz_simulate_options(duration, seed, js, tmp_path_factory):
    # only short windows run (the rest must be refused): bounded work per example
    try:
        d = float(duration)
        if math.isfinite(d) and d > 0.3:
            duration = "0.3"
    except ValueError:
        pass
    argv = ["simulate", "weak", "--duration", duration, "--seed", seed]
    if js:
        argv.append("--json")
    check_contract(run_cli(argv, timeout=60))


@fuzz_settings(12)
@given(duration=number_text, rate=st.sampled_from(["1000", "nan", "-1", "0", "1e9", "inf", "x"]))
def test_fuzz_stabilize_options(duration, rate):
    try:
        d = float(duration)
        if math.isfinite(d) and d > 0.1:
            duration = "0.1"
    except ValueError:
        pass
    r = run_cli(["stabilize", "--wind", "weak", "--duration", duration, "--control-rate", rate,
                 "--json"], timeout=90)
    check_contract(r)


def _runs_in_range(text: str) -> bool:
    try:
        return 2 <= int(text) <= 20_000
    except ValueError:
        return False


@fuzz_settings(25)
@given(runs=st.one_of(special.filter(lambda t: not _runs_in_range(t)),
                      st.integers(-10**12, 1).map(str), st.integers(20_001, 10**15).map(str)),
       out=st.sampled_from(["", " ", "OUT"]))
def test_fuzz_reproduce_bounds(runs, out, tmp_path_factory):
    """Every --runs drawn here is out of range (never a real run): refused at once."""
    d = tmp_path_factory.mktemp("rep")
    outp = str(d / out) if out == "OUT" else out
    r = run_cli(["reproduce", "--runs", runs, "--out", outp, "--json"], timeout=20)
    check_contract(r)
    assert r.rc == 2


@fuzz_settings(20)
@given(target=st.one_of(geodetic, st.just("gimbal")), position=st.none() | geodetic,
       ground=st.none() | number_text, filt=st.sampled_from(["none", "paper"]))
def test_fuzz_replay_arguments(target, position, ground, filt, tmp_path_factory):
    d = tmp_path_factory.mktemp("rp")
    log = d / "dji.csv"
    if not log.exists():  # the first 200 rows: the same columns, a fast parse
        with open(DJI, encoding="utf-8") as f:
            log.write_text("".join(line for _, line in zip(range(201), f)))
    argv = ["replay", str(log), "--target", target, "--filter", filt, "--json"]
    if position is not None:
        argv += ["--position", position]
    if ground is not None:
        argv += ["--ground-alt", ground]
    check_contract(run_cli(argv, timeout=60))


@fuzz_settings(30)
@given(q=st.none() | number_text, r=st.none() | number_text, gate=st.none() | number_text,
       model=st.sampled_from(["paper", "cv", "adaptive"]), window=st.none() | number_text)
def test_fuzz_filter_options(q, r, gate, model, window, tmp_path_factory):
    d = tmp_path_factory.mktemp("flt")
    p = d / "in.csv"
    t = np.arange(40) * 0.1
    rows = "\n".join(f"{a:.3f},{np.sin(a):.5f},{np.cos(a):.5f}" for a in t)
    p.write_text("time,yaw,pitch\n" + rows + "\n")
    argv = ["filter", str(p), "--model", model, "--json"]
    for opt, v in (("--q", q), ("--r", r), ("--gate", gate), ("--window", window)):
        if v is not None:
            argv += [opt, v]
    check_contract(run_cli(argv, timeout=30))


# ---------------------------------------------------------------- paths that are not files


@pytest.mark.parametrize("bad", ["/dev/zero", "/dev/null", "DIR", "FIFO", "", "MISSING"])
@pytest.mark.parametrize("command", [
    ["filter", "{}"],
    ["calibrate", "{}", "--kind", "paired"],
    ["simulate", "{}"],
    ["info", "{}"],
    ["replay", "{}", "--target", "1,2,3"],
    ["aim", "--attitude", "0,0,0", "--target", "1,2", "--mount-file", "{}"],
    ["stabilize", "--scenario", "{}"],
    ["ahrs", "{}"],
    ["budget", "{}"],
    ["sweep", "{}", "--out", "OUTDIR"],
])
def test_non_regular_paths_are_refused_at_once(tmp_path, command, bad):
    if bad == "DIR":
        path = str(tmp_path)
    elif bad == "FIFO":
        path = str(tmp_path / "fifo")
        os.mkfifo(path)
    elif bad == "MISSING":
        path = str(tmp_path / "missing.csv")
    else:
        path = bad
    argv = [a.replace("{}", path).replace("OUTDIR", str(tmp_path / "out")) for a in command]
    r = run_cli(argv, timeout=15)  # /dev/zero and a FIFO would block or read forever
    check_contract(r, names=[path, os.path.basename(path), "path"] if path else ["path", "empty"])
    assert r.rc == 2


def _non_regular(tmp_path, bad) -> str:
    if bad == "DIR":
        return str(tmp_path)
    if bad == "FIFO":
        path = str(tmp_path / "fifo")
        os.mkfifo(path)
        return path
    if bad == "MISSING":
        return str(tmp_path / "missing.csv")
    return bad


@pytest.mark.parametrize("bad", ["/dev/zero", "/dev/null", "FIFO", "", "MISSING"])
def test_fleet_path_that_is_no_file_or_directory(tmp_path, bad):
    """``fleet PATH``: a directory is walked, so only the others are errors; a device or
    a FIFO is named as such (it exists: never "no such file")."""
    path = _non_regular(tmp_path, bad)
    r = run_cli(["fleet", path, "--target", "1,2,3", "--out", tmp_path / "out", "--scheduler",
                 "none"], timeout=15)
    check_contract(r, names=[path, os.path.basename(path)] if path else ["PATH", "empty"])
    assert r.rc == 2
    if bad in ("/dev/zero", "/dev/null", "FIFO"):
        kind = "a FIFO" if bad == "FIFO" else "a device"
        assert f"{kind}, not a regular file" in r.err and "no such file" not in r.err, r.err
    assert not (tmp_path / "out" / "fleet.parquet").exists()


@pytest.mark.parametrize("bad", ["/dev/zero", "/dev/null", "DIR", "FIFO", "", "MISSING"])
def test_fleet_targets_must_be_a_regular_file(tmp_path, bad):
    """``fleet --targets FILE``: read through the shared layer (bounded, regular): /dev/zero
    used to be read to the end of memory, a FIFO blocked."""
    path = _non_regular(tmp_path, bad)
    logs = tmp_path / "logs"
    logs.mkdir()
    r = run_cli(["fleet", logs, "--targets", path, "--out", tmp_path / "out", "--scheduler",
                 "none"], timeout=15)
    check_contract(r, names=["--targets", path] if path else ["--targets"])
    assert r.rc == 2 and "--targets" in r.err


@pytest.mark.parametrize("command", [
    ["filter", "{}.csv"],
    ["calibrate", "{}.csv", "--kind", "paired"],
    ["simulate", "{}.toml"],
    ["info", "{}.tlog"],
    ["replay", "{}.bin", "--target", "1,2,3"],
    ["aim", "--attitude", "0,0,0", "--target", "1,2", "--mount-file", "{}.toml"],
    ["stabilize", "--scenario", "{}.toml"],
    ["ahrs", "{}.csv"],
    ["budget", "{}.toml"],
    ["sweep", "{}.toml", "--out", "OUTDIR"],
    ["fleet", "LOGDIR", "--targets", "{}.csv", "--out", "OUTDIR", "--scheduler", "none"],
])
def test_unreadable_files_are_one_line(tmp_path, command, request):
    """A file that exists but may not be read (mode 000; as root, read by ``nobody``):
    exit 2 with one line naming it and saying why, never an internal error."""
    import shutil
    import tempfile

    ext = next(a for a in command if "{}" in a).split(".")[-1]
    (tmp_path / "logs").mkdir()
    # the output directory is checked first (at start-up), so it must be writable by whoever
    # reads the input below (as root: nobody), or that check would answer instead
    outdir = Path(tempfile.mkdtemp(prefix="steadyaim-out-"))  # tmp_path is its owner's only
    outdir.chmod(0o777)
    request.addfinalizer(lambda: shutil.rmtree(outdir, ignore_errors=True))

    def argv(path):
        return [a.replace("{}." + ext, str(path)).replace("OUTDIR", str(outdir / "out"))
                .replace("LOGDIR", str(tmp_path / "logs")) for a in command]

    # a missing file first, as the user running the tests: imports every module the
    # command loads before it opens its input (the block below may not read them)
    check_contract(run_cli(argv(tmp_path / f"missing.{ext}"), timeout=60))
    with unreadable(f"input.{ext}", b"time,a\n0,1\n") as path:
        r = run_cli(argv(path), timeout=15)
    check_contract(r, names=[str(path), path.name])
    assert r.rc == 2 and "permission denied" in r.err.lower(), r.err


# ---------------------------------------------------------------- real processes


def _sub(*argv, env=None, timeout=120):
    e = {**os.environ, **(env or {})}
    e.pop("STEADYAIM_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "steadyaim", *argv], capture_output=True,
                          text=True, timeout=timeout, env=e)


def test_subprocess_dev_zero_and_huge_angles(tmp_path):
    """Through a real process (console entry, exit codes, streams): the issue's cases."""
    r = _sub("filter", "/dev/zero", timeout=60)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "/dev/zero" in r.stderr
    r = _sub("aim", "--attitude", "1e20,0,0", "--target", "30,10", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["azimuth_deg"] == pytest.approx(110.0, abs=1e-9)
    r = _sub("aim", "--attitude", "0,95,0", "--target", "30,10")
    assert r.returncode == 2 and "--attitude pitch" in r.stderr and "±90" in r.stderr
    p = tmp_path / "big.csv"
    p.write_text("time,a\n0,1e308\n1,0\n")
    r = _sub("filter", str(p), "--json")
    assert r.returncode == 2 and r.stdout == "" and "big.csv" in r.stderr


def test_internal_errors_are_one_line_unless_debugging(tmp_path):
    """An unexpected exception (here: the aim command replaced by one raising TypeError)
    is one line, exit 3; with STEADYAIM_DEBUG=1 the traceback is shown."""
    code = ("import sys, steadyaim.cli.aim as m\n"
            "def boom(args): raise TypeError('boom')\n"
            "m.run = boom\n"
            "import steadyaim.cli as c\n"
            "sys.exit(c.main(sys.argv[1:]))\n")
    argv = [sys.executable, "-c", code, "aim", "--attitude", "0,0,0", "--target", "1,2"]
    env = {k: v for k, v in os.environ.items() if k != "STEADYAIM_DEBUG"}
    r = subprocess.run(argv, capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 3 and "Traceback" not in r.stderr
    assert r.stderr.startswith("steadyaim: internal error: TypeError: boom")
    assert r.stderr.count("\n") == 1
    r = subprocess.run(argv, capture_output=True, text=True, timeout=60,
                       env={**env, "STEADYAIM_DEBUG": "1"})
    assert r.returncode != 0 and "Traceback" in r.stderr and "TypeError: boom" in r.stderr
