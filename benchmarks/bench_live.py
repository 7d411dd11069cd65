"""``steadyaim serve``: attitude -> set-point latency, routed messages/s, CPU.

Goals (issue 17): with vehicle attitude at 1 kHz, the time from an attitude message's
arrival to the GIMBAL_DEVICE_SET_ATTITUDE it causes, p99 <= 1 ms; >= 20 000 routed
messages/s on one core; CPU at the default rate.

* **latency** — ``steadyaim serve --gimbal udpout:... --rate 1000`` runs in its own process
  (every attitude sample then causes a set-point); this
  process sends ATTITUDE_QUATERNION at 1 kHz to its autopilot link and timestamps every
  GIMBAL_DEVICE_SET_ATTITUDE on the gimbal link (raw UDP, frames recognised by their
  header). Latency = receipt - send time of the last attitude before it (so it includes
  two loopback UDP hops). The same measurement on a bare pymavlink forwarder in its own
  process (``parse_buffer`` + ``write`` of every message: the least any pymavlink-based
  service can do) is the reference.
* **routing** — one core, in process: 16 KB chunks of a recorded-like message mix go
  through steadyaim's parser + routing table + UDP send, and through pymavlink's
  ``parse_buffer`` + UDP send of every message (no routing decision), same bytes.
* **CPU** — user+system time of the serve process over 5 s at the default ``--rate`` with
  vehicle attitude at 100 Hz, with the external gimbal link and with ``--gimbal sim``
  (whose servo plant runs at 1 kHz).
"""

from __future__ import annotations

import os
import select
import socket
import statistics
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from _timing import row  # noqa: E402

from steadyaim.cli.serve import listening_ports  # noqa: E402
from steadyaim.io.mavlink import Router, parse_frames  # noqa: E402
from steadyaim.io.mavlink.codec import mavlink2 as M  # noqa: E402
from steadyaim.io.mavlink.codec import new_encoder  # noqa: E402
from steadyaim.io.mavlink.link import LinkStats, new_parser  # noqa: E402

_FORWARDER = r"""
import os, socket, sys
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M
g = int(sys.argv[1])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)  # bound: the port it listens on
o = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
mav = M.MAVLink(None); mav.robust_parsing = True
while True:
    data = s.recv(65536)
    for m in mav.parse_buffer(data) or ():
        o.sendto(m.get_msgbuf(), ("127.0.0.1", g))
"""


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def _autopilot_frames(rate_hz: float = 50.0):
    """``frames(k)``: the autopilot's (1/1) datagram number ``k`` of a stream at ``rate_hz``:
    ATTITUDE_QUATERNION, after a HEARTBEAT once a second (serve believes vehicle attitude
    only from the system of the first autopilot heartbeat on its autopilot link)."""
    enc = new_encoder(1, 1)
    every = max(1, round(rate_hz))

    def frames(k: int) -> bytes:
        att = M.MAVLink_attitude_quaternion_message(int(k * 1000 / rate_hz) & 0xFFFFFFFF,
                                                    1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                    [0.0] * 4).pack(enc)
        if k % every:
            return att
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                         0, 0, 4, 3).pack(enc)
        return hb + att

    return frames


def _drive(ap_port, dev_sock, seconds, rate_hz, want_msgid=284, heartbeat=True):
    """Send attitude at ``rate_hz`` for ``seconds``; latencies of frames ``want_msgid``."""
    enc = new_encoder(1, 1)
    dev_enc = new_encoder(1, 154)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GIMBAL, 8, 0, 0, 4, 3).pack(dev_enc)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev_addr = None
    lat = []
    t0 = time.perf_counter()
    k = 0
    last_send = None
    next_hb = 0.0
    while True:
        now = time.perf_counter()
        if now - t0 >= seconds:
            break
        if now >= t0 + k / rate_hz:
            q = (1.0, 0.0, 0.0, 0.0)
            m = M.MAVLink_attitude_quaternion_message(int((now - t0) * 1000) & 0xFFFFFFFF, *q,
                                                      0.0, 0.0, 0.0, [0.0] * 4)
            tx.sendto(m.pack(enc), ("127.0.0.1", ap_port))
            last_send = time.perf_counter()
            k += 1
        if heartbeat and dev_addr is not None and now > next_hb:
            dev_sock.sendto(hb, dev_addr)
            next_hb = now + 0.5
        r, _, _ = select.select([dev_sock], [], [], max(0.0, t0 + k / rate_hz - now))
        if r:
            data, addr = dev_sock.recvfrom(65536)
            t = time.perf_counter()
            if dev_addr is None:
                dev_addr = addr
            if len(data) > 10 and data[0] == 0xFD and \
                    int.from_bytes(data[7:10], "little") == want_msgid and last_send:
                lat.append(t - last_send)
    tx.close()
    return lat


def _serve(extra, status=None):
    """``steadyaim serve`` with its autopilot link on a port of the system's choice:
    (process, that port), once it is bound."""
    cmd = [sys.executable, "-m", "steadyaim", "serve", "--autopilot", "udpin:127.0.0.1:0",
           "--quiet", "--duration", "120", *extra]
    if status:
        cmd += ["--status-json", status]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return proc, listening_ports(proc.stderr.fileno(), 1)["autopilot"]


def _serve_latency(secs, extra):
    """(latencies, inside-the-process summary) of one serve run at --rate 1000."""
    import json
    import tempfile

    dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.bind(("127.0.0.1", 0))
    status = os.path.join(tempfile.mkdtemp(), "status.json")
    # --rate 1000: every attitude sample causes a set-point (more samples for the p99)
    proc, ap = _serve(["--gimbal", f"udpout:127.0.0.1:{dev.getsockname()[1]}", "--rate", "1000",
                       *extra], status)
    try:
        _drive(ap, dev, 1.0, 1000.0)  # warm up
        lat = np.array(_drive(ap, dev, secs, 1000.0))
    finally:
        proc.terminate()
        proc.wait(5)
        dev.close()
    return lat, json.load(open(status)).get("setpoint_latency_us")


def _can_realtime() -> bool:
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, old[0], old[1])
        return True
    except (AttributeError, PermissionError, OSError):
        return False


def _latency(quick):
    secs = 3.0 if quick else 10.0
    rows = []
    lat, inside = _serve_latency(secs, [])
    rt = _can_realtime()
    lat_rt, inside_rt = _serve_latency(secs, ["--realtime"]) if rt else (np.array([]), None)
    # pymavlink bare forwarder: every attitude comes back (msgid 31)
    dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.bind(("127.0.0.1", 0))
    fw = subprocess.Popen([sys.executable, "-c", _FORWARDER, str(dev.getsockname()[1])],
                          stdout=subprocess.PIPE)
    try:
        ap = int(fw.stdout.readline())  # printed once bound
        _drive(ap, dev, 1.0, 1000.0, want_msgid=31, heartbeat=False)
        ref = np.array(_drive(ap, dev, secs, 1000.0, want_msgid=31, heartbeat=False))
    finally:
        fw.terminate()
        fw.wait(5)
        dev.close()
    for name, x in (("serve: attitude -> GIMBAL_DEVICE_SET_ATTITUDE", lat),
                    ("serve --realtime: attitude -> set-point", lat_rt),
                    ("pymavlink bare parse+forward (reference)", ref)):
        if x.size == 0:
            print(f"  {name}: not measured")
            continue
        med, p99 = float(np.median(x)), float(np.percentile(x, 99))
        rows.append(row(name + " median", med, per="message", samples=float(x.size)))
        rows.append(row(name + " p99", p99, per="message"))
    for label, ins in (("", inside), (" --realtime", inside_rt)):
        if ins:
            print(f"  inside the serve{label} process (socket read -> set-point packed): "
                  f"median {ins['median']:.0f} µs, p99 {ins['p99']:.0f} µs")
            rows.append({"name": f"serve{label} internal read->set-point",
                         "median_s": ins["median"] * 1e-6, "p99_s": ins["p99"] * 1e-6})
    if lat.size and ref.size:
        print(f"  serve / bare forwarder: median x{np.median(lat) / np.median(ref):.2f}, "
              f"p99 x{np.percentile(lat, 99) / np.percentile(ref, 99):.2f}")
    return rows


def _stream(n):
    enc = new_encoder(1, 1)
    out = bytearray()
    q = (0.9, 0.1, 0.2, 0.3)
    for i in range(n):
        k = i % 4
        if k == 0:
            m = M.MAVLink_attitude_quaternion_message(i, *q, 0.01, 0.02, 0.03, [0.0] * 4)
        elif k == 1:
            m = M.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
        elif k == 2:
            m = M.MAVLink_global_position_int_message(i, 473977000, 85456000, 500000, 20000,
                                                      0, 0, 0, 0)
        else:
            m = M.MAVLink_command_long_message(1, 191, 512, 0, 280, 0, 0, 0, 0, 0, 0)
        out += m.pack(enc)
    return bytes(out)


def _routing(quick):
    n = 20_000 if quick else 100_000
    data = _stream(n)
    chunks = [data[i:i + 16384] for i in range(0, len(data), 16384)]
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    addr = sink.getsockname()
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.setblocking(False)

    def ours():
        parser = new_parser()
        stats = LinkStats()
        r = Router()
        r.add("ap")
        r.add("gcs")
        r.learn(1, 191, "gcs")
        k = 0
        for c in chunks:
            for m in parse_frames(parser, c, stats):
                if r.destinations(m, "ap"):
                    try:
                        out.sendto(m.get_msgbuf(), addr)
                    except BlockingIOError:
                        pass
                    k += 1
        return k

    def bare():
        mav = M.MAVLink(None)
        mav.robust_parsing = True
        k = 0
        for c in chunks:
            for m in mav.parse_buffer(c) or ():
                try:
                    out.sendto(m.get_msgbuf(), addr)
                except BlockingIOError:
                    pass
                k += 1
        return k

    rows = []
    res = {}
    for name, fn in (("steadyaim parse + route + send", ours),
                     ("pymavlink parse_buffer + send (reference)", bare)):
        times = []
        for _ in range(2 if quick else 3):
            t0 = time.process_time()
            k = fn()
            times.append(time.process_time() - t0)
            while True:
                try:
                    sink.recv(65536)
                except BlockingIOError:
                    break
        assert k == n, (name, k)
        t = statistics.median(times)
        res[name] = n / t
        rows.append(row(name, t / n, per="message", msgs_per_s=n / t))
    a, b = res.values()
    print(f"  routed messages/s on one core: {a:,.0f} (steadyaim) vs {b:,.0f} (bare "
          f"pymavlink), ratio {a / b:.2f}")
    sink.close()
    out.close()
    return rows


def _cpu(quick):
    secs = 3.0 if quick else 5.0
    rows = []
    cases = (("serve, external gimbal, --rate 50, attitude 100 Hz", None),
             ("serve --gimbal sim (plant 1 kHz), attitude 100 Hz", ["--gimbal", "sim"]))
    for label, extra in cases:
        dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dev.bind(("127.0.0.1", 0))
        args = extra or ["--gimbal", f"udpout:127.0.0.1:{dev.getsockname()[1]}"]
        proc, ap = _serve(args)
        try:
            _drive(ap, dev, 1.0, 100.0)
            c0 = _cpu_s(proc.pid)
            t0 = time.perf_counter()
            _drive(ap, dev, secs, 100.0)
            frac = (_cpu_s(proc.pid) - c0) / (time.perf_counter() - t0)
        finally:
            proc.terminate()
            proc.wait(5)
            dev.close()
        print(f"  {label:<52s} CPU {100 * frac:5.1f} % of one core")
        rows.append({"name": label, "cpu_fraction": frac})
    return rows


def run(quick: bool) -> list[dict]:
    print("  (machine shared with other jobs: read medians and ratios, not absolutes)")
    return _latency(quick) + _routing(quick) + _cpu(quick)
