"""``steadyaim serve``: attitude -> set-point latency and routed messages/s on the wire, CPU.

Goals (issue 22): at the default options (``--rate 50``, vehicle attitude at 50 Hz) the
time from an attitude datagram to the GIMBAL_DEVICE_SET_ATTITUDE it causes p50 <= 0.5 ms,
p99 <= 1.5 ms on a quiet machine; loss-free routing autopilot -> ground station >= 80 % of
a bare pymavlink forwarder and >= 50 k msg/s; CPU per 50 Hz set-point stream. Every serve
process here is fed as a *believed* autopilot (system 1/1: a HEARTBEAT once a second,
then ATTITUDE_QUATERNION); without the heartbeat serve takes nobody's attitude and its
set-points come from the timer.

* **latency, on the wire** — serve (``--gimbal udpout:...``, this process the device)
  in its own process; an ``AF_PACKET`` socket on ``lo`` with a BPF filter for the two UDP
  ports (:class:`_Sniffer`) receives the loopback copy of every attitude datagram sent to
  serve and of every datagram serve sends to the device, each with the kernel's time
  stamp (``SO_TIMESTAMPNS``; the stamp tcpdump shows, taken as the sender's ``sendto``
  passes through ``lo``). Latency = the set-point's stamp - the stamp of the last attitude
  before it: no user-space clock of either process is involved. The same on a bare
  pymavlink forwarder (``recv`` + ``parse_buffer`` + ``sendto`` of every message, the
  least any pymavlink-based service can do: attitude in -> the same attitude out). Needs
  CAP_NET_RAW (root here).
* **routing, on the wire** — a sender process offers one message per datagram from 1/1
  (HEARTBEAT, SYS_STATUS, RAW_IMU, VFR_HUD, GPS_RAW_INT, SERVO_OUTPUT_RAW,
  SCALED_PRESSURE) at a paced rate for 2 s to serve's autopilot link (serve at its
  defaults, ``--gimbal sim``, with one udpin ground-station link whose socket is here);
  an offered rate is loss-free when every message arrives. The loss-free rate is found by
  doubling from 10 k msg/s to the first loss, then bisection (:func:`_loss_free_rate`,
  at most 9 trials); the same for the bare forwarder, same sender, same buffers (2 MB
  SO_RCVBUF, as serve's links). Where a loss happened is read from the kernel's drop
  counters of the sockets (``/proc/net/udp``).
* **routing, in process** — one core: 16 KB chunks of a recorded-like message mix go
  through steadyaim's parser + routing table + UDP send, and through pymavlink's
  ``parse_buffer`` + UDP send of every message (no routing decision), same bytes.
* **CPU** — user+system time of the serve process (``/proc/PID/stat``) over a fixed 20 s
  at the default ``--rate 50`` with vehicle attitude at 50 Hz, with the external gimbal
  link and with ``--gimbal sim`` (whose servo plant runs at 1 kHz). RSS over a long run:
  ``benchmarks/live_rss.py``.

On a machine shared with other jobs read the medians and the ratios against the bare
forwarder in the same run; a p99 there is the scheduler's, not the quiet-machine figure.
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
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)  # as serve's links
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


def _feed(ports, dev, seconds, rate_hz=50.0, k0=0, *, sniffer=None, device_heartbeat=True):
    """Be the autopilot of the serve processes listening on ``ports`` for ``seconds`` s
    (:func:`_autopilot_frames` at ``rate_hz`` from datagram ``k0`` on) and the external
    device on ``dev`` (with ``device_heartbeat``, a HEARTBEAT every 0.5 s to whoever sends
    to it); a ``sniffer`` (:class:`_Sniffer`) is read as packets arrive. Returns (the next
    datagram number, how many GIMBAL_DEVICE_SET_ATTITUDE ``dev`` received, the sniffer's
    packets)."""
    frames = _autopilot_frames(rate_hz)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GIMBAL, 8, 0, 0, 4, 3).pack(new_encoder(1, 154))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.setblocking(False)
    dev_addr = None
    setpoints = 0
    packets: list = []
    waits = [dev] if sniffer is None else [sniffer, dev]
    k = k0
    t0 = time.perf_counter()
    next_hb = 0.0
    try:
        while (now := time.perf_counter()) - t0 < seconds:
            if now >= t0 + (k - k0) / rate_hz:
                for p in ports:
                    tx.sendto(frames(k), ("127.0.0.1", p))
                k += 1
            while True:
                try:
                    data, addr = dev.recvfrom(65536)
                except BlockingIOError:
                    break
                dev_addr = dev_addr or addr
                setpoints += 284 in _msgids(data)
            if device_heartbeat and dev_addr is not None and now > next_hb:
                dev.sendto(hb, dev_addr)
                next_hb = now + 0.5
            if sniffer is not None:
                packets += sniffer.read()
            select.select(waits, [], [], max(0.0, t0 + (k - k0) / rate_hz - time.perf_counter()))
    finally:
        tx.close()
    return k, setpoints, packets


#: SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) on Linux; the socket module does not name it.
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


def _bpf_udp_to(ports) -> bytes:
    """A classic BPF program for a packet socket on ``lo``: IPv4 UDP datagrams to one of
    ``ports`` (at most 2), as received (PACKET_HOST: each loopback packet once, as
    tcpdump shows it)."""
    import struct

    p = list(ports) + [ports[-1]] * (2 - len(ports))
    ins = [(0x20, 0, 0, 0xFFFFF004),  # ld pkttype
           (0x15, 0, 7, 0),           # == PACKET_HOST, else drop
           (0x28, 0, 0, 12),          # ldh ethertype
           (0x15, 0, 5, 0x0800),      # IPv4
           (0x30, 0, 0, 23),          # ldb protocol
           (0x15, 0, 3, 17),          # UDP
           (0x28, 0, 0, 36),          # ldh UDP destination port (20-byte IP header)
           (0x15, 2, 0, p[0]),
           (0x15, 1, 0, p[1]),
           (0x06, 0, 0, 0),           # drop
           (0x06, 0, 0, 0xFFFF)]      # accept
    return b"".join(struct.pack("HBBI", *i) for i in ins)


class _Sniffer:
    """The loopback interface's copy of every UDP datagram to ``ports``, with the kernel's
    time stamp (``SO_TIMESTAMPNS`` on an ``AF_PACKET`` socket, the stamp tcpdump shows):
    the time each datagram went through ``lo``, i.e. when its sender's ``sendto`` handed
    it to the kernel, whatever the receiving process was doing then. Needs CAP_NET_RAW
    (``PermissionError`` otherwise)."""

    def __init__(self, ports):
        import ctypes
        import struct

        s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0003))
        try:
            prog = _bpf_udp_to(ports)
            self._buf = ctypes.create_string_buffer(prog)
            fprog = struct.pack("HL", len(prog) // 8, ctypes.addressof(self._buf))
            s.setsockopt(socket.SOL_SOCKET, 26, fprog)  # SO_ATTACH_FILTER
            s.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.bind(("lo", 0))
            while True:  # what matched before the filter was attached
                s.setblocking(False)
                try:
                    s.recv(65536)
                except BlockingIOError:
                    break
        except BaseException:
            s.close()
            raise
        self.sock = s

    def fileno(self):
        return self.sock.fileno()

    def read(self):
        """Every datagram waiting: ``[(kernel time s, UDP destination port, payload)]``."""
        import struct

        out = []
        while True:
            try:
                data, anc, _, _ = self.sock.recvmsg(65536, socket.CMSG_SPACE(16))
            except BlockingIOError:
                return out
            t = None
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                    sec, ns = struct.unpack("qq", payload[:16])
                    t = sec + ns * 1e-9
            ihl = (data[14] & 0x0F) * 4
            port = int.from_bytes(data[14 + ihl + 2:14 + ihl + 4], "big")
            out.append((t, port, data[14 + ihl + 8:]))

    def close(self):
        self.sock.close()


def _msgids(payload: bytes):
    """Message ids of the MAVLink 2 frames in one datagram."""
    i = 0
    while i + 10 <= len(payload) and payload[i] == 0xFD:
        yield int.from_bytes(payload[i + 7:i + 10], "little")
        i += 12 + payload[i + 1] + (13 if payload[i + 2] & 1 else 0)


def _wire_latency(ap_port, dev, seconds, rate_hz, want_msgid, device_heartbeat=True):
    """Attitude in -> ``want_msgid`` out on the wire: this process sends the autopilot's
    stream (:func:`_autopilot_frames`) at ``rate_hz`` to ``ap_port`` and is the device on
    ``dev``; a :class:`_Sniffer` stamps both directions. Latency of each ``want_msgid``
    datagram = its stamp - the stamp of the last attitude datagram before it; a second one
    before the next attitude was not caused by one (serve's timer stands in for a sample
    late by 1.5 intervals, e.g. when this process is held up on a loaded machine): counted
    as a stand-in, not a latency. Returns (latencies, {stand_ins, the attitude stream's p99
    gap})."""
    dev_port = dev.getsockname()[1]
    sn = _Sniffer([ap_port, dev_port])
    try:
        _, _, packets = _feed([ap_port], dev, seconds, rate_hz, sniffer=sn,
                              device_heartbeat=device_heartbeat)
        time.sleep(0.05)
        packets += sn.read()
    finally:
        sn.close()
    lat = []
    stand_ins = 0
    last_att = prev_att = None
    att_gaps = []
    # by time stamp: packets sent on different CPUs can reach the packet socket out of order
    for t, port, payload in sorted(packets, key=lambda p: p[0]):
        if port == ap_port:
            if prev_att is not None:
                att_gaps.append(t - prev_att)
            last_att = prev_att = t
        elif port == dev_port and last_att is not None and want_msgid in _msgids(payload):
            lat.append(t - last_att)
            last_att = None  # a second one before the next attitude: the timer's stand-in
        elif port == dev_port and want_msgid in _msgids(payload):
            stand_ins += 1
    gaps = np.array(att_gaps)
    return np.array(lat), {"stand_ins": stand_ins,
                           "attitude_gap_p99_s": float(np.percentile(gaps, 99)) if gaps.size
                           else None}


def _serve(extra, status=None):
    """``steadyaim serve`` with its autopilot link on a port of the system's choice:
    (process, that port), once it is bound."""
    cmd = [sys.executable, "-m", "steadyaim", "serve", "--autopilot", "udpin:127.0.0.1:0",
           "--quiet", "--duration", "120", *extra]
    if status:
        cmd += ["--status-json", status]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return proc, listening_ports(proc.stderr.fileno(), 1)["autopilot"]


def _can_realtime() -> bool:
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, old[0], old[1])
        return True
    except (AttributeError, PermissionError, OSError):
        return False


def _latency(quick):
    """Attitude in -> set-point out on the wire (:func:`_wire_latency`), at the default
    options (``--rate 50``, attitude at 50 Hz: each sample makes a set-point due), also
    with ``--realtime`` where allowed, and a bare pymavlink forwarder's attitude in ->
    the same attitude out, in the same run. The measuring process runs at real-time
    priority where allowed (SCHED_FIFO 5), so its own waits for a CPU do not hold up the
    attitude stream; serve and the forwarder run at normal priority unless told."""
    secs = 5.0 if quick else 20.0
    old_sched = os.sched_getscheduler(0), os.sched_getparam(0)
    if _can_realtime():  # this process (50 Hz and the sniffer: light) sends on time
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
    try:
        return _latency_runs(secs)
    except PermissionError as e:  # the packet socket needs CAP_NET_RAW
        print(f"  attitude -> set-point on the wire: not measured ({e}; needs CAP_NET_RAW)")
        return []
    finally:
        os.sched_setscheduler(0, *old_sched)


def _latency_runs(secs):
    runs = [("serve: attitude -> GIMBAL_DEVICE_SET_ATTITUDE (wire, defaults)", [])]
    if _can_realtime():
        runs.append(("serve --realtime: attitude -> set-point (wire)", ["--realtime"]))
    import json
    import tempfile

    res = {}
    inside = {}
    extra_info = {}
    for name, extra in runs:
        dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dev.bind(("127.0.0.1", 0))
        status = os.path.join(tempfile.mkdtemp(), "status.json")
        proc, ap = _serve(["--gimbal", f"udpout:127.0.0.1:{dev.getsockname()[1]}", *extra],
                          status)
        try:
            _wire_latency(ap, dev, 1.0, 50.0, 284)  # warm up, the autopilot believed
            res[name], extra_info[name] = _wire_latency(ap, dev, secs, 50.0, 284)
        finally:
            proc.terminate()
            proc.wait(5)
            dev.close()
        with open(status) as f:  # written once more as serve ends
            inside[name] = json.load(f).get("setpoint_latency_us")
    dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.bind(("127.0.0.1", 0))
    fw = subprocess.Popen([sys.executable, "-c", _FORWARDER, str(dev.getsockname()[1])],
                          stdout=subprocess.PIPE)
    ref_name = "pymavlink bare parse+forward (reference, wire)"
    try:
        ap = int(fw.stdout.readline())  # printed once bound
        _wire_latency(ap, dev, 1.0, 50.0, 31, device_heartbeat=False)
        res[ref_name], extra_info[ref_name] = _wire_latency(ap, dev, secs, 50.0, 31,
                                                            device_heartbeat=False)
    finally:
        fw.terminate()
        fw.wait(5)
        dev.close()
    rows = []
    ref = res[ref_name]
    for name, x in res.items():
        if x.size == 0:
            print(f"  {name}: nothing measured")
            continue
        med, p99 = float(np.median(x)), float(np.percentile(x, 99))
        rows.append(row(name + " median", med, per="message", samples=float(x.size),
                        ratio_vs_bare=med / float(np.median(ref)) if ref.size else None))
        rows.append(row(name + " p99", p99, per="message",
                        ratio_vs_bare=p99 / float(np.percentile(ref, 99)) if ref.size else None))
        rows[-1]["fraction_over_5ms"] = float(np.mean(x > 5e-3))
        rows[-1].update(extra_info.get(name, {}))
        print(f"    ({name.split(':')[0]}: {extra_info[name]['stand_ins']} set-points from the "
              f"timer, not counted; the attitude stream's p99 gap "
              f"{1e3 * (extra_info[name]['attitude_gap_p99_s'] or 0):.1f} ms)")
    for name, ins in inside.items():
        if ins:  # the service's own clock: socket read -> set-point packed, the last 10 000
            print(f"  inside the process ({name.split(':')[0]}; socket read -> set-point "
                  f"packed): median {ins['median']:.0f} µs, p99 {ins['p99']:.0f} µs")
            rows.append({"name": f"{name.split(':')[0]} internal read->set-point",
                         "median_s": ins["median"] * 1e-6, "p99_s": ins["p99"] * 1e-6,
                         "samples": ins["samples"]})
    print("  (kernel time stamps of both datagrams on lo; on a loaded machine p99 is the "
          "scheduler's, not the quiet-machine figure)")
    return rows


_SENDER = r"""
import os, socket, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M
port, rate, secs = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
mix = [M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3),
       M.MAVLink_sys_status_message(0, 0, 0, 500, 12000, 100, 90, 0, 0, 0, 0, 0, 0),
       M.MAVLink_raw_imu_message(0, 1, 2, 3, 4, 5, 6, 7, 8, 9),
       M.MAVLink_vfr_hud_message(10.0, 11.0, 90, 50, 500.0, 0.5),
       M.MAVLink_gps_raw_int_message(0, 3, 473977000, 85456000, 500000, 100, 100, 10, 0, 12),
       M.MAVLink_servo_output_raw_message(0, 0, *[1500] * 8),
       M.MAVLink_scaled_pressure_message(0, 1013.0, 0.1, 2000)]
frames = []
for k in range(256):  # one message per datagram, sequence numbers counting up
    frames.append(mix[0 if k == 0 else 1 + k % (len(mix) - 1)].pack(mav))
    mav.seq = (mav.seq + 1) % 256
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
dst = ("127.0.0.1", port)
n = int(rate * secs)
sent = 0
t0 = time.perf_counter()
while sent < n:
    due = min(n, int((time.perf_counter() - t0) * rate) + 1)
    while sent < due:
        s.sendto(frames[sent & 255], dst)
        sent += 1
    time.sleep(0.0005)
print(sent, time.perf_counter() - t0, flush=True)
"""


def _udp_drops(port: int) -> int:
    """The kernel's drop counter of the UDP socket bound to 127.0.0.1:``port``."""
    key = f"0100007F:{port:04X}"
    with open("/proc/net/udp") as f:
        for line in f:
            parts = line.split()
            if len(parts) > 12 and parts[1] == key:
                return int(parts[-1])
    return 0


def _offer(in_port, gcs, rate, secs=2.0, hello=None):
    """Offer ``rate`` msg/s (one message per datagram, from 1/1) to ``in_port`` for
    ``secs`` s from its own process; count the 1/1 frames ``gcs`` receives (until 0.3 s
    pass without any after the sender ended). ``(sent, received, achieved rate, kernel
    drops at in_port, kernel drops at gcs)``."""
    gcs.setblocking(False)
    d_in, d_out = _udp_drops(in_port), _udp_drops(gcs.getsockname()[1])
    snd = subprocess.Popen([sys.executable, "-c", _SENDER, str(in_port), str(rate), str(secs)],
                           stdout=subprocess.PIPE, text=True)
    got = 0
    quiet_since = None
    next_hello = 0.0
    try:
        end = time.monotonic() + secs + 30.0  # bounded whatever happens
        while time.monotonic() < end:
            if hello is not None and time.monotonic() >= next_hello:
                hello()
                next_hello = time.monotonic() + 0.5
            r, _, _ = select.select([gcs], [], [], 0.05)
            n = 0
            while r:
                try:
                    data = gcs.recv(65536)
                except BlockingIOError:
                    break
                n += 1
                got += data[5] == 1 and data[6] == 1
            if n:
                quiet_since = None
            elif snd.poll() is not None:
                quiet_since = quiet_since or time.monotonic()
                if time.monotonic() - quiet_since > 0.3:
                    break
        sent, took = snd.stdout.readline().split()
    finally:
        if snd.poll() is None:
            snd.kill()
        snd.wait(5)
    sent = int(sent)
    return (sent, got, sent / float(took), _udp_drops(in_port) - d_in,
            _udp_drops(gcs.getsockname()[1]) - d_out)


def _loss_free_rate(in_port, gcs, hello=None, quick=False, label=""):
    """The highest offered rate (msg/s) that arrives complete: doubling from 10 k until a
    loss, then bisection (bounded: at most 5 + 4 trials)."""
    good, bad = 0.0, None
    rate = 10_000.0
    trials = []
    for _ in range(5):
        sent, got, achieved, din, dout = _offer(in_port, gcs, rate, hello=hello)
        trials.append({"offered": rate, "achieved": achieved, "sent": sent, "received": got,
                       "drops_at_input": din, "drops_at_receiver": dout})
        print(f"    {label} offered {rate:9,.0f}/s (sender {achieved:9,.0f}/s): "
              f"received {got}/{sent}, kernel drops at its input {din}, at the receiver {dout}")
        if got < sent:
            bad = rate
            break
        good = achieved
        if achieved < 0.9 * rate:
            break  # the sender is the limit
        rate *= 2
    if bad is not None:
        lo, hi = good, bad
        for _ in range(2 if quick else 4):
            mid = 0.5 * (lo + hi)
            sent, got, achieved, din, dout = _offer(in_port, gcs, mid, hello=hello)
            trials.append({"offered": mid, "achieved": achieved, "sent": sent,
                           "received": got, "drops_at_input": din, "drops_at_receiver": dout})
            print(f"    {label} offered {mid:9,.0f}/s (sender {achieved:9,.0f}/s): "
                  f"received {got}/{sent}, kernel drops at its input {din}, at the receiver "
                  f"{dout}")
            if got < sent:
                hi = mid
            else:
                lo = max(lo, achieved)
        good = lo
    return good, trials


def _routing_wire(quick):
    """Loss-free routed messages/s autopilot -> ground station on the wire: serve at the
    default options with one ``udpin`` ground-station link (its socket here, a HEARTBEAT
    from 245/190 every 0.5 s so serve sends to it), against the bare pymavlink forwarder
    (receive, ``parse_buffer``, ``sendto`` each message), each fed by a sender process."""
    out = {}
    trials = {}
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4,
                                     3).pack(new_encoder(245, 190))
    try:
        cmd = [sys.executable, "-m", "steadyaim", "serve", "--autopilot", "udpin:127.0.0.1:0",
               "--gcs", "udpin:127.0.0.1:0", "--quiet", "--duration", "600"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            ports = listening_ports(proc.stderr.fileno(), 2)
            name = "serve: routed autopilot -> gcs, loss-free"
            out[name], trials[name] = _loss_free_rate(
                ports["autopilot"], gcs, quick=quick, label="serve",
                hello=lambda: gcs.sendto(hb, ("127.0.0.1", ports["gcs0"])))
        finally:
            proc.terminate()
            proc.wait(5)
        fw = subprocess.Popen([sys.executable, "-c", _FORWARDER, str(gcs.getsockname()[1])],
                              stdout=subprocess.PIPE)
        try:
            ap = int(fw.stdout.readline())
            name = "pymavlink bare forwarder, loss-free (reference)"
            out[name], trials[name] = _loss_free_rate(ap, gcs, quick=quick, label="bare ")
        finally:
            fw.terminate()
            fw.wait(5)
    finally:
        gcs.close()
    (a_name, a), (b_name, b) = out.items()
    print(f"  loss-free routed messages/s on the wire: {a:,.0f} (serve) vs {b:,.0f} (bare "
          f"pymavlink forwarder), ratio {a / b:.2f}")
    return [{"name": a_name, "msgs_per_s": a, "ratio_vs_bare": a / b, "trials": trials[a_name]},
            {"name": b_name, "msgs_per_s": b, "trials": trials[b_name]}]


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


def _routing_datagrams(quick, gimbal="sim"):
    """CPU per routed message, one message per datagram, in this process: a
    :class:`~steadyaim.live.Service` at its defaults (autopilot and one ground station on
    udpin links, ``--gimbal sim``) reads bursts of 500 datagrams from 1/1 with
    ``Service.step`` until its socket is empty, routing each to the ground station, against
    ``recv`` + ``parse_buffer`` + ``sendto`` of the same datagrams (the bare forwarder's
    loop). Rounds interleaved, CPU time (``time.process_time``), medians; this is what bounds
    the loss-free rate on a quiet machine, where the wire search above is bounded by the
    CPU serve gets."""
    from steadyaim.live import Service, ServiceConfig

    svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gcs=["udpin:127.0.0.1:0"],
                                gimbal=gimbal))
    ap, g = svc.links[0].port, svc.links[1].port
    enc = new_encoder(1, 1)
    mix = [M.MAVLink_sys_status_message(0, 0, 0, 500, 12000, 100, 90, 0, 0, 0, 0, 0, 0),
           M.MAVLink_raw_imu_message(0, 1, 2, 3, 4, 5, 6, 7, 8, 9),
           M.MAVLink_vfr_hud_message(10.0, 11.0, 90, 50, 500.0, 0.5)]
    frames = [bytes(mix[k % 3].pack(enc)) for k in range(500)]
    hb_ap = M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(enc)
    hb_gcs = M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(new_encoder(245, 190))
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    tx, gcs, rx = socks
    for x in (gcs, rx):
        x.bind(("127.0.0.1", 0))
        x.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        x.setblocking(False)
    bare = M.MAVLink(None)
    bare.robust_parsing = True
    dst = gcs.getsockname()

    def serve_round():
        svc.step(0.0)
        while select.select(svc.links[0].filenos(), [], [], 0)[0]:
            svc.step(0.0)

    def bare_round():
        while True:
            try:
                data = rx.recv(65536)
            except BlockingIOError:
                return
            for m in bare.parse_buffer(data) or ():
                tx.sendto(m.get_msgbuf(), dst)

    cases = {"serve step (read + route + send), per datagram": (serve_round, ("127.0.0.1", ap)),
             "bare recv + parse_buffer + sendto, per datagram": (bare_round, rx.getsockname())}
    times = {k: [] for k in cases}
    got = {k: 0 for k in cases}
    try:
        tx.sendto(hb_ap, ("127.0.0.1", ap))
        gcs.sendto(hb_gcs, ("127.0.0.1", g))
        for _ in range(3):
            svc.step(0.01)
        for _ in range(10 if quick else 40):
            for name, (fn, target) in cases.items():
                gcs.sendto(hb_gcs, ("127.0.0.1", g))  # serve sends to the peers it hears
                for f in frames:
                    tx.sendto(f, target)
                t0 = time.process_time()
                fn()
                times[name].append((time.process_time() - t0) / len(frames))
                while True:
                    try:
                        data = gcs.recv(65536)
                    except BlockingIOError:
                        break
                    got[name] += data[5] == 1 and data[6] == 1
        dropped = {ln.name: ln.stats.tx_dropped for ln in svc.links}
    finally:
        svc.close()
        for x in socks:
            x.close()
    rows = []
    n = len(times[next(iter(times))]) * len(frames)
    print(f"  serve's sends that would have blocked (dropped): {dropped}")
    med = {k: statistics.median(v) for k, v in times.items()}
    a, b = med.values()
    for name, t in med.items():
        rows.append(row(name, t, per="message", msgs_per_s=1.0 / t, delivered=got[name] / n,
                        ratio_vs_bare=b / t))
    print(f"  per datagram, one core: serve {1 / a:,.0f} msg/s vs bare {1 / b:,.0f} msg/s, "
          f"ratio {b / a:.2f}")
    return rows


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
    """CPU of one serve process per 50 Hz set-point stream: user+system time
    (``/proc/PID/stat``) over a fixed run at the default options, the autopilot's attitude
    at 50 Hz, with an external device link and with ``--gimbal sim`` (its servo plant at
    1 kHz)."""
    secs = 4.0 if quick else 20.0
    rows = []
    cases = (("serve, external gimbal, --rate 50, attitude 50 Hz", None),
             ("serve --gimbal sim (plant 1 kHz), attitude 50 Hz", ["--gimbal", "sim"]))
    for label, extra in cases:
        dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dev.bind(("127.0.0.1", 0))
        args = extra or ["--gimbal", f"udpout:127.0.0.1:{dev.getsockname()[1]}"]
        proc, ap = _serve(args)
        try:
            k, _, _ = _feed([ap], dev, 1.0)
            c0 = _cpu_s(proc.pid)
            t0 = time.perf_counter()
            _, sp, _ = _feed([ap], dev, secs, k0=k)
            wall = time.perf_counter() - t0
            frac = (_cpu_s(proc.pid) - c0) / wall
        finally:
            proc.terminate()
            proc.wait(5)
            dev.close()
        print(f"  {label:<52s} CPU {100 * frac:5.1f} % of one core over {wall:.0f} s"
              + (f" ({sp / wall:.1f} set-points/s at the device)" if extra is None else ""))
        rows.append({"name": label, "cpu_fraction": frac, "seconds": wall})
    return rows


def run(quick: bool) -> list[dict]:
    print("  (machine shared with other jobs: read medians and ratios, not absolutes)")
    return (_latency(quick) + _routing_wire(quick) + _routing_datagrams(quick) + _routing(quick)
            + _cpu(quick))
