"""Fuzz what the CLI writes to and talks to (issue 28; docs/errors.md, "Output paths",
"Links" and "Limits"): output paths, serial devices, links that cannot be opened, unbounded
work and the JSON of ``--mavlink`` runs.

One seeded generator per class, each run in process under the watchdog of tests/_fuzz.py:

1. an output option of any command given a path that is no file to write (a device, a
   FIFO, a directory, a dangling link, a missing folder, an empty value) is refused at
   start-up, naming the option, and nothing is replaced or written into (a FIFO stays a
   FIFO, a device a device);
2. a serial URL naming no tty (``/dev/null``, ``/dev/zero``, a FIFO, a user's file) is
   refused naming the option, and the file is left as it was;
3. a link that cannot be opened (a refused ``tcp:``, a busy port, two links on one port)
   is exit 2 naming the option: never "sent N messages", never an internal error;
4. unbounded work (``--latency-sweep`` with hundreds of values, ``serve --duration inf``)
   is refused at once;
5. ``replay LOG --json --mavlink URL`` / ``simulate --json --mavlink URL`` print one JSON
   object that agrees with what a listener on ``URL`` received.

Network: 127.0.0.1 only, on ports of the system's choice (port 0). Real devices are only
passed where the code under test does not replace files (never to serve, whose status and
signing-state writers rename over their target).
"""

from __future__ import annotations

import json
import os
import socket
import stat
from pathlib import Path

import pytest
from _fuzz import check_contract, fuzz_settings, run_cli
from hypothesis import given
from hypothesis import strategies as st

DATA = Path(__file__).parent / "data"
DJI = DATA / "dji" / "phantom4pro_flight_part1.csv"
SERVE = ["serve", "--autopilot", "udpin:127.0.0.1:0", "--quiet", "--duration", "0.3"]


def _small_dji(d: Path) -> Path:
    """The first 200 rows of the DJI flight: the same columns, parsed in a moment."""
    log = d / "dji.csv"
    if not log.exists():
        with open(DJI, encoding="utf-8") as f:
            log.write_text("".join(line for _, line in zip(range(201), f)))
    return log


def _filter_csv(d: Path) -> Path:
    p = d / "in.csv"
    p.write_text("time,yaw,pitch\n" + "".join(f"{i / 10:.1f},{i % 7},{i % 5}\n"
                                               for i in range(30)))
    return p


def _is_char_device(path: str) -> bool:
    return stat.S_ISCHR(os.stat(path).st_mode)


# ---------------------------------------------------------------- 1. output paths

#: (argv before the option, option, "file" or "dir", devices may be passed)
OUTPUTS = [
    (SERVE, "--status-json", "file", False),
    (SERVE, "--signing-state", "file", False),
    (SERVE, "--record", "dir", False),
    (["replay", "LOG", "--target", "47.0,8.0,500"], "--out", "file", True),
    (["replay", "LOG", "--target", "47.0,8.0,500"], "--plot", "file", True),
    (["replay", "LOG", "--target", "47.0,8.0,500"], "--html", "file", True),
    (["filter", "CSV"], "--out", "file", True),
    (["filter", "CSV"], "--plot", "file", True),
    (["budget", "weak", "--pipeline", "open_loop", "--seeds", "1", "--duration", "0.5"],
     "--plot", "file", True),
    (["simulate", "weak", "--duration", "0.3"], "--out", "dir", True),
    (["fleet", "LOGS", "--target", "1,2,3", "--scheduler", "none"], "--out", "dir", True),
    (["fleet", "LOGS", "--target", "1,2,3", "--scheduler", "none", "--out", "OUT"], "--html",
     "file", True),
]
FILE_BAD = ["", " ", "DIR", "FIFO", "LINK_TO_FIFO", "DANGLING", "MISSING_FOLDER", "UNDER_FILE",
            "/dev/null", "/dev/full"]
DIR_BAD = ["", " ", "FILE", "FIFO", "UNDER_FILE", "DANGLING", "/dev/null"]


def _bad_path(d: Path, kind: str) -> str:
    fifo = d / "fifo"
    if not fifo.exists():
        os.mkfifo(fifo)
    (d / "user.csv").write_text("time,a\n0,1\n")
    if kind.startswith("/dev/") or not kind.strip():
        return kind
    return {
        "DIR": str(d),
        "FIFO": str(fifo),
        "LINK_TO_FIFO": str(_link(d / "to_fifo", fifo)),
        "DANGLING": str(_link(d / "dangling", d / "nowhere" / "x")),
        "MISSING_FOLDER": str(d / "no_such_folder" / "out.png"),
        "UNDER_FILE": str(d / "user.csv" / "out"),
        "FILE": str(d / "user.csv"),
    }[kind]


def _link(p: Path, target: Path) -> Path:
    if not p.is_symlink():
        p.symlink_to(target)
    return p


@fuzz_settings(40)
@given(case=st.sampled_from(OUTPUTS), data=st.data(), equals=st.booleans())
def test_fuzz_output_paths_are_refused_at_start_up(case, data, equals, tmp_path_factory):
    head, opt, kind, devices = case
    bad = [b for b in (FILE_BAD if kind == "file" else DIR_BAD)
           if devices or not b.startswith("/dev/")]
    which = data.draw(st.sampled_from(bad), label="path")
    d = tmp_path_factory.mktemp("out")
    (d / "logs").mkdir()
    path = _bad_path(d, which)
    subst = {"LOG": str(_small_dji(d)), "CSV": str(_filter_csv(d)), "LOGS": str(d / "logs"),
             "OUT": str(d / "fleet_out")}
    argv = [subst.get(a, a) for a in head]
    argv += [f"{opt}={path}"] if equals else [opt, path]
    r = run_cli(argv, timeout=10)
    check_contract(r, names=[opt])
    assert r.rc == 2, r
    # nothing replaced, nothing written into
    assert stat.S_ISFIFO(os.stat(d / "fifo").st_mode), "the FIFO was replaced"
    assert (d / "user.csv").read_text() == "time,a\n0,1\n"
    assert not (d / "nowhere").exists()
    assert _is_char_device("/dev/null") and _is_char_device("/dev/full")
    assert sorted(p.name for p in d.iterdir()) == sorted(
        n for n in ("dji.csv", "in.csv", "logs", "fifo", "user.csv", "to_fifo", "dangling")
        if (d / n).exists() or (d / n).is_symlink())


# ---------------------------------------------------------------- 2. serial ports that are no ports

#: (argv with URL where the link goes, option): every option that opens a MAVLink link
LINK_ROLES = [
    (["serve", "--autopilot", "URL", "--quiet", "--duration", "0.3"], "--autopilot"),
    (SERVE + ["--gcs", "URL"], "--gcs"),
    (SERVE + ["--gimbal", "URL"], "--gimbal"),
    (["simulate", "weak", "--duration", "0.3", "--speed", "1000", "--mavlink", "URL"],
     "--mavlink"),
    (["replay", "LOG", "--speed", "1000", "--mavlink", "URL"], "--mavlink"),
    (["gimbal", "--link", "URL", "--duration", "0.3"], "--link"),
]


@fuzz_settings(30)
@given(role=st.sampled_from(LINK_ROLES),
       dev=st.sampled_from(["/dev/null", "/dev/zero", "FIFO", "FILE", "DIR", "MISSING",
                            "LINK_TO_NULL"]),
       baud=st.sampled_from(["", ":57600", ":115200"]), prefix=st.sampled_from(["", "serial:"]))
def test_fuzz_serial_urls_must_name_a_tty(role, dev, baud, prefix, tmp_path_factory):
    head, opt = role
    d = tmp_path_factory.mktemp("ser")
    user = d / "flight.csv"
    user.write_text("time,a\n0,1\n")
    fifo = d / "fifo"
    os.mkfifo(fifo)
    path = {"FIFO": str(fifo), "FILE": str(user), "DIR": str(d), "MISSING": str(d / "ttyX"),
            "LINK_TO_NULL": str(_link(d / "ttyLINK", Path("/dev/null")))}.get(dev, dev)
    url = f"{prefix}{path}{baud}"
    argv = [{"URL": url, "LOG": str(_small_dji(d))}.get(a, a) for a in head]
    r = run_cli(argv, timeout=10)
    check_contract(r, names=[opt])
    assert r.rc == 2, r
    assert user.read_text() == "time,a\n0,1\n", "MAVLink was written into a user's file"
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert "sent" not in r.err


# ---------------------------------------------------------------- 3. links that fail silently


def _free_port(kind: int) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port




@fuzz_settings(30)
@given(role=st.sampled_from(LINK_ROLES),
       how=st.sampled_from(["refused", "busy_udp", "busy_tcp", "same_port", "busy_http"]),
       data=st.data())
def test_fuzz_links_that_cannot_open_are_errors(role, how, data, tmp_path_factory):
    head, opt = role
    d = tmp_path_factory.mktemp("lnk")
    held = []
    url = ""
    try:
        if how == "refused":
            url = f"tcp:127.0.0.1:{_free_port(socket.SOCK_STREAM)}"  # nobody listens there
        elif how in ("busy_udp", "busy_tcp", "busy_http"):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if how == "busy_udp"
                              else socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            if how != "busy_udp":
                s.listen(1)
            held.append(s)
            port = s.getsockname()[1]
            url = f"{'udpin' if how == 'busy_udp' else 'tcpin'}:127.0.0.1:{port}"
        if how == "busy_http":
            head, opt = SERVE + ["--http", f"127.0.0.1:{port}"], "--http"
        elif how == "same_port":
            port = _free_port(socket.SOCK_DGRAM)
            first = data.draw(st.sampled_from(["udpin", "udpout"]), label="first")
            second = data.draw(st.sampled_from(["udpin", "udpout"]), label="second")
            if first == second == "udpout":
                second = "udpin"
            head = ["serve", "--autopilot", f"{first}:127.0.0.1:{port}", "--quiet",
                    "--duration", "0.3", "--gcs", f"{second}:localhost:{port}"]
            opt = "--gcs"
        argv = [{"URL": url, "LOG": str(_small_dji(d))}.get(a, a) for a in head]
        r = run_cli(argv, timeout=10)
    finally:
        for s in held:
            s.close()
    check_contract(r, names=[opt])
    assert r.rc == 2, r
    assert "sent" not in r.err and "internal error" not in r.err


# ---------------------------------------------------------------- 4. unbounded work


@fuzz_settings(12)
@given(case=st.one_of(
    st.tuples(st.just("sweep"), st.integers(51, 400), st.floats(0, 1000)),
    st.tuples(st.just("duration"), st.sampled_from(["inf", "Infinity", "1e300", "1e9",
                                                    "604801", "nan", "-inf"]), st.just(0.0)),
))
def test_fuzz_unbounded_work_is_refused_at_once(case):
    kind, n, ms = case
    if kind == "sweep":
        vals = ",".join(f"{(ms + 3.7 * i) % 1000:.3f}" for i in range(n))
        argv = ["budget", "weak", "--seeds", "1", "--duration", "0.5", "--latency-sweep", vals,
                "--json"]
        opt = "--latency-sweep"
    else:
        argv = ["serve", "--autopilot", "udpin:127.0.0.1:0", "--quiet", "--duration", n]
        opt = "--duration"
    r = run_cli(argv, timeout=3)  # a refusal is immediate; a run would outlast the watchdog
    check_contract(r, names=[opt])
    assert r.rc == 2, r


# ---------------------------------------------------------------- 5. --json with --mavlink


@fuzz_settings(6)
@given(which=st.sampled_from(["replay", "simulate"]), speed=st.sampled_from(["500", "2000"]),
       sysid=st.integers(1, 255))
def test_fuzz_mavlink_runs_print_their_json(which, speed, sysid, tmp_path_factory):
    d = tmp_path_factory.mktemp("js")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    url = f"udpout:127.0.0.1:{rx.getsockname()[1]}"
    head = (["replay", str(_small_dji(d))] if which == "replay"
            else ["simulate", "weak", "--duration", "0.3"])
    try:
        r = run_cli(head + ["--mavlink", url, "--speed", speed, "--sysid", str(sysid),
                            "--json"], timeout=20)
        rx.setblocking(False)
        got = 0
        while True:
            try:
                rx.recv(65536)
            except BlockingIOError:
                break
            got += 1
    finally:
        rx.close()
    check_contract(r)
    assert r.rc == 0, r
    out = json.loads(r.out)
    assert out["mavlink"] == url and out["sysid"] == sysid
    assert 0 < got <= out["messages_sent"], (got, out)  # a listener heard what was sent


def test_dev_full_is_still_a_device():
    """The suite passes /dev/full and /dev/null as arguments: they must still be devices."""
    assert _is_char_device("/dev/full") and _is_char_device("/dev/null")
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")


def test_replace_file_only_ever_replaces_a_regular_file(tmp_path):
    """The atomic rewrite (``--status-json``, the signing state): a FIFO or directory is
    refused and left as it was; a symbolic link's target is rewritten and the link kept;
    no temporary file is left behind either way."""
    from steadyaim._validate import InputError
    from steadyaim.io.files import replace_file

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for bad in (fifo, tmp_path / "sub"):
        if bad.name == "sub":
            bad.mkdir()
        with pytest.raises(InputError, match="not a regular file"):
            replace_file(bad, "{}", "status file")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and (tmp_path / "sub").is_dir()
    real = tmp_path / "status.json"
    real.write_text("old")
    link = _link(tmp_path / "link.json", real)
    replace_file(link, '{"a": 1}')
    assert link.is_symlink() and json.loads(real.read_text()) == {"a": 1}
    replace_file(tmp_path / "new.json", b"[]")
    assert (tmp_path / "new.json").read_bytes() == b"[]"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "link.json", "new.json",
                                                           "status.json", "sub"]
