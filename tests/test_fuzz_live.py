"""Fuzz the live service (issue 23): its page server and its links.

HTTP: generated requests (methods, paths, queries, hostile headers, deep / huge / truncated
JSON bodies) over raw sockets to a :class:`StatusServer` on 127.0.0.1 port 0 that logs as
the service does (stderr). Each gets an HTTP answer or a clean close within a bound, at
most one stderr line per answer, never a traceback, and the server answers a valid token
request afterwards.

Links: random bytes and mutated valid MAVLink frames fed in process through the service's
own input path (the autopilot link's parser, then :meth:`Service.dispatch`); nothing
raises, no internal error is counted, and a valid attitude still yields a set-point.

Examples per test: STEADYAIM_FUZZ_EXAMPLES (default small); seeded (derandomize).
"""

from __future__ import annotations

import re
import socket
import threading
import time

import pytest
from _fuzz import fuzz_settings
from _live import M
from hypothesis import given
from hypothesis import strategies as st

from steadyaim.cli.serve import stderr_console
from steadyaim.io.mavlink import parse_frames
from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live import Service, ServiceConfig
from steadyaim.live.http import COOKIE, StatusServer

TOKEN = "fuzz-token"
_STATUS = re.compile(rb"^HTTP/1\.[01] [1-5]\d\d ")

# ---------------------------------------------------------------- HTTP


@pytest.fixture(scope="module")
def page():
    srv = StatusServer("127.0.0.1", 0, token=TOKEN, max_connections=8, max_streams=2,
                       idle_timeout=1.0,  # logging as the service's console does
                       log=lambda line: stderr_console(f"steadyaim serve: {line}\n"))
    srv.publish({"vehicle": {"lat": 47.1}})

    def loop():  # the service loop's part: take every valid command
        while not srv.closing:
            for _cmd, reply_to in srv.commands():
                reply_to(200, "taken")
            time.sleep(0.005)

    threading.Thread(target=loop, daemon=True).start()
    yield srv
    srv.close()


def _exchange(port, data: bytes, timeout=5.0, half_close=True) -> bytes:
    """Send ``data`` on a fresh connection, half-close (unless told: a client that stays
    silent), read until the server closes."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        try:
            s.sendall(data)
            if half_close:
                s.shutdown(socket.SHUT_WR)
        except OSError:  # the server may close first on a request it refuses early
            pass
        out = b""
        while True:
            try:
                chunk = s.recv(65536)
            except ConnectionResetError:
                return out
            if not chunk:
                return out
            out += chunk


texts = st.one_of(
    st.sampled_from(["", " ", "0", "-1", "-99999999999999999999", "1" * 400, "abc", "1e3",
                     "0x10", "\t", "ü", "127.0.0.1", "localhost", "evil.example",
                     f"Bearer {TOKEN}", f"{COOKIE}={TOKEN}", "http://127.0.0.1",
                     "Bearer ", ";;;=", "%00", "é" * 50]),
    st.text(st.characters(min_codepoint=1, max_codepoint=0x2FF, blacklist_characters="\r\n"),
            max_size=60),
)
header_names = st.sampled_from(["Host", "Origin", "Cookie", "Authorization",
                                "Content-Length", "Transfer-Encoding", "Connection",
                                "Expect", "X-Junk", "Content-Type", "host", "CONTENT-LENGTH"])


def _deep(n):
    return "[" * n + "]" * n


bodies = st.one_of(
    st.just(b""),
    st.binary(max_size=300),
    st.integers(1, 100_000).map(lambda n: _deep(n).encode()),
    st.integers(1, 100_000).map(lambda n: ('{"a":' * n + "1" + "}" * n).encode()),
    st.integers(1, 20_000).map(lambda n: f'{{"kind":"angles","pitch_deg":{"9" * n},'
                                         f'"yaw_deg":1,"token":"{TOKEN}"}}'.encode()),
    st.sampled_from([b'{"kind":"neutral","token":"' + TOKEN.encode() + b'"}',
                     b'{"kind":"angles","pitch_deg":NaN,"yaw_deg":1e999}', b'{"kind":',
                     b"null", b"[]", b'"x"', b'{"token":1}', b"\xff\xfe\x00"]),
)


@st.composite
def requests(draw):
    method = draw(st.sampled_from(["GET", "POST", "HEAD", "PUT", "DELETE", "OPTIONS",
                                   "get", "", "G\x00T", "POST" * 50, "CONNECT"]))
    path = draw(st.one_of(
        st.sampled_from(["/", "/index.html", "/status.json", "/target", "/events", "*",
                         "//", "/../etc/passwd", "/" + "a" * 70_000, "", "http://x/"]),
        st.text(max_size=40).map(lambda t: "/" + t)))
    query = draw(st.one_of(st.just(""), st.sampled_from([f"?token={TOKEN}", "?token=",
                                                         "?&&=", "?token=x&token=" + TOKEN]),
                           texts.map(lambda t: "?" + t)))
    version = draw(st.sampled_from(["HTTP/1.1", "HTTP/1.0", "HTTP/2.0", "HTTP/9", "",
                                    "HTTP/1.1 extra"]))
    heads = draw(st.lists(st.tuples(header_names, texts), max_size=6))
    body = draw(bodies)
    if draw(st.booleans()):  # a consistent length, or one larger (a truncated body)
        heads.append(("Content-Length", str(len(body) + draw(st.sampled_from([0, 0, 1, 50])))))
    line = f"{method} {path}{query} {version}".rstrip()
    head = line + "\r\n" + "".join(f"{k}: {v}\r\n" for k, v in heads) + "\r\n"
    return head.encode("utf-8", "surrogateescape") + body


def _valid(port) -> int:
    reply = _exchange(port, (f"GET /status.json HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
                             f"Authorization: Bearer {TOKEN}\r\nConnection: close\r\n\r\n")
                      .encode())
    return int(reply.split()[1])


@fuzz_settings(400)
@given(data=requests())
def test_fuzz_http_requests_get_an_answer_and_the_server_stays_up(page, capfd, data):
    capfd.readouterr()
    t0 = time.monotonic()
    reply = _exchange(page.port, data)
    assert time.monotonic() - t0 < 8.0, data[:200]
    answers = reply.count(b"HTTP/1.")
    if reply:  # an answer, or else a clean close
        assert _STATUS.match(reply), (data[:200], reply[:200])
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) <= max(1, answers), (data[:200], err[:2000])
    assert all(x.startswith("steadyaim serve: http: ") for x in lines), err[:2000]
    assert _valid(page.port) == 200, data[:200]  # still up, still serving


numbers = st.one_of(st.integers(1, 4000).map(lambda n: "9" * n),
                   st.integers(1, 4000).map(lambda n: "-" + "1" * n),
                   st.sampled_from(["1e999", "-1e999", "NaN", "Infinity", "1e-999", "0.5",
                                    "true", "null", '"45"', "[]", "{}"]))
post_bodies = st.one_of(
    st.integers(1, 2000).map(lambda n: _deep(n).encode()),
    st.integers(1, 800).map(lambda n: ('{"a":' * n + "1" + "}" * n).encode()),
    st.tuples(st.sampled_from(["angles", "location", "neutral", "x"]), numbers, numbers,
              st.sampled_from([f'"{TOKEN}"', '"x"', "1", "null"])).map(
        lambda t: (f'{{"kind":"{t[0]}","pitch_deg":{t[1]},"yaw_deg":{t[2]},"lat":{t[1]},'
                   f'"lon":{t[2]},"alt_msl":{t[1]},"token":{t[3]}}}').encode()),
    bodies,
)


@fuzz_settings(300)
@given(body=post_bodies, cut=st.sampled_from([0, 0, 0, 1, 7]))
def test_fuzz_well_formed_posts_with_hostile_bodies_get_an_http_answer(page, capfd, body,
                                                                      cut):
    """Past Host/Origin/length checks, the JSON path: always an answer (a deep nesting or
    an integer of thousands of digits once closed the connection without one)."""
    capfd.readouterr()
    body = body[:4096]
    head = (f"POST /target HTTP/1.1\r\nHost: 127.0.0.1:{page.port}\r\n"
            f"Origin: http://127.0.0.1:{page.port}\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode()
    reply = _exchange(page.port, head + body[:len(body) - cut])
    assert _STATUS.match(reply), (body[:200], reply[:200])
    code = int(reply.split()[1])
    assert code in ((200, 400, 403) if cut == 0 else (400,)), (body[:200], reply[:300])
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err, err
    assert len([x for x in err.splitlines() if x.strip()]) <= 1, err[:2000]


# issue 28 (class 9): what still went unanswered or printed a traceback: non-ASCII and
# lone-surrogate tokens, numbers of thousands of digits, a Content-Length that is no plain
# number (or two of them, or too large), a client that sends part of a request and waits
_odd = st.sampled_from(["é", "ü" * 40, "\u2603", "\U0001F600", "\x7f", "\x00", "a\x1bb",
                        "\\ud800", "\\udcff", "\\ud83d\\ude00", "%ff%fe", "%00"])


@st.composite
def hostile_requests(draw):
    """``(bytes, half_close)``: one request of the kinds above."""
    host = "Host: 127.0.0.1:{port}\r\n"
    # a silent client costs the idle timeout (1 s here): one example in eight
    kind = draw(st.sampled_from(["token", "token", "token", "length", "length", "length",
                                 "digits", "half-open"]))
    tok = draw(st.lists(_odd, min_size=1, max_size=3).map("".join))
    if kind == "token":
        where = draw(st.sampled_from(["query", "auth", "cookie", "body"]))
        if where == "body":
            body = ('{"token":"' + tok + '","kind":"neutral"}').encode()
            return (f"POST /target HTTP/1.1\r\n{host}Content-Length: {len(body)}\r\n\r\n"
                    .encode() + body, True)
        raw = tok.replace("\\", "").encode("utf-8", "surrogatepass")  # raw bytes
        head = {"query": b"GET /status.json?token=" + raw + b" HTTP/1.1\r\n" + host.encode(),
                "auth": b"GET /status.json HTTP/1.1\r\n" + host.encode() +
                        b"Authorization: Bearer " + raw + b"\r\n",
                "cookie": b"GET / HTTP/1.1\r\n" + host.encode() + COOKIE.encode() + b"=" +
                          raw + b"\r\n"}[where]
        return head + b"\r\n", True
    if kind == "length":
        vals = draw(st.lists(st.one_of(
            st.integers(1, 6000).map(lambda n: "9" * n), st.integers(0, 10**12).map(str),
            st.sampled_from(["abc", "", " ", "-1", "+5", "٢", "５", "1e3", "0x10", "1.5",
                             "4097", "00000000000000000000012"])), min_size=1, max_size=2))
        body = draw(st.sampled_from([b"", b"{}", b'{"kind":"neutral"}']))
        heads = "".join(f"Content-Length: {v}\r\n" for v in vals)
        return (f"POST /target HTTP/1.1\r\n{host}{heads}\r\n".encode() + body,
                draw(st.booleans()))
    if kind == "digits":
        n = draw(st.integers(300, 4000))
        num = draw(st.sampled_from(["9" * n, "-" + "1" * n, "0." + "3" * n, "1" + "0" * n +
                                    "e-" + str(n)]))
        body = (f'{{"token":"{TOKEN}","kind":"angles","pitch_deg":{num},"yaw_deg":1}}'
                .encode())
        return (f"POST /target HTTP/1.1\r\n{host}Content-Length: {len(body)}\r\n\r\n"
                .encode() + body, True)
    full = (f"POST /target HTTP/1.1\r\n{host}Content-Length: 18\r\n\r\n"
            '{"kind":"neutral"}').encode()
    return full[: draw(st.integers(1, len(full) - 1))], False  # then silence


@fuzz_settings(32)
@given(req=hostile_requests())
def test_fuzz_odd_tokens_lengths_numbers_and_silent_clients_get_an_answer(page, capfd, req):
    data, half_close = req
    data = data.replace(b"{port}", str(page.port).encode())
    capfd.readouterr()
    t0 = time.monotonic()
    reply = _exchange(page.port, data, half_close=half_close)
    assert time.monotonic() - t0 < 8.0, data[:200]
    assert _STATUS.match(reply), (data[:300], reply[:200])  # an answer, never only a close
    if not half_close and b"\r\n\r\n" not in data:
        assert int(reply.split()[1]) == 408, reply[:200]  # the request timed out
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) <= max(1, reply.count(b"HTTP/1.")), (data[:200], err[:2000])
    assert all(len(x) < 400 and x.isascii() for x in lines), err[:2000]
    assert _valid(page.port) == 200


def test_http_server_still_answers_after_the_fuzz(page, capfd):
    assert _valid(page.port) == 200
    assert "Traceback" not in "".join(capfd.readouterr())


# ---------------------------------------------------------------- links


@pytest.fixture(scope="module")
def service():
    svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gimbal="sim"))
    enc = new_encoder(1, 1)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                     0, 0, 4, 3).pack(enc)
    svc.valid = [
        hb,
        M.MAVLink_attitude_quaternion_message(0, 1, 0, 0, 0, 0, 0, 0, [0] * 4).pack(enc),
        M.MAVLink_global_position_int_message(0, 471000000, 82000000, 500000, 0, 0, 0, 0,
                                              0).pack(enc),
        M.MAVLink_command_long_message(1, 154, 1000, 0, -10, 5, 0, 0, 0, 0, 0).pack(enc),
        M.MAVLink_gimbal_manager_set_attitude_message(1, 154, 0, 0, [1, 0, 0, 0], 0, 0,
                                                      0).pack(enc),
    ]
    svc.enc = enc
    _feed(svc, hb)
    yield svc
    svc.close()


def _feed(svc, data: bytes) -> None:
    """The service's input path for ``data`` read on its autopilot link."""
    ln = svc.autopilot
    now = time.monotonic()
    msgs = parse_frames(ln.parser, data, ln.stats)
    svc.decoded = getattr(svc, "decoded", 0) + len(msgs)
    for m in msgs:
        svc.dispatch(m, ln, now)
    svc.step(0.0)


@st.composite
def link_bytes(draw):
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(st.binary(max_size=600))
    svc_valid = draw(st.lists(st.integers(0, 4), min_size=1, max_size=4))
    return kind, svc_valid, draw(st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 7)),
                                          max_size=6)), draw(st.integers(0, 10_000))


def _mutate(valid, spec) -> bytes:
    """A splice of valid frames, bit-flipped (kind 1), truncated (kind 2) or both (3)."""
    kind, picks, flips, cut = spec
    v = bytearray(b"".join(valid[i] for i in picks))
    if kind in (1, 3):
        for pos, bit in flips:
            v[pos % len(v)] ^= 1 << bit
    if kind in (2, 3):
        v = v[: cut % len(v)]
    return bytes(v)


@fuzz_settings(600)
@given(spec=link_bytes())
def test_fuzz_link_bytes_never_raise_in_the_service(service, capfd, spec):
    data = spec if isinstance(spec, bytes) else _mutate(service.valid, spec)
    _feed(service, data)
    assert service.errors == 0 and service.manager.errors == 0, capfd.readouterr().err


def test_the_hostile_frames_of_the_fault_suite_never_raise_in_the_service(service):
    # the corpus of test_live_faults (random, truncated, bad-CRC, mutated signed frames;
    # signed with a key this service does not hold) through the service's input path
    from test_live_faults import _frames

    for data in _frames(4000, 23):
        _feed(service, data)
    assert service.errors == 0 and service.manager.errors == 0


def test_a_valid_attitude_still_yields_a_set_point_after_the_fuzz(service):
    sent = []
    emit = service.emit

    def spy(endpoint, msg, now, depth=0):
        sent.append(msg.get_type())
        emit(endpoint, msg, now, depth)

    service.emit = spy
    try:
        for i in range(50):  # at the attitude rate of a vehicle: set-points are due at 50 Hz
            att = M.MAVLink_attitude_quaternion_message(10 * i, 1, 0, 0, 0, 0, 0, 0, [0] * 4)
            _feed(service, att.pack(service.enc))
            if "GIMBAL_DEVICE_SET_ATTITUDE" in sent:
                break
            time.sleep(0.01)
    finally:
        del service.emit
    assert "GIMBAL_DEVICE_SET_ATTITUDE" in sent
    stats = service.autopilot.stats  # the fuzz reached both the parser's refusals and routing
    assert stats.bad_frames > 50 and service.decoded > 50, (stats, service.decoded)
    assert service.errors == 0 and service.manager.errors == 0
