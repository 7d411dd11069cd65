"""The live page leaks nothing and cannot be exhausted (issue 23 findings 8-9).

In process: a :class:`StatusServer` on 127.0.0.1 port 0, raw sockets as clients. Every
read has a socket timeout; every loop waits for a reply, not for a time window.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from steadyaim.live.http import COOKIE, StatusServer, _host_ok, allowed_hosts

TOKEN = "s3cret-token"


@pytest.fixture
def server():
    lines: list[str] = []
    srv = StatusServer("127.0.0.1", 0, token=TOKEN, max_connections=8, max_streams=2,
                       idle_timeout=5.0, log=lines.append)
    srv.publish({"vehicle": {"lat": 47.1, "lon": 8.2}})
    srv.lines = lines
    yield srv
    srv.close()


def _raw(srv, data: bytes, timeout=5.0) -> bytes:
    """Send ``data`` on a fresh connection, half-close, read the whole reply."""
    with socket.create_connection(("127.0.0.1", srv.port), timeout=timeout) as s:
        s.sendall(data)
        s.shutdown(socket.SHUT_WR)
        out = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                return out
            out += chunk


def _get(srv, path, host=None, headers=()):
    host = host or f"127.0.0.1:{srv.port}"
    req = f"GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n"
    req += "".join(f"{k}: {v}\r\n" for k, v in headers) + "\r\n"
    reply = _raw(srv, req.encode())
    head, _, body = reply.partition(b"\r\n\r\n")
    return int(head.split()[1]), head.decode(errors="replace"), body


@pytest.mark.parametrize("path", ["/", "/status.json", "/events", "/index.html"])
def test_every_endpoint_that_shows_vehicle_data_needs_the_token(server, path):
    code, _, body = _get(server, path)
    assert code == 401 and b"47.1" not in body
    code, _, _ = _get(server, path, headers=[("Cookie", f"{COOKIE}=wrong")])
    assert code == 401


def test_the_printed_url_sets_the_cookie_that_then_opens_everything(server):
    assert server.login_url.endswith(f"?token={TOKEN}")
    code, head, _ = _get(server, f"/?token={TOKEN}")
    assert code == 303 and "Location: /" in head
    cookie = next(h.split(":", 1)[1].strip() for h in head.split("\r\n")
                  if h.lower().startswith("set-cookie:"))
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    kv = cookie.split(";")[0]
    assert _get(server, "/", headers=[("Cookie", kv)])[0] == 200
    code, _, body = _get(server, "/status.json", headers=[("Cookie", kv)])
    assert code == 200 and json.loads(body)["vehicle"]["lat"] == 47.1
    assert _get(server, "/status.json", headers=[("Authorization", f"Bearer {TOKEN}")])[0] == 200


@pytest.mark.parametrize("host", ["evil.example", "evil.example:{port}", "127.0.0.1:1",
                                  "localhost.evil.example:{port}", "10.0.0.1:{port}"])
def test_a_foreign_host_is_refused_even_with_the_token(server, host):
    """DNS rebinding: a page from evil.example resolved to 127.0.0.1 sends its own name."""
    code, _, body = _get(server, "/status.json", host=host.format(port=server.port),
                         headers=[("Authorization", f"Bearer {TOKEN}")])
    assert code == 403 and b"47.1" not in body


def test_a_foreign_origin_is_refused_and_the_own_one_taken(server):
    auth = ("Authorization", f"Bearer {TOKEN}")
    own = f"http://127.0.0.1:{server.port}"
    assert _get(server, "/status.json", headers=[auth, ("Origin", "http://evil.example")])[0] \
        == 403
    assert _get(server, "/status.json", headers=[auth, ("Origin", own)])[0] == 200
    assert _get(server, "/status.json", host=f"localhost:{server.port}", headers=[auth])[0] \
        == 200
    body = json.dumps({"kind": "neutral", "token": TOKEN}).encode()
    post = (f"POST /target HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
            f"Origin: http://evil.example\r\nContent-Length: {len(body)}\r\n"
            "Connection: close\r\n\r\n").encode() + body
    assert _raw(server, post).split()[1] == b"403"


def test_allowed_hosts_follow_the_bind_address():
    assert allowed_hosts("127.0.0.1", 8080) == {"127.0.0.1:8080", "localhost:8080",
                                                "[::1]:8080"}
    assert allowed_hosts("192.168.1.5", 80) == {"192.168.1.5:80"}
    every = allowed_hosts("0.0.0.0", 80)
    assert every is None
    assert _host_ok("192.168.1.5:80", 80, every) and not _host_ok("drone.example:80", 80, every)


def test_malformed_and_truncated_requests_get_400_and_one_line_each(server, capfd):
    replies = [_raw(server, b"GARBAGE\r\n\r\n"),
               _raw(server, b"GET / HTTP/1.1 extra words\r\n\r\n")]
    for _ in range(20):  # truncated POSTs: 100 bytes announced, 10 sent, then EOF
        replies.append(_raw(server, (f"POST /target HTTP/1.1\r\nHost: 127.0.0.1:{server.port}"
                                     "\r\nContent-Length: 100\r\n\r\n0123456789").encode()))
    assert all(r.split()[1] == b"400" for r in replies), [r[:40] for r in replies]
    assert len(server.lines) == len(replies)
    assert all("\n" not in ln for ln in server.lines)
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err


def test_a_failing_handler_is_a_500_and_one_line(server, capfd, monkeypatch):
    # issue 28: an exception inside a handler once closed the connection without an answer
    import steadyaim.live.http as http

    def boom(body):
        raise RuntimeError("x" * 5000)

    monkeypatch.setattr(http, "_target_command", boom)
    body = json.dumps({"token": TOKEN, "kind": "neutral"}).encode()
    reply = _raw(server, (f"POST /target HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
                          f"Content-Length: {len(body)}\r\n\r\n").encode() + body)
    assert reply.split()[1] == b"500", reply[:80]
    assert len(server.lines) == 1 and len(server.lines[0]) < 300, server.lines
    assert "Traceback" not in "".join(capfd.readouterr())


def test_a_client_that_stops_mid_request_gets_a_408(capfd):
    lines: list[str] = []
    srv = StatusServer("127.0.0.1", 0, token=TOKEN, idle_timeout=0.5, log=lines.append)
    try:
        for part in (b"GET /status.json HT", f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{srv.port}"
                     "\r\n".encode()):
            with socket.create_connection(("127.0.0.1", srv.port), timeout=5.0) as s:
                s.sendall(part)  # and nothing more, the connection left open
                reply = s.recv(4096)
            assert reply.split()[1] == b"408", reply[:80]
        with socket.create_connection(("127.0.0.1", srv.port), timeout=5.0) as s:
            assert s.recv(4096) == b""  # a connection that sent nothing: closed, no line
    finally:
        srv.close()
    assert len(lines) == 2 and all("timed out" in ln for ln in lines), lines
    assert "Traceback" not in "".join(capfd.readouterr())


def test_connections_and_event_streams_are_bounded(server, capfd):
    auth = f"Authorization: Bearer {TOKEN}\r\n"
    before = threading.active_count()
    idle = [socket.create_connection(("127.0.0.1", server.port), timeout=5.0)
            for _ in range(100)]
    try:
        refused = 0
        for s in idle[8:]:  # beyond the 8 slots: 503 at once, then closed
            reply = s.recv(1024)
            refused += reply.startswith(b"HTTP/1.1 503")
        assert refused >= 90  # (a slot freed meanwhile may take one or two)
        assert threading.active_count() - before <= 8
    finally:
        for s in idle:
            s.close()
    # the slots come back as the idle connections end: a request is served again
    end = time.monotonic() + 10.0
    code = None
    while time.monotonic() < end and code != 200:
        code = _get(server, "/status.json", headers=[("Authorization", f"Bearer {TOKEN}")])[0]
    assert code == 200
    streams, codes = [], []
    try:
        for _ in range(3):
            s = socket.create_connection(("127.0.0.1", server.port), timeout=5.0)
            s.sendall(f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n{auth}\r\n"
                      .encode())
            streams.append(s)
            head = b""
            while b"\r\n\r\n" not in head:
                head += s.recv(1024)
            codes.append(int(head.split()[1]))
        assert codes == [200, 200, 503]
    finally:
        for s in streams:
            s.close()
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err


def test_many_connections_leave_the_service_responsive(capfd):
    """300 connections (idle ones, truncated POSTs) start at most the pool's threads (200
    event-stream clients made 204 threads and took the set-point rate from 50 to 41 Hz);
    the service's loop runs on, and the page answers again once they are gone."""
    from steadyaim.live import Service, ServiceConfig

    svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gimbal="sim",
                                http=("127.0.0.1", 0), http_token=TOKEN))
    socks = []
    try:
        before = threading.active_count()
        for k in range(300):
            s = socket.create_connection(("127.0.0.1", svc.http.port), timeout=5.0)
            if k % 3 == 0:
                s.sendall(b"POST /target HTTP/1.1\r\nContent-Length: 50\r\n\r\nxx")
            socks.append(s)
        assert threading.active_count() - before <= 32
        for _ in range(200):
            svc.step(0.0)
        assert svc.manager.errors == 0 and svc.errors == 0
        for s in socks:
            s.close()
        end = time.monotonic() + 10.0
        code = None
        while time.monotonic() < end and code != 200:
            svc.step(0.0)
            code = _get(svc.http, "/status.json", headers=[("Authorization",
                                                            f"Bearer {TOKEN}")])[0]
        assert code == 200
    finally:
        for s in socks:
            s.close()
        svc.close()
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err
