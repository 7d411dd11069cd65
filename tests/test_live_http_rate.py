"""500 HTTP connections leave the set-point rate within 5 % and print no traceback (issue 23).

End to end: ``steadyaim serve`` as its own process at the default options (``--rate 50``)
with the live page, a vehicle streaming attitude at 50 Hz (tests/_live.py's FakeVehicle)
and this test as the external gimbal device, all on 127.0.0.1 ports of the system's
choice. The set-point period is read from the kernel's receive time stamps of the
GIMBAL_DEVICE_SET_ATTITUDE datagrams (``SO_TIMESTAMPNS``): the median and the mean
inter-arrival period of the set-points from the first of 500 connections on (idle ones,
truncated POSTs, event streams; the set-points that arrive while they are being opened
included) are compared with those of the 3 s just before, in the same run, so a loaded
machine shifts both alike. No message is counted in a time window; every wait has a
deadline.
"""

from __future__ import annotations

import re
import socket
import statistics
import threading
import time

from _live import (
    FakeVehicle,
    M,
    bound_udp_socket,
    recv_stamped,
    serve,
    stamp_arrivals,
)

from steadyaim.io.mavlink.codec import new_encoder

CONNECTIONS = 500
MSG_SET_ATTITUDE = (284).to_bytes(3, "little")  # GIMBAL_DEVICE_SET_ATTITUDE


def _setpoint_times(dev: socket.socket, seconds: float, hb: bytes, state: dict) -> list:
    """Kernel arrival times of the set-points ``dev`` receives during ``seconds`` s,
    answering as the device (a HEARTBEAT every 0.5 s to whoever sends the set-points)."""
    times = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        if state.get("addr") is not None and time.monotonic() >= state.get("hb", 0.0):
            dev.sendto(hb, state["addr"])
            state["hb"] = time.monotonic() + 0.5
        got = recv_stamped(dev, min(left, 0.1))
        if got is None:
            continue
        data, addr, t = got
        state.setdefault("addr", addr)
        if data[:1] == b"\xfd" and data[7:10] == MSG_SET_ATTITUDE:
            times.append(t)
    return times


def _periods(times: list) -> tuple[float, float]:
    """(median, mean) of the inter-arrival periods: the mean is the rate's (a set-point
    missing or held up lengthens it, where the median does not move)."""
    return statistics.median(b - a for a, b in zip(times, times[1:])), \
        (times[-1] - times[0]) / (len(times) - 1)


def _drain(fd: int, out: list) -> threading.Thread:
    """Read ``fd`` (serve's stderr) into ``out`` until EOF, so serve never blocks on it."""
    import os

    def run():
        while True:
            b = os.read(fd, 65536)
            if not b:
                return
            out.append(b)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def _page(err: list, timeout: float = 10.0) -> tuple[int, str]:
    """(port, token) of the live page from serve's start-up line."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = re.search(rb"live page http://127\.0\.0\.1:(\d+)/\?token=(\S+)", b"".join(err))
        if m:
            return int(m.group(1)), m.group(2).decode()
        time.sleep(0.02)
    raise AssertionError(f"no live page line: {b''.join(err)[-1000:]!r}")


def _open_connections(port: int, token: str, n: int) -> list:
    """``n`` connections: idle ones, truncated POSTs, event-stream requests, in turn."""
    socks = []
    events = (f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
              f"Cookie: steadyaim_token={token}\r\n\r\n").encode()
    post = (f"POST /target HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Length: 50\r\n"
            f"Authorization: Bearer {token}\r\n\r\nxx").encode()
    try:
        for k in range(n):
            s = socket.create_connection(("127.0.0.1", port), timeout=5.0)
            socks.append(s)
            try:
                if k % 3 == 1:
                    s.sendall(post)
                elif k % 3 == 2:
                    s.sendall(events)
            except OSError:  # answered 503 and closed already: still one more connection
                pass
    except BaseException:
        for s in socks:
            s.close()
        raise
    return socks


def test_500_connections_leave_the_setpoint_rate_within_5_percent():
    dev = bound_udp_socket()
    stamp_arrivals(dev)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GIMBAL, 8, 0, 0, 4, 3).pack(new_encoder(1, 154))
    err: list = []
    socks: list = []
    state: dict = {}
    try:
        with serve("--gimbal", f"udpout:127.0.0.1:{dev.getsockname()[1]}", "--http",
                   "127.0.0.1:0", gcs=0, duration=40.0) as (proc, ap, _), \
                FakeVehicle(ap, rate=50.0):
            drain = _drain(proc.stderr.fileno(), err)
            port, token = _page(err)
            assert _setpoint_times(dev, 1.0, hb, state), "no set-point in 1 s"  # warm-up
            quiet = _setpoint_times(dev, 3.0, hb, state)
            socks = _open_connections(port, token, CONNECTIONS)
            loaded = _setpoint_times(dev, 3.0, hb, state)
            for s in socks:
                s.close()
            socks = []
            assert proc.poll() is None, "serve ended under the connections"
            proc.terminate()
            proc.wait(5)
            drain.join(5)
    finally:
        for s in socks:
            s.close()
        dev.close()
    assert len(quiet) > 20 and len(loaded) > 20, (len(quiet), len(loaded))
    (p0, mean0), (p1, mean1) = _periods(quiet), _periods(loaded)
    assert abs(p0 - 0.02) < 0.001, p0  # the default 50 Hz (no load from the page yet)
    assert abs(p1 / p0 - 1.0) <= 0.05, (p0, p1)
    # with the pool unbounded (MAX_CONNECTIONS = MAX_STREAMS = 1000) the median moved by
    # 0.7 % but the mean period went from 20.1 to 28.1 ms (a 1.3 s stall while connecting)
    assert abs(mean1 / mean0 - 1.0) <= 0.05, (mean0, mean1)
    text = b"".join(err).decode(errors="replace")
    assert "Traceback" not in text, text[-3000:]
