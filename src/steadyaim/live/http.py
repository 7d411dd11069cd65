"""The live status page of ``steadyaim serve --http HOST:PORT``.

A small HTTP server on its own thread (the standard library's
``ThreadingHTTPServer``); the service loop never waits on it:

* the loop calls :meth:`StatusServer.publish` with a plain-JSON snapshot at
  :data:`PUBLISH_HZ`; the server only ever reads the latest snapshot;
* a target set from the page is queued (:meth:`StatusServer.commands`) and the
  loop applies it between two rounds, like any other command.

Endpoints (every one needs the token printed at start-up: docs/security.md)

``GET /?token=T``     sets the token as a cookie (HttpOnly, SameSite=Strict) and redirects
                      to ``/``: the URL serve prints (:attr:`StatusServer.login_url`)
``GET /``             the page (self-contained: no script or style is fetched)
``GET /status.json``  the latest snapshot
``GET /events``       Server-Sent Events: the snapshot at :data:`PUBLISH_HZ`
``POST /target``      ``{"token": ..., "kind": "angles", "pitch_deg": .., "yaw_deg": ..}``
                      or ``{"token": ..., "kind": "location", "lat": .., "lon": .., "alt_msl": ..}``
                      or ``{"token": ..., "kind": "neutral"}``.

The token is taken from the cookie, an ``Authorization: Bearer T`` header or ``?token=T``
(the POST from its body); without it a GET is 401. The ``Host`` header must name the bind
address (``localhost`` and the loopback literals too when bound to loopback; any address
literal when bound to every address), never a DNS name, and an ``Origin`` header, where
there is one, the same origin: a web page in the pilot's browser cannot reach the server
through DNS rebinding. At most :data:`MAX_CONNECTIONS` connections are served at once (a
thread each; one more is answered 503 and closed), of which :data:`MAX_STREAMS` event
streams; a connection idle for :data:`IDLE_TIMEOUT` s is closed. A malformed or truncated
request gets a 400 and one line through ``log`` (no traceback).
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import math
import queue
import secrets
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from steadyaim.io.files import check_nesting

__all__ = ["StatusServer", "PUBLISH_HZ", "parse_bind", "PAGE", "MAX_CONNECTIONS", "MAX_STREAMS",
           "IDLE_TIMEOUT", "COOKIE"]

#: Snapshots per second pushed to the page (the issue asks for >= 5 Hz).
PUBLISH_HZ = 10.0
#: Largest accepted POST body, bytes.
MAX_BODY = 4096
#: The page closes an SSE stream after this long (it reconnects by itself), s.
SSE_MAX_S = 600.0
#: Connections served at once (one thread each).
MAX_CONNECTIONS = 32
#: Of those, event streams.
MAX_STREAMS = 8
#: A connection that sends nothing (or does not read) for this long is closed, s.
IDLE_TIMEOUT = 10.0
#: The cookie that carries the token.
COOKIE = "steadyaim_token"
#: Log lines about bad requests before they are only counted.
MAX_LOG_LINES = 100
#: Longest description of a bad request in a log line, characters.
MAX_LOG_CHARS = 200


def content_length(values: list[str]) -> int:
    """The body length the ``Content-Length`` header(s) ``values`` give: 0 without one, -1
    for anything but one plain decimal number (``٢`` and ``+5`` are not; two different
    values are a smuggling attempt), capped at ``MAX_BODY + 1`` (a thousand digits is
    "too large", never a huge integer)."""
    if not values:
        return 0
    v = {x.strip() for x in values}
    if len(v) != 1:
        return -1
    (x,) = v
    if not (x.isascii() and x.isdigit()):
        return -1
    x = x.lstrip("0") or "0"
    return MAX_BODY + 1 if len(x) > 6 else int(x)


def allowed_hosts(host: str, port: int) -> set[str] | None:
    """The ``Host`` header values a server bound to ``host:port`` answers (None: any IP
    address literal with that port, for a server bound to every address)."""
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        ip = None
    if ip is not None and ip.is_unspecified:
        return None
    names = {host}
    if host == "localhost" or (ip is not None and ip.is_loopback):
        names |= {"localhost", "127.0.0.1", "[::1]"}
    if ip is not None and ip.version == 6:
        names.add(f"[{host}]")
    return {f"{n}:{port}" for n in names}


def _host_ok(value: str | None, port: int, allowed: set[str] | None) -> bool:
    if not value:
        return False
    v = value.strip().lower()
    if allowed is not None:
        return v in allowed
    h, sep, p = v.rpartition(":")
    if not sep or p != str(port):
        return False
    try:
        ipaddress.ip_address(h.strip("[]"))
    except ValueError:
        return False  # a DNS name: maybe rebound to us
    return True


def parse_bind(text: str) -> tuple[str, int]:
    """``"127.0.0.1:8080"`` -> ``("127.0.0.1", 8080)``; ValueError naming the problem."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected HOST:PORT, e.g. 127.0.0.1:8080; got {text!r}")
    host = host.strip("[]")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"port must be an integer; got {port!r}") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"port must be within 0..65535; got {p}")
    return host, p


def finite(o):
    """``o`` with NaN/inf floats as None (strict JSON), through dicts, lists and tuples."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite(v) for v in o]
    return o


def _target_command(body: dict) -> dict:
    """Validate a POSTed target; returns the command for the service loop."""
    kind = body.get("kind")

    def num(key, lo, hi):
        v = body.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{key} must be a finite number; got {v!r}")
        try:
            f = float(v)
        except OverflowError:  # an integer of hundreds of digits: no float holds it
            raise ValueError(f"{key} must be within [{lo}, {hi}]; got an integer of "
                             f"{len(str(abs(v)))} digits") from None
        if not math.isfinite(f):
            raise ValueError(f"{key} must be a finite number; got {v!r}")
        if not lo <= v <= hi:
            raise ValueError(f"{key} must be within [{lo}, {hi}]; got {v}")
        return f

    if kind == "angles":
        return {"kind": "angles", "pitch_deg": num("pitch_deg", -90.0, 90.0),
                "yaw_deg": num("yaw_deg", -360.0, 360.0)}
    if kind == "location":
        return {"kind": "location", "lat": num("lat", -90.0, 90.0),
                "lon": num("lon", -180.0, 180.0), "alt_msl": num("alt_msl", -1000.0, 1e5)}
    if kind == "neutral":
        return {"kind": "neutral"}
    raise ValueError(f"kind must be 'angles', 'location' or 'neutral'; got {kind!r}")


class StatusServer:
    """Serve the live page and its data (see the module docstring).

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port, see :attr:`port`).
    token : str, optional
        The secret every request must carry; default a fresh random one (:attr:`token`).
    max_connections, max_streams : int
        :data:`MAX_CONNECTIONS`, :data:`MAX_STREAMS` unless told.
    log : callable, optional
        ``log(line)`` for each bad request (at most :data:`MAX_LOG_LINES`); None: silent.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, token: str | None = None, *,
                 max_connections: int = MAX_CONNECTIONS, max_streams: int = MAX_STREAMS,
                 idle_timeout: float = IDLE_TIMEOUT, log=None):
        self.token = token or secrets.token_urlsafe(16)
        self._snapshot: bytes = b"{}"
        self._version = 0
        self._cond = threading.Condition()
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self.rejected_posts = 0
        self.rejected_requests = 0  #: no token, foreign Host/Origin, malformed, over the limit
        self.closing = False
        self._log = log
        self._log_lines = 0
        self._slots = threading.BoundedSemaphore(max_connections)
        self._streams = threading.BoundedSemaphore(max_streams)
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            default_request_version = "HTTP/1.0"  # a garbage request line: a real 400 reply
            timeout = idle_timeout

            def log_message(self, fmt, *args):  # quiet: the status line is the service's
                pass

            def log_error(self, fmt, *args):  # http.server's own 400s (bad request line...)
                server._bad(self.client_address, fmt % args)

            def _authorised(self) -> bool:
                """Host, Origin and token checked; the refusal sent where they fail."""
                if not _host_ok(self.headers.get("Host"), server.port, server._allowed):
                    self._refuse(403, "foreign Host header")
                    return False
                origin = self.headers.get("Origin")
                if origin is not None and not (
                        origin.lower().startswith("http://") and
                        _host_ok(origin[7:], server.port, server._allowed)):
                    self._refuse(403, "foreign Origin header")
                    return False
                if self.command == "POST":
                    return True  # the token is in the body
                if server._token_ok(self._token()):
                    return True
                self._refuse(401, "token missing or wrong: open the URL steadyaim serve "
                                  "printed")
                return False

            def _token(self) -> str | None:
                q = self.path.partition("?")[2]
                for part in q.split("&"):
                    k, _, v = part.partition("=")
                    if k == "token":
                        return v
                auth = self.headers.get("Authorization", "")
                if auth.startswith("Bearer "):
                    return auth[7:].strip()
                for c in self.headers.get("Cookie", "").split(";"):
                    k, _, v = c.strip().partition("=")
                    if k == COOKIE:
                        return v
                return None

            def _refuse(self, code, why):
                with server._lock:
                    server.rejected_requests += 1
                self._send(code, json.dumps({"error": why}).encode())

            def _send(self, code, body: bytes, ctype="application/json", close=False):
                """The answer; ``close`` (or a POST whose body was not read: its bytes
                must not be taken for the next request) closes the connection after it."""
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.send_header("X-Content-Type-Options", "nosniff")
                if close or (self.command == "POST" and not self._body_read):
                    self.send_header("Connection", "close")  # sets close_connection
                self.end_headers()
                self.wfile.write(body)

            def send_response(self, code, message=None):
                self._answered = True  # a status line went out: no second one on a failure
                super().send_response(code, message)

            def handle_one_request(self):
                """http.server's, with every request answered: a request cut by the idle
                timeout gets a 408, a failure of a handler a 500 (each one log line); a
                connection that sent nothing is closed quietly (browsers open spare ones)."""
                self._answered = self._body_read = False
                self.command = self.requestline = ""
                self.request_version = "HTTP/1.0"
                try:
                    if not self.rfile.peek(1):  # the client closed the connection
                        self.close_connection = True
                        return
                except (TimeoutError, OSError):  # idle (kept alive, or never used)
                    self.close_connection = True
                    return
                try:
                    self.raw_requestline = self.rfile.readline(65537)
                    if len(self.raw_requestline) > 65536:
                        self.send_error(414)
                        return
                    if not self.parse_request():
                        return  # http.server sent its 400 (and logged one line)
                    method = getattr(self, "do_" + self.command, None)
                    if method is None:
                        self.send_error(501, f"Unsupported method ({self.command[:20]!r})")
                        return
                    method()
                    self.wfile.flush()
                except TimeoutError:
                    self._fail(408, "request timed out (incomplete request)")
                except (ConnectionError, BrokenPipeError):
                    self.close_connection = True
                except Exception as e:  # a bug: one line, an answer, the server stays up
                    self._fail(500, f"internal error: {type(e).__name__}: {e}")

            def _fail(self, code, why):
                self.close_connection = True
                server._bad(self.client_address, why)
                if self._answered:
                    return
                try:
                    self._send(code, json.dumps({"error": why.split(":")[0]}).encode(),
                               close=True)
                    self.wfile.flush()
                except OSError:
                    pass

            def do_GET(self):  # noqa: N802 - http.server's naming
                if not self._authorised():
                    return
                path, _, query = self.path.partition("?")
                if path in ("/", "/index.html") and "token=" in query:
                    # the printed URL: the token becomes a cookie, the address bar loses it
                    self.send_response(303)
                    self.send_header("Location", "/")
                    self.send_header("Set-Cookie", f"{COOKIE}={server.token}; HttpOnly; "
                                     "SameSite=Strict; Path=/")
                    self.send_header("Content-Length", "0")
                    self.send_header("Cache-Control", "no-store")
                    self.end_headers()
                elif path in ("/", "/index.html"):
                    self._send(200, PAGE.encode(), "text/html; charset=utf-8")
                elif path == "/status.json":
                    self._send(200, server._snapshot)
                elif path == "/events":
                    if not server._streams.acquire(blocking=False):
                        self._refuse(503, "too many event streams")
                        return
                    try:
                        self._events()
                    finally:
                        server._streams.release()
                else:
                    self._send(404, b'{"error": "not found"}')

            def _events(self):
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-store")
                self.send_header("Connection", "close")
                self.end_headers()
                self.close_connection = True
                seen = -1
                end = time.monotonic() + SSE_MAX_S
                try:
                    while not server.closing and time.monotonic() < end:
                        with server._cond:
                            if server._version == seen:
                                server._cond.wait(timeout=1.0)
                            data, seen = server._snapshot, server._version
                        self.wfile.write(b"data: " + data + b"\n\n")
                        self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError, OSError):
                    pass

            def do_POST(self):  # noqa: N802
                if not self._authorised():
                    return
                path = self.path.split("?", 1)[0]
                if path != "/target":
                    self._send(404, b'{"error": "not found"}')
                    return
                n = content_length(self.headers.get_all("Content-Length") or [])
                if not 0 < n <= MAX_BODY:
                    server.rejected_posts += 1
                    self._send(413 if n > MAX_BODY else 400,
                               b'{"error": "body missing or too large (Content-Length must '
                               b'be one decimal number of at most 4096 bytes)"}')
                    return
                timed_out = False
                try:
                    raw = self.rfile.read(n)
                except TimeoutError:  # the client stopped sending
                    raw, timed_out = b"", True
                except OSError:  # a reset
                    raw = b""
                self._body_read = True
                if len(raw) < n:
                    server.rejected_posts += 1
                    server._bad(self.client_address, f"truncated body ({len(raw)} of {n} bytes"
                                + (", timed out)" if timed_out else ")"))
                    self._send(408 if timed_out else 400, b'{"error": "truncated body"}',
                               close=True)
                    return
                try:
                    check_nesting(raw.decode("utf-8", "replace"), "the body", lang="json")
                    body = json.loads(raw)
                    if not isinstance(body, dict):
                        raise ValueError("a JSON object is expected")
                except RecursionError:  # a nesting the scan missed (a UTF-16 body)
                    server.rejected_posts += 1
                    self._send(400, b'{"error": "bad JSON: nested too deep"}')
                    return
                except ValueError as e:
                    server.rejected_posts += 1
                    self._send(400, json.dumps({"error": f"bad JSON: {e}"}).encode())
                    return
                tok = body.get("token")
                if tok is None:
                    tok = self._token()  # the page's cookie (SameSite=Strict, Origin checked)
                if not server._token_ok(tok):
                    server.rejected_posts += 1
                    self._send(403, b'{"error": "wrong or missing token"}')
                    return
                try:
                    cmd = _target_command(body)
                except ValueError as e:
                    server.rejected_posts += 1
                    self._send(400, json.dumps({"error": str(e)}).encode())
                    return
                reply: queue.SimpleQueue = queue.SimpleQueue()
                server._commands.put((cmd, reply))
                try:
                    code, msg = reply.get(timeout=2.0)
                except queue.Empty:
                    code, msg = 503, "the service did not take the command in time"
                self._send(code, json.dumps({"result": msg, **cmd}).encode())

        self.httpd = _BoundedHTTPServer((host, port), Handler, self)
        self.httpd.daemon_threads = True
        bound_host, self.port = self.httpd.server_address[:2]
        # an AF_INET server's address is (str, int); typeshed also allows bytes (AF_UNIX)
        assert isinstance(bound_host, str)
        self.host = bound_host
        self._allowed = allowed_hosts(host if host == "localhost" else bound_host, self.port)
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="steadyaim-http",
                                        kwargs={"poll_interval": 0.2}, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def login_url(self) -> str:
        """:attr:`url` with the token: visiting it sets the cookie."""
        return f"{self.url}?token={self.token}"

    def _token_ok(self, tok) -> bool:
        # surrogatepass: a JSON body may carry a lone surrogate ("\\ud800"), no error
        return isinstance(tok, str) and hmac.compare_digest(
            tok.encode("utf-8", "surrogatepass"), self.token.encode("utf-8", "surrogatepass"))

    def _bad(self, client_address, what: str) -> None:
        """One line for a bad request (the first :data:`MAX_LOG_LINES`), counted."""
        with self._lock:
            self.rejected_requests += 1
            self._log_lines += 1
            n = self._log_lines
        if self._log is None or n > MAX_LOG_LINES:
            return
        client = client_address[0] if client_address else "?"
        # one short printable line, whatever the request held (a 64 KiB path, control bytes)
        what = what if what.isprintable() and what.isascii() else ascii(what)[1:-1]
        if len(what) > MAX_LOG_CHARS:
            what = what[:MAX_LOG_CHARS] + f"... ({len(what)} characters)"
        line = f"http: {client}: {what}"
        if n == MAX_LOG_LINES:
            line += " (further bad requests are only counted)"
        self._log(line)

    def publish(self, snapshot: dict) -> None:
        """Make ``snapshot`` (plain JSON types) the page's current data."""
        data = json.dumps(finite(snapshot), allow_nan=False, default=str).encode()
        with self._cond:
            self._snapshot = data
            self._version += 1
            self._cond.notify_all()

    def commands(self):
        """Queued page commands: ``(command dict, reply(code, text))`` pairs, never blocking."""
        while True:
            try:
                cmd, q = self._commands.get_nowait()
            except queue.Empty:
                return
            yield cmd, (lambda code, text, q=q: q.put((code, text)))

    def close(self) -> None:
        self.closing = True
        with self._cond:
            self._cond.notify_all()
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=2.0)


class _BoundedHTTPServer(ThreadingHTTPServer):
    """``ThreadingHTTPServer`` with at most ``owner``'s slots of threads: a connection
    beyond them is answered 503 and closed at once; a handler's failure is one log line."""

    request_queue_size = 128  # a burst of connections waits in the kernel, not in SYN retries

    def __init__(self, addr, handler, owner: StatusServer):
        self.owner = owner
        super().__init__(addr, handler)

    def process_request(self, request, client_address):
        if not self.owner._slots.acquire(blocking=False):
            with self.owner._lock:
                self.owner.rejected_requests += 1
            try:
                request.setblocking(False)
                request.send(b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\n"
                             b"Connection: close\r\n\r\n")
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except Exception:
            self.owner._slots.release()
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.owner._slots.release()

    def handle_error(self, request, client_address):
        import sys

        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError, OSError)):
            return  # the client went away or idled out: nothing to say
        self.owner._bad(client_address, f"{type(exc).__name__}: {exc}")


PAGE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>steadyaim serve — live</title>
<link rel="icon" href="data:,">
<style>
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;
max-width:1260px;padding:4px 10px;color:#111;background:#fff}
h1{font-size:1.1rem;margin:.2rem 0;display:inline-block} h2{font-size:.95rem;margin:.4rem 0 .2rem}
header p{display:inline-block;margin:0 0 0 1em;font-size:.85rem}
.grid{display:grid;grid-template-columns:1fr 1.1fr 1fr;gap:10px}
@media (max-width:1000px){.grid{grid-template-columns:1fr}}
table{border-collapse:collapse;font-size:.8rem;width:100%}
th,td{border:1px solid #bbb;padding:1px 5px;text-align:left}
th{background:#f0f0f0}
td.num{font-family:ui-monospace,monospace;text-align:right}
.state-up::before{content:"\25CF  ";color:#1a7f37}
.state-down::before{content:"\25CB  ";color:#b42318}
#conn{font-weight:600} svg{border:1px solid #bbb;background:#fafafa}
#plot{width:100%;height:170px} #topview{display:block;width:290px;height:290px;margin:0 auto}
.inst{display:flex;gap:6px;align-items:center} .inst svg{width:110px;height:110px}
.inst table{flex:1}
form{font-size:.8rem} fieldset{border:1px solid #bbb;margin:0 0 4px 0;padding:2px 6px}
label{display:inline-block;min-width:6.5em} input{width:8em}
#cmd-result{font-size:.8rem;min-height:1.1em;margin:2px 0}
#btn-neutral{font-size:1rem;font-weight:700;padding:6px 14px;margin:4px 0;color:#fff;
background:#b42318;border:2px solid #7a1a12;border-radius:4px;cursor:pointer}
#statustext td{font-size:.75rem} tr.sev-warn td{background:#fff4cc}
tr.sev-error td{background:#fbd5d0;font-weight:600}
#statustext td.level{white-space:nowrap}
.axis{font-size:10px;fill:#333} .grid-line{stroke:#ccc;stroke-width:1}
</style></head><body>
<header><h1>steadyaim serve — live status</h1>
<p>Connection to the service: <span id="conn" role="status" aria-live="polite">connecting…</span>
— updated <span id="age">–</span></p></header>
<main class="grid">
<section aria-labelledby="h-veh"><h2 id="h-veh">Vehicle</h2>
<div class="inst">
<svg id="adi" role="img" aria-label="attitude indicator: roll and pitch" viewBox="-50 -50 100 100">
<defs><clipPath id="adi-clip"><circle r="48"/></clipPath></defs>
<g clip-path="url(#adi-clip)"><g id="adi-horizon">
<rect x="-150" y="-150" width="300" height="150" fill="#8ec5ea"/>
<rect x="-150" y="0" width="300" height="150" fill="#b98a56"/>
<line x1="-150" y1="0" x2="150" y2="0" stroke="#fff" stroke-width="1.5"/>
<line x1="-12" y1="-20" x2="12" y2="-20" stroke="#fff"/><line x1="-12" y1="20" x2="12" y2="20"
stroke="#fff"/><text x="14" y="-17" font-size="8" fill="#fff">10</text>
<text x="14" y="23" font-size="8" fill="#fff">−10</text></g></g>
<circle r="48" fill="none" stroke="#333" stroke-width="2"/>
<path d="M-30 0 H-10 L0 8 L10 0 H30" fill="none" stroke="#ffbf00" stroke-width="3"/>
<circle r="2" fill="#ffbf00"/></svg>
<svg id="compass" role="img" aria-label="heading: vehicle nose and gimbal azimuth"
viewBox="-50 -50 100 100"><circle r="46" fill="#fff" stroke="#333" stroke-width="2"/>
<text x="0" y="-34" text-anchor="middle" font-size="11" font-weight="700">N</text>
<text x="37" y="4" text-anchor="middle" font-size="10">E</text>
<text x="0" y="42" text-anchor="middle" font-size="10">S</text>
<text x="-37" y="4" text-anchor="middle" font-size="10">W</text>
<g id="compass-los" transform="rotate(0)"><line x1="0" y1="0" x2="0" y2="-40" stroke="#1f4e9c"
stroke-width="2" stroke-dasharray="4 2"/></g>
<g id="compass-nose" transform="rotate(0)"><path d="M0 -30 L7 10 L0 4 L-7 10 Z" fill="#111"/></g>
</svg>
<table aria-label="vehicle attitude, degrees"><tbody>
<tr><th scope="row">heading [°]</th><td id="att-heading" class="num">–</td></tr>
<tr><th scope="row">pitch [°]</th><td id="att-pitch" class="num">–</td></tr>
<tr><th scope="row">roll [°]</th><td id="att-roll" class="num">–</td></tr>
</tbody></table></div>
<div style="font-size:.7rem">black: the nose; blue dashed: the gimbal's azimuth</div>
<h2 id="h-st">Autopilot messages (STATUSTEXT)</h2>
<table aria-labelledby="h-st"><thead><tr><th scope="col">age [s]</th><th scope="col">level</th>
<th scope="col">text</th></tr></thead><tbody id="statustext"></tbody></table>
<h2 id="h-links">Links</h2>
<table aria-label="links"><thead><tr><th scope="col">link</th><th scope="col">state</th>
<th scope="col">received</th><th scope="col">rejected</th></tr></thead>
<tbody id="links"></tbody></table>
<h2>Control</h2>
<table aria-label="control"><tbody>
<tr><th scope="row">mode</th><td id="mode">–</td></tr>
<tr><th scope="row">primary controller</th><td id="primary">–</td></tr>
<tr><th scope="row">vehicle attitude</th><td id="attitude">–</td></tr>
<tr><th scope="row">attitude delay</th><td id="delay" class="num">–</td></tr>
<tr><th scope="row">set-points / s</th><td id="sprate" class="num">–</td></tr>
<tr><th scope="row">denied commands</th><td id="denied" class="num">–</td></tr>
<tr><th scope="row">rejected page requests</th><td id="rejposts" class="num">–</td></tr>
</tbody></table></section>
<section aria-labelledby="h-top"><h2 id="h-top">Top view (north up, metres from
<span id="tv-origin">–</span>)</h2>
<svg id="topview" role="img" aria-label="top view of vehicle, target and line of sight"
viewBox="0 0 300 300">
<line x1="0" y1="150" x2="300" y2="150" class="grid-line"/>
<line x1="150" y1="0" x2="150" y2="300" class="grid-line"/>
<g id="tv-home"><circle r="5" fill="none" stroke="#555" stroke-width="1.5"/>
<text x="7" y="12" class="axis">H</text></g>
<line id="tv-tgtline" x1="0" y1="0" x2="0" y2="0" stroke="#999" stroke-width="1"
stroke-dasharray="3 3" visibility="hidden"/>
<line id="tv-los" x1="0" y1="0" x2="0" y2="0" stroke="#1f4e9c" stroke-width="2"
visibility="hidden"/>
<g id="tv-target" visibility="hidden"><path d="M-7 -7 L7 7 M-7 7 L7 -7" stroke="#b42318"
stroke-width="2.5"/><circle r="9" fill="none" stroke="#b42318"/></g>
<g id="tv-vehicle" visibility="hidden"><path d="M0 -11 L7 8 L0 4 L-7 8 Z" fill="#111"/></g>
<g transform="translate(282 24)"><path d="M0 -16 L5 -4 L-5 -4 Z" fill="#111"/>
<text x="0" y="8" text-anchor="middle" font-size="11" font-weight="700">N</text></g>
<line id="tv-scale" x1="10" y1="288" x2="60" y2="288" stroke="#111" stroke-width="3"/>
<text id="tv-scale-label" x="10" y="280" class="axis">–</text></svg>
<table aria-label="top view positions, metres east, north, up"><thead><tr><th scope="col"></th>
<th scope="col">east [m]</th><th scope="col">north [m]</th><th scope="col">up [m]</th></tr>
</thead><tbody>
<tr><th scope="row">vehicle</th><td id="tv-v-e" class="num">–</td><td id="tv-v-n" class="num">–</td>
<td id="tv-v-u" class="num">–</td></tr>
<tr><th scope="row">target</th><td id="tv-t-e" class="num">–</td><td id="tv-t-n" class="num">–</td>
<td id="tv-t-u" class="num">–</td></tr>
</tbody></table>
<h2 id="h-gimbal">Gimbal</h2>
<table aria-label="gimbal angles, degrees"><thead><tr><th scope="col"></th>
<th scope="col">pitch [°]</th><th scope="col">yaw [°]</th></tr></thead><tbody>
<tr><th scope="row">wanted line of sight (earth)</th><td id="los-pitch" class="num">–</td>
<td id="los-yaw" class="num">–</td></tr>
<tr><th scope="row">reported boresight (earth)</th><td id="bs-el" class="num">–</td>
<td id="bs-az" class="num">–</td></tr>
<tr><th scope="row">reported by device (<span id="rep-frame">–</span>)</th>
<td id="rep-pitch" class="num">–</td><td id="rep-yaw" class="num">–</td></tr>
<tr><th scope="row">joint set-point (turntable)</th><td id="cmd-pitch" class="num">–</td>
<td id="cmd-yaw" class="num">–</td></tr>
<tr><th scope="row">error vs wanted line of sight [°]</th><td id="err" class="num"
colspan="2">–</td></tr>
</tbody></table>
<h2>Positions</h2>
<table aria-label="positions"><thead><tr><th scope="col"></th><th scope="col">lat [°]</th>
<th scope="col">lon [°]</th><th scope="col">alt MSL [m]</th></tr></thead><tbody>
<tr><th scope="row">vehicle</th><td id="v-lat" class="num">–</td><td id="v-lon" class="num">–</td>
<td id="v-alt" class="num">–</td></tr>
<tr><th scope="row">target</th><td id="t-lat" class="num">–</td><td id="t-lon" class="num">–</td>
<td id="t-alt" class="num">–</td></tr>
</tbody></table></section>
<section aria-labelledby="h-err"><h2 id="h-err">Pointing error against the target, last minute</h2>
<p style="margin:0;font-size:.85rem">now: <span id="terr" class="num">–</span> °
<span id="clip-note" style="font-size:.75rem"></span></p>
<svg id="plot" role="img" aria-label="angle between the boresight and the target over the last
minute, log scale 0.01 to 10 degrees" viewBox="0 0 400 170">
<g id="plot-grid"></g>
<polyline id="line" fill="none" stroke="#1f4e9c" stroke-width="1.5" points=""/>
<path id="clipped-hi" fill="#b42318" d=""/><path id="clipped-lo" fill="#777" d=""/>
<text class="axis" x="2" y="10">error [°], log scale</text>
<text class="axis" x="220" y="166" text-anchor="middle">time [s]</text></svg>
<h2 id="h-stop">Stop</h2>
<button id="btn-neutral" type="button" aria-describedby="stop-help">NEUTRAL / STOP</button>
<div id="stop-help" style="font-size:.75rem">the gimbal to its neutral position (forward,
level), as the manager's own control (refused while a MAVLink controller is primary)</div>
<h2 id="h-set">Set the target</h2>
<form id="f-angles" aria-labelledby="h-set"><fieldset><legend>Angles (earth frame)</legend>
<label for="in-pitch">pitch [°]</label><input id="in-pitch" type="number" step="0.1" min="-90"
max="90" required><br><label for="in-yaw">yaw [°]</label><input id="in-yaw" type="number"
step="0.1" min="-360" max="360" required><br><button type="submit">point</button></fieldset></form>
<form id="f-loc"><fieldset><legend>Location</legend>
<label for="in-lat">lat [°]</label><input id="in-lat" type="number" step="any" required><br>
<label for="in-lon">lon [°]</label><input id="in-lon" type="number" step="any" required><br>
<label for="in-alt">alt MSL [m]</label><input id="in-alt" type="number" step="any" required><br>
<button type="submit">point at location</button></fieldset></form>
<label for="in-token">token</label><input id="in-token" type="password" autocomplete="off"
aria-describedby="tok-help"><div id="tok-help" style="font-size:.75rem">printed by
<code>steadyaim serve</code> at start-up (not needed when the page was opened from the
printed URL)</div>
<p id="cmd-result" role="status" aria-live="polite"></p></section>
</main>
<script>
(function(){
  function $(id){ return document.getElementById(id); }
  function ok(v){ return v !== null && v !== undefined && isFinite(v); }
  function f(v, d){  // '–' for none; never '-0.0'
    if (!ok(v)) return '–';
    var s = Number(v).toFixed(d);
    return /^-0\.?0*$/.test(s) ? s.slice(1) : s;
  }
  function show(el, on){ el.setAttribute('visibility', on ? 'visible' : 'hidden'); }
  // the error chart: log scale, fixed (ERR_LO..ERR_HI degrees), the last 60 s
  var ERR_LO = 0.01, ERR_HI = 10, PX0 = 34, PX1 = 396, PY0 = 18, PY1 = 150;
  function ey(e){
    var l = Math.log10(Math.min(Math.max(e, ERR_LO), ERR_HI));
    return PY1 - (PY1 - PY0) * (l - Math.log10(ERR_LO)) / Math.log10(ERR_HI / ERR_LO);
  }
  function tx(age){ return PX1 - (PX1 - PX0) * age / 60; }
  (function grid(){
    var g = '';
    [0.01, 0.1, 1, 10].forEach(function(v){
      var y = ey(v).toFixed(1);
      g += '<line class="grid-line" x1="' + PX0 + '" x2="' + PX1 + '" y1="' + y + '" y2="' + y +
        '"/><text class="axis" x="' + (PX0 - 3) + '" y="' + (Number(y) + 3) +
        '" text-anchor="end">' + v + '</text>';
    });
    [60, 30, 0].forEach(function(a){
      var x = tx(a).toFixed(1);
      g += '<line class="grid-line" y1="' + PY0 + '" y2="' + PY1 + '" x1="' + x + '" x2="' + x +
        '"/><text class="axis" y="' + (PY1 + 11) + '" x="' + x + '" text-anchor="middle">' +
        (a ? '−' + a : '0') + '</text>';
    });
    $('plot-grid').innerHTML = g;
  })();
  function nice(x){  // the 1-2-5 step at or above x
    var p = Math.pow(10, Math.floor(Math.log10(x))), m = x / p;
    return (m <= 1 ? 1 : m <= 2 ? 2 : m <= 5 ? 5 : 10) * p;
  }
  function topview(s){
    var tv = s.top_view || {}, v = tv.vehicle_enu_m, t = tv.target_enu_m;
    var b = tv.boresight_deg, a = s.vehicle_attitude_deg;
    $('tv-origin').textContent = tv.origin || '–';
    [['v', v], ['t', t]].forEach(function(p){
      ['e', 'n', 'u'].forEach(function(k, i){
        $('tv-' + p[0] + '-' + k).textContent = p[1] ? f(p[1][i], 1) : '–';
      });
    });
    var svg = $('topview');
    if (!v){ ['tv-vehicle', 'tv-target', 'tv-los', 'tv-tgtline'].forEach(function(id){
      show($(id), false); }); return; }
    var pts = [[0, 0], v].concat(t ? [t] : []);
    var e0 = Math.min.apply(null, pts.map(function(p){ return p[0]; }));
    var e1 = Math.max.apply(null, pts.map(function(p){ return p[0]; }));
    var n0 = Math.min.apply(null, pts.map(function(p){ return p[1]; }));
    var n1 = Math.max.apply(null, pts.map(function(p){ return p[1]; }));
    var half = nice(Math.max(10, 0.6 * Math.max(e1 - e0, n1 - n0)));  // metres, centre to edge
    var mpp = half / 150, ce = (e0 + e1) / 2, cn = (n0 + n1) / 2;
    function X(e){ return 150 + (e - ce) / mpp; }
    function Y(n){ return 150 - (n - cn) / mpp; }
    svg.setAttribute('data-m-per-unit', String(mpp));
    svg.setAttribute('data-centre-enu', ce + ',' + cn);
    $('tv-home').setAttribute('transform', 'translate(' + X(0).toFixed(1) + ' ' +
      Y(0).toFixed(1) + ')');
    var vx = X(v[0]), vy = Y(v[1]);
    $('tv-vehicle').setAttribute('transform', 'translate(' + vx.toFixed(1) + ' ' + vy.toFixed(1) +
      ') rotate(' + (a ? a.heading : 0).toFixed(1) + ')');
    show($('tv-vehicle'), true);
    var tl = $('tv-tgtline');
    if (t){
      $('tv-target').setAttribute('transform', 'translate(' + X(t[0]).toFixed(1) + ' ' +
        Y(t[1]).toFixed(1) + ')');
      tl.setAttribute('x1', vx.toFixed(1)); tl.setAttribute('y1', vy.toFixed(1));
      tl.setAttribute('x2', X(t[0]).toFixed(1)); tl.setAttribute('y2', Y(t[1]).toFixed(1));
    }
    show($('tv-target'), !!t); show(tl, !!t);
    var los = $('tv-los');
    if (b){
      var r = t ? Math.max(Math.hypot(t[0] - v[0], t[1] - v[1]) / mpp, 40) : 100;
      var az = b.azimuth * Math.PI / 180;
      los.setAttribute('x1', vx.toFixed(1)); los.setAttribute('y1', vy.toFixed(1));
      los.setAttribute('x2', (vx + r * Math.sin(az)).toFixed(1));
      los.setAttribute('y2', (vy - r * Math.cos(az)).toFixed(1));
    }
    show(los, !!b);
    var bar = nice(half / 2.5);  // the scale bar: a round length near 40 % of the half-width
    bar = bar / mpp > 120 ? bar / 2 : bar;
    $('tv-scale').setAttribute('x2', (10 + bar / mpp).toFixed(1));
    $('tv-scale-label').textContent = bar + ' m';
  }
  function instruments(s){
    var a = s.vehicle_attitude_deg, b = (s.top_view || {}).boresight_deg;
    $('att-heading').textContent = a ? f(a.heading, 1) : '–';
    $('att-pitch').textContent = a ? f(a.pitch, 1) : '–';
    $('att-roll').textContent = a ? f(a.roll, 1) : '–';
    if (a){
      var p = Math.max(-45, Math.min(45, a.pitch));
      $('adi-horizon').setAttribute('transform', 'rotate(' + (-a.roll).toFixed(1) +
        ') translate(0 ' + (2 * p).toFixed(1) + ')');  // 2 units per degree of pitch
      $('compass-nose').setAttribute('transform', 'rotate(' + a.heading.toFixed(1) + ')');
    }
    if (b) $('compass-los').setAttribute('transform', 'rotate(' + b.azimuth.toFixed(1) + ')');
    $('bs-az').textContent = b ? f(b.azimuth, 2) : '–';
    $('bs-el').textContent = b ? f(b.elevation, 2) : '–';
  }
  function statustexts(s){
    var tb = $('statustext'), list = (s.autopilot_statustext || []).slice(-8).reverse();
    var rows = list.map(function(m){
      var tr = document.createElement('tr');  // the autopilot's text: textContent, never HTML
      tr.className = m.severity <= 3 ? 'sev-error' : (m.severity === 4 ? 'sev-warn' : '');
      [[f(m.age_s, 0), 'num'], [m.level, 'level'], [m.text, '']].forEach(function(c){
        var td = document.createElement('td'); td.textContent = c[0]; td.className = c[1];
        tr.appendChild(td);
      });
      return tr;
    });
    tb.replaceChildren.apply(tb, rows);
  }
  function chart(s){
    var h = s.error_history || [], now = s.uptime_s || 0, pts = [], hi = '', lo = '', nh = 0,
      nl = 0;
    h.forEach(function(e){
      if (!ok(e[1]) || now - e[0] > 60) return;
      var x = tx(now - e[0]).toFixed(1), y = ey(e[1]).toFixed(1);
      pts.push(x + ',' + y);
      if (e[1] > ERR_HI){ nh++; hi += 'M' + x + ' ' + y + 'l-2.5 4h5z'; }  // clipped: ▲ red
      else if (e[1] < ERR_LO){ nl++; lo += 'M' + x + ' ' + y + 'l-2.5 -4h5z'; }  // ▼ grey
    });
    $('line').setAttribute('points', pts.join(' '));
    $('clipped-hi').setAttribute('d', hi);
    $('clipped-lo').setAttribute('d', lo);
    $('terr').textContent = f(s.target_error_deg, 3);
    $('clip-note').textContent = '(log scale ' + ERR_LO + '–' + ERR_HI + ' °' +
      (nh ? '; ' + nh + ' above, red ▲ at the top' : '') +
      (nl ? '; ' + nl + ' below, grey ▼ at the bottom' : '') + ')';
  }
  var last = 0;
  function render(s){
    last = Date.now();
    var rows = '';
    Object.keys(s.links || {}).forEach(function(name){
      var l = s.links[name];
      var rej = (l.unsigned_dropped || 0) + (l.badsig_dropped || 0) + (l.bad_frames || 0);
      rows += '<tr><td>' + name + '</td><td class="' + (l.connected ? 'state-up' : 'state-down') +
        '">' + (l.connected ? 'up' : 'down') + '</td><td class="num">' + (l.rx_msgs || 0) +
        '</td><td class="num">' + rej + '</td></tr>';
    });
    $('links').innerHTML = rows;
    $('mode').textContent = s.mode || '–';
    var p = s.primary || [0, 0];
    $('primary').textContent = (p[0] || p[1]) ?
      ('system ' + p[0] + ', component ' + p[1]) : 'none';
    $('attitude').textContent = s.attitude_lost ? 'LOST (holding)' :
      ('ok: ' + (s.attitude_source || ''));
    $('delay').textContent = s.attitude_delay_ms === null ? '–' :
      f(s.attitude_delay_ms, 1) + ' ms';
    $('sprate').textContent = f(s.setpoint_rate_hz, 0);
    $('denied').textContent = s.denied;
    $('rejposts').textContent = s.rejected_page_requests;
    var j = s.joint_setpoint_deg || [null, null];
    $('cmd-yaw').textContent = f(j[0], 2); $('cmd-pitch').textContent = f(j[1], 2);
    var r = s.reported_gimbal_deg || {};
    $('rep-pitch').textContent = f(r.pitch, 2); $('rep-yaw').textContent = f(r.yaw, 2);
    $('rep-frame').textContent = r.yaw_frame ? ('yaw in ' + r.yaw_frame + ' frame') : 'none yet';
    var w = s.wanted_los_deg || {};
    $('los-pitch').textContent = f(w.pitch, 2); $('los-yaw').textContent = f(w.yaw, 2);
    $('err').textContent = f(s.pointing_error_deg, 3);
    var v = s.vehicle || {};
    $('v-lat').textContent = f(v.lat, 6); $('v-lon').textContent = f(v.lon, 6);
    $('v-alt').textContent = f(v.alt_msl, 1);
    var t = s.target || {};
    $('t-lat').textContent = f(t.lat, 6); $('t-lon').textContent = f(t.lon, 6);
    $('t-alt').textContent = f(t.alt_msl, 1);
    instruments(s); topview(s); statustexts(s); chart(s);
    document.body.setAttribute('data-uptime', String(s.uptime_s));
    var n = Number(document.body.getAttribute('data-updates') || 0) + 1;
    document.body.setAttribute('data-updates', String(n));
  }
  function connect(){
    var es = new EventSource('/events');
    es.onopen = function(){ $('conn').textContent = 'connected'; };
    es.onmessage = function(ev){ try { render(JSON.parse(ev.data)); } catch (e) {
      console.error('render: ' + e); } };
    es.onerror = function(){ $('conn').textContent = 'disconnected — retrying'; };
  }
  setInterval(function(){
    $('age').textContent = last ? ((Date.now() - last) / 1000).toFixed(1) + ' s ago' : '–';
  }, 250);
  function post(body){
    var tok = $('in-token').value;
    if (tok) body.token = tok;  // else the cookie set by the printed URL
    fetch('/target', {method: 'POST', headers: {'Content-Type': 'application/json'},
                      body: JSON.stringify(body)})
      .then(function(r){ return r.json().then(function(j){ return [r.status, j]; }); })
      .then(function(a){
        $('cmd-result').textContent = (a[0] === 200 ? 'accepted: ' : 'refused (' + a[0] + '): ')
          + (a[1].result || a[1].error);
      })
      .catch(function(e){ $('cmd-result').textContent = 'failed: ' + e; });
  }
  $('f-angles').addEventListener('submit', function(ev){ ev.preventDefault();
    post({kind: 'angles', pitch_deg: Number($('in-pitch').value),
          yaw_deg: Number($('in-yaw').value)}); });
  $('f-loc').addEventListener('submit', function(ev){ ev.preventDefault();
    post({kind: 'location', lat: Number($('in-lat').value), lon: Number($('in-lon').value),
          alt_msl: Number($('in-alt').value)}); });
  $('btn-neutral').addEventListener('click', function(){ post({kind: 'neutral'}); });
  connect();
})();
</script>
</body></html>
"""
