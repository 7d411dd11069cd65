"""Links: one MAVLink byte stream each, non-blocking, with its own fuzz-safe parser.

URL forms (pymavlink's):

``udpin:HOST:PORT`` (also ``udp:``)
    bind and listen; replies go to every peer heard (at most :data:`MAX_UDP_PEERS`) within
    the last ``peer_timeout`` s (:data:`UDP_PEER_TIMEOUT` unless told; ``steadyaim serve
    --udp-peer-timeout``): a peer silent for longer expires and is sent nothing more.
    Port 0 (also for ``tcpin``): the system picks a free port; :attr:`Link.port` is the
    one bound (``steadyaim serve`` prints it), so no port has to be guessed free.
``udpout:HOST:PORT``
    send to HOST:PORT from an ephemeral port; replies are read from it, and only from
    HOST:PORT: a datagram from any other address is dropped and counted
    (``foreign_dropped``).
``tcp:HOST:PORT``
    TCP client: the server must answer at start-up (a refused or unanswered connection is
    a :class:`LinkError`, within :data:`CONNECT_TIMEOUT` s); it reconnects every second
    when the server goes away later.
``tcpin:HOST:PORT``
    TCP server; every accepted client is a peer.
``/dev/ttyXXX[:BAUD]`` (also ``serial:/dev/ttyXXX:BAUD``)
    a serial port in raw mode (default 57600 baud). It must be a character device that is
    a terminal (a tty): ``/dev/null``, ``/dev/zero``, a FIFO or a regular file (a user's CSV
    once received MAVLink) is a :class:`LinkError` (:func:`check_serial_device`).

Every failure to open a link is a :class:`LinkError` (a ``ValueError``) carrying the URL.

Frames a caller does not read are not decoded (:meth:`Link.decode_only`, which ``steadyaim
serve`` sets to the types its components read): each is a :class:`RawFrame` (type, source and
target ids, the bytes), taken from the stream by pymavlink's framing rules with its CRC
checked (:func:`parse_frames`); a link with a signing key decodes every frame.

Nothing here blocks: reads take what the socket has (at most a byte budget per call,
so one flooded link cannot starve the others), writes that would block are dropped
and counted.
"""

from __future__ import annotations

import errno
import math
import os
import re
import select
import socket
import time
from dataclasses import dataclass, field

from .codec import mavlink2
from .signing import SigningState

__all__ = ["Link", "LinkError", "LinkStats", "RawFrame", "check_serial_device", "open_link",
           "parse_url", "parse_frames", "wait_readable", "CONNECT_TIMEOUT", "MAX_UDP_PEERS",
           "UDP_PEER_TIMEOUT"]

MAX_UDP_PEERS = 16
#: A udpin peer silent for this long (s) is no longer sent to.
UDP_PEER_TIMEOUT = 10.0
_READ_CHUNK = 65536
#: Seconds a ``tcp:`` link waits for its server at start-up.
CONNECT_TIMEOUT = 3.0


class LinkError(ValueError):
    """A link that cannot be opened (bind, connect, device); ``url`` is the link's URL."""

    def __init__(self, url: str, reason: str):
        super().__init__(f"link {url!r}: {reason}")
        self.url = url
        self.reason = reason


def check_serial_device(path: str, url: str | None = None, *, fd: int | None = None) -> None:
    """:class:`LinkError` unless ``path`` is a character device that is a terminal (a tty:
    a serial port, a USB adapter, a pty). ``fd``: the device already open (else it is
    opened to ask, which touches nothing: read-only, non-blocking, no controlling tty)."""
    import stat

    url = path if url is None else url
    try:
        st = os.stat(path)
    except OSError as e:
        raise LinkError(url, f"cannot open {path}: {e.strerror or e}") from None
    if not stat.S_ISCHR(st.st_mode):
        kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a directory" if stat.S_ISDIR(
            st.st_mode) else "a regular file" if stat.S_ISREG(st.st_mode) else "a socket"
            if stat.S_ISSOCK(st.st_mode) else "not a character device")
        raise LinkError(url, f"{path} is {kind}, not a serial port")
    if fd is not None:
        tty = os.isatty(fd)
    else:
        try:
            fd = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as e:
            raise LinkError(url, f"cannot open {path}: {e.strerror or e}") from None
        try:
            tty = os.isatty(fd)
        finally:
            os.close(fd)
    if not tty:
        raise LinkError(url, f"{path} is a character device but not a serial port (a tty)")


def wait_readable(links, timeout: float) -> None:
    """Wait at most ``timeout`` s until one of ``links`` has data (a link without sockets
    yet, e.g. an unconnected tcpout: sleep); an interrupted or closed socket ends the wait."""
    fds = [fd for ln in links for fd in ln.filenos()]
    if fds:
        try:
            select.select(fds, [], [], max(timeout, 0.0))
        except (InterruptedError, ValueError, OSError):
            pass
    elif timeout > 0:
        time.sleep(timeout)


def parse_url(url: str) -> tuple[str, str, int]:
    """``(kind, host_or_device, port_or_baud)`` of a link URL; ``ValueError`` naming it."""
    u = url.strip()
    if u.startswith("serial:"):
        u = u[len("serial:"):]
    if u.startswith("/") or u.upper().startswith("COM"):
        dev, _, baud = u.partition(":")
        try:
            b = int(baud) if baud else 57600
        except ValueError:
            raise ValueError(f"link {url!r}: baud rate must be an integer; got {baud!r}") from None
        return "serial", dev, b
    kind, sep, rest = u.partition(":")
    kind = kind.lower()
    if kind == "udp":
        kind = "udpin"
    if not sep or kind not in ("udpin", "udpout", "tcp", "tcpin"):
        raise ValueError(
            f"link {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
            "tcpin:HOST:PORT or /dev/DEVICE:BAUD")
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"link {url!r}: missing HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"link {url!r}: port must be an integer; got {port!r}") from None
    lo = 0 if kind in ("udpin", "tcpin") else 1  # a listener may ask for any free port
    if not lo <= p < 65536:
        raise ValueError(f"link {url!r}: port must be in {lo}..65535; got {p}")
    return kind, host, p


@dataclass
class LinkStats:
    """Counters of one link (since it was opened)."""

    rx_bytes: int = 0
    rx_msgs: int = 0
    tx_msgs: int = 0
    tx_dropped: int = 0
    bad_frames: int = 0  #: bad CRC, bad prefix, unknown id, truncated, malformed
    unsigned_dropped: int = 0  #: unsigned messages dropped by --require-signing
    badsig_dropped: int = 0  #: wrongly signed messages dropped by --require-signing
    identity_dropped: int = 0  #: messages claiming a component that lives on another link
    foreign_dropped: int = 0  #: udpout datagrams from an address other than the one sent to
    peers_expired: int = 0  #: udpin peers dropped after UDP_PEER_TIMEOUT s of silence
    last_rx: float = -1.0  #: time.monotonic() of the last good message (-1: never)
    by_type: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "by_type"}


class _Parser(mavlink2.MAVLink):
    """pymavlink's parser with the signature checked by the spec's rules (a
    :class:`~steadyaim.io.mavlink.signing.SigningState` shared by every parser of a service).

    * The time stamp is recorded only for a frame whose signature is right (pymavlink 2.4.x
      records it first, so one forged far-future frame locked the stream out).
    * A new stream is compared with the clock (pymavlink's receive-side time stamp starts at
      zero, so any old capture passed on a new connection).
    * A frame that carries a signature and fails the check is dropped on every link with
      the key, also where unsigned frames are allowed (pymavlink lets it through as
      "unsigned").
    """

    state: SigningState
    _sig_bad = False
    #: None: every frame decoded by pymavlink; a set of type names: only those decoded, the
    #: other good frames :class:`RawFrame` s (:func:`parse_frames`; unkeyed parsers only)
    decode_only: frozenset | None = None
    _raw_rest = b""  # the bytes of an incomplete frame (the raw parser's buffer)

    def decode(self, msgbuf):
        self._sig_bad = False
        return super().decode(msgbuf)

    def check_signature(self, msgbuf, srcSystem, srcComponent):
        import hashlib

        h = hashlib.new("sha256")
        h.update(self.signing.secret_key)
        h.update(msgbuf[:-6])
        ok = h.digest()[:6] == msgbuf[-6:]
        if ok:
            tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
            ok = self.state.accept(msgbuf[-13], srcSystem, srcComponent, tlow + (thigh << 32))
        self._sig_bad = not ok
        return ok


def new_parser(*, key: bytes | None = None, require_signing: bool = False, link_id: int = 0,
               state: SigningState | None = None):
    """A receive-side pymavlink ``MAVLink`` object (robust parsing; signing check if keyed,
    against ``state``: a fresh :class:`SigningState` on the wall clock if None)."""
    mav = _Parser(None, srcSystem=0, srcComponent=0)
    mav.robust_parsing = True
    mav.state = state if state is not None else SigningState()
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.sign_outgoing = False
        allow = not require_signing
        mav.signing.allow_unsigned_callback = lambda m, _id: allow and not m._sig_bad
    return mav


#: bit-reversed bytes: MAVLink's X.25 CRC (reflected CCITT, init 0xFFFF) is
#: ``binascii.crc_hqx`` (the unreflected one, in C) over the bit-reversed bytes, reversed
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def _frame_table() -> dict:
    """``{msgid: (name, reversed CRC_EXTRA byte, target_system offset, target_component
    offset)}`` of every message of the dialect (offsets in the payload's wire order, -1:
    no such field), from pymavlink's message classes."""
    import struct

    table = {}
    for msgid, cls in mavlink2.mavlink_map.items():
        fmt = cls.unpacker.format
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        tokens = re.findall(r"\d*[a-zA-Z?]", fmt.lstrip("<>=!@"))
        offs = {name: struct.calcsize("<" + "".join(tokens[:i]))
                for i, name in enumerate(cls.ordered_fieldnames)}
        table[msgid] = (cls.msgname, _REV8[cls.crc_extra:cls.crc_extra + 1],
                        offs.get("target_system", -1), offs.get("target_component", -1))
    return table


_FRAMES: dict = {}


class RawFrame:
    """A good frame routed without decoding it (what the router and the service read of a
    pymavlink message: type, source ids, target ids, the bytes)."""

    __slots__ = ("_msgbuf", "_type", "msgId", "srcSystem", "srcComponent", "seq",
                 "target_system", "target_component")

    def __init__(self, msgbuf, name, msgid, seq, src_sys, src_comp, ts, tc):
        self._msgbuf, self._type, self.msgId, self.seq = msgbuf, name, msgid, seq
        self.srcSystem, self.srcComponent = src_sys, src_comp
        self.target_system, self.target_component = ts, tc

    @property
    def _header(self):
        return self

    def get_type(self) -> str:
        return self._type

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def get_msgId(self) -> int:
        return self.msgId

    def get_srcSystem(self) -> int:
        return self.srcSystem

    def get_srcComponent(self) -> int:
        return self.srcComponent

    def get_seq(self) -> int:
        return self.seq

    def __repr__(self):
        return f"<raw {self._type} from {self.srcSystem}/{self.srcComponent}>"


def _parse_raw(parser, data: bytes, stats: LinkStats | None, decode: frozenset) -> list:
    """:func:`parse_frames` for an unkeyed parser whose caller reads only the types in
    ``decode``: the same framing as pymavlink's robust parser (a run of bytes that start no
    frame is one bad frame; a frame is taken whole by the length its header gives, its
    CRC checked with the message's CRC_EXTRA; invalid incompat flags are bad), each good
    frame of another known type a :class:`RawFrame`; the types in ``decode`` and unknown
    ids (forwarded as pymavlink does, without a CRC it could check) go to pymavlink's
    ``decode``. Never raises for any byte content."""
    from binascii import crc_hqx

    if not _FRAMES:
        _FRAMES.update(_frame_table())
    table = _FRAMES
    buf = parser._raw_rest + data if parser._raw_rest else data
    n = len(buf)
    i = 0
    out = []
    bad = 0
    rev = _REV8
    while i < n:
        magic = buf[i]
        if magic != 0xFD and magic != 0xFE:
            i += 1
            while i < n and buf[i] != 0xFD and buf[i] != 0xFE:
                i += 1
            bad += 1
            continue
        if n - i < 3:
            break
        if magic == 0xFD:
            inc = buf[i + 2]
            end = i + buf[i + 1] + (25 if inc & 1 else 12)
            if end > n:
                break
            if inc & 0xFE:
                bad += 1
                i = end
                continue
            hl = 10
            msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            crc_end = end - 13 if inc & 1 else end - 2
        else:
            end = i + buf[i + 1] + 8
            if end > n:
                break
            hl = 6
            msgid = buf[i + 5]
            crc_end = end - 2
        ent = table.get(msgid)
        if ent is None or ent[0] in decode:
            try:
                m = parser.decode(bytearray(buf[i:end]))
            except Exception:  # noqa: BLE001 - any decoder failure is a bad frame
                bad += 1
            else:
                out.append(m)
            i = end
            continue
        c = crc_hqx(ent[1], crc_hqx(buf[i + 1:crc_end].translate(rev), 0xFFFF))
        if c != (rev[buf[crc_end]] << 8 | rev[buf[crc_end + 1]]):
            bad += 1
            i = end
            continue
        frame = buf[i:end]
        plen = crc_end - i - hl
        to, co = ent[2], ent[3]
        so = i + hl - 6 if hl == 10 else i + 2  # seq, then the source system and component
        out.append(RawFrame(frame, ent[0], msgid, buf[so], buf[so + 1], buf[so + 2],
                            buf[i + hl + to] if 0 <= to < plen else 0,
                            buf[i + hl + co] if 0 <= co < plen else 0))
        i = end
    parser._raw_rest = buf[i:] if i < n else b""
    if bad and stats is not None:
        stats.bad_frames += bad
    return out


def parse_frames(parser, data: bytes, stats: LinkStats | None = None) -> list:
    """Good messages in ``data`` (appended to the parser's buffer); bad frames are counted.
    A parser with ``decode_only`` set decodes only those types (:func:`_parse_raw`).

    Never raises for any byte content: a decoder exception resets the parser's
    buffer (the bytes are lost, the stream resynchronises on the next magic byte).
    """
    decode = getattr(parser, "decode_only", None)
    if decode is not None:
        return _parse_raw(parser, bytes(data), stats, decode)
    out = []
    try:
        m = parser.parse_char(data)
        while m is not None:
            if m.get_type() == "BAD_DATA":
                if stats is not None:
                    reason = getattr(m, "reason", "")
                    if reason == "Invalid signature":
                        if len(m.get_msgbuf()) >= 13 and (m.get_msgbuf()[2] & 1):
                            stats.badsig_dropped += 1
                        else:
                            stats.unsigned_dropped += 1
                    else:
                        stats.bad_frames += 1
            else:
                out.append(m)
            m = parser.parse_char(b"")
    except Exception:  # noqa: BLE001 - any decoder failure: drop the buffer, keep serving
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
        if stats is not None:
            stats.bad_frames += 1
    return out


class Link:
    """One MAVLink link (see the module docstring for the URL forms).

    Parameters
    ----------
    url : str
    name : str
        Shown in the status ("autopilot", "gcs0", "gimbal", ...).
    key : bytes or None
        Signing key: incoming signatures are checked with it.
    require_signing : bool
        Drop (and count) unsigned or wrongly signed messages on this link.
    peer_timeout : float
        udpin: a peer silent this long (s) expires (:data:`UDP_PEER_TIMEOUT`).
    clock : callable
        Monotonic seconds for the peers' expiry (``time.monotonic``; tests pass their own).
    signing : SigningState or None
        The incoming streams' time stamps, shared by every parser of the link (TCP clients
        and reconnections too) and, given by a service, by all its links. None: one of the
        link's own on the wall clock.

    Attributes
    ----------
    kind, host, port
        Of the URL; for ``udpin`` / ``tcpin`` ``port`` is the port bound (the system's
        choice where the URL asked for port 0).
    """

    def __init__(self, url: str, name: str, *, key: bytes | None = None,
                 require_signing: bool = False, link_id: int = 0,
                 peer_timeout: float = UDP_PEER_TIMEOUT, clock=time.monotonic,
                 signing: SigningState | None = None):
        if not peer_timeout > 0:
            raise ValueError(f"link {url!r}: peer timeout must be > 0 s; got {peer_timeout}")
        self.url = url
        self.peer_timeout = float(peer_timeout)
        self._clock = clock
        self._peer_heard: dict = {}  # udpin peer address -> clock() when last heard
        self._no_expiry_until = -math.inf  # clock(): no udpin peer can expire before this
        self.name = name
        self.kind, self.host, self.port = parse_url(url)
        self.stats = LinkStats()
        self.require_signing = bool(require_signing and key is not None)
        self._key = key
        self._link_id = link_id
        self.signing = signing if signing is not None else SigningState()
        self._decode_only: frozenset | None = None
        self.parser = self._new_parser()
        self._sock: socket.socket | None = None
        self._fd: int | None = None
        self._peers: list = []  # udp peers (addresses) or tcp client sockets
        self._tcp_parsers: dict = {}
        self._next_connect = 0.0
        self._open()

    # -- opening -------------------------------------------------------------------
    def _open(self) -> None:
        k = self.kind
        if k in ("udpin", "udpout"):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            # no SO_REUSEADDR: with it a second udpin on a busy port binds as well (another
            # serve, or two links of one), and the datagrams go to one of them only
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            try:
                if k == "udpin":
                    s.bind((self.host, self.port))
                    self.port = s.getsockname()[1]  # the one the system picked for port 0
                else:
                    self._peers = [(socket.gethostbyname(self.host), self.port)]
            except OSError as e:
                s.close()
                what = "cannot bind" if k == "udpin" else f"unknown host {self.host!r}"
                raise LinkError(self.url, f"{what}: {e.strerror or e}") from None
            s.setblocking(False)
            self._sock = s
        elif k == "tcpin":
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((self.host, self.port))
                s.listen(8)
            except OSError as e:
                s.close()
                raise LinkError(self.url, f"cannot bind: {e.strerror or e}") from None
            self.port = s.getsockname()[1]
            s.setblocking(False)
            self._sock = s
        elif k == "tcp":
            self._connect_first()
        else:
            self._open_serial()

    def _connect_first(self) -> None:
        """The first connection, waited for: a server that refuses or does not answer is
        an error at start-up, not messages silently dropped ever after."""
        self._next_connect = time.monotonic() + 1.0
        try:
            s = socket.create_connection((self.host, self.port), timeout=CONNECT_TIMEOUT)
        except TimeoutError:
            raise LinkError(self.url, f"cannot connect: no answer within {CONNECT_TIMEOUT:g} s"
                            ) from None
        except OSError as e:
            raise LinkError(self.url, f"cannot connect: {e.strerror or e}") from None
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = s

    def _connect(self) -> None:
        self._next_connect = time.monotonic() + 1.0
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setblocking(False)
        try:
            s.connect((self.host, self.port))
        except BlockingIOError:
            pass
        except OSError:
            s.close()
            return
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = s

    def _open_serial(self) -> None:
        import termios
        import tty

        speed = getattr(termios, f"B{self.port}", None)
        if speed is None:
            raise LinkError(self.url, f"unsupported baud rate {self.port}")
        try:  # (no O_TRUNC, no O_CREAT: opening a user's file changes nothing)
            fd = os.open(self.host, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as e:
            raise LinkError(self.url, f"cannot open: {e.strerror or e}") from None
        try:  # a tty, before anything is written to it
            check_serial_device(self.host, self.url, fd=fd)
        except LinkError:
            os.close(fd)
            raise
        try:
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error:
            pass  # a pty may refuse the speed: raw bytes still work
        self._fd = fd

    # -- select() support --------------------------------------------------------
    def filenos(self) -> list[int]:
        if self._fd is not None:
            return [self._fd]
        fds = [self._sock.fileno()] if self._sock is not None else []
        if self.kind == "tcpin":
            fds += [c.fileno() for c in self._peers]
        return fds

    @property
    def connected(self) -> bool:
        """Whether anything was ever heard on the link within the last 3 s."""
        return self.stats.last_rx >= 0 and time.monotonic() - self.stats.last_rx < 3.0

    # -- reading -------------------------------------------------------------------
    def read(self, budget: int = 1 << 16) -> list:
        """Parse what is waiting (at most about ``budget`` bytes); the good messages."""
        if self.kind == "tcp" and self._sock is None:
            if time.monotonic() >= self._next_connect:
                self._connect()
            return []
        out: list = []
        got = 0
        while got < budget:
            data = self._recv_some(out)
            if data is None:
                break
            got += len(data)
        if out:
            self.stats.rx_msgs += len(out)
            self.stats.last_rx = time.monotonic()
        return out

    def _recv_some(self, out: list):
        k = self.kind
        sock = self._sock
        try:
            if self._fd is not None:
                data = os.read(self._fd, _READ_CHUNK)
                if not data:
                    return None
            elif sock is None:
                return None
            elif k in ("udpin", "udpout"):
                data, addr = sock.recvfrom(_READ_CHUNK)
                if k == "udpout":
                    if addr != self._peers[0]:  # only the address we send to may answer
                        self.stats.foreign_dropped += 1
                        return data
                else:
                    self._heard(addr)
            elif k == "tcp":
                data = sock.recv(_READ_CHUNK)
                if not data:
                    self._drop_tcp()
                    return None
            else:  # tcpin: accept, then read every client
                return self._recv_tcpin(out)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as e:
            if k == "tcp":
                self._drop_tcp()
            elif e.errno == errno.ECONNREFUSED:  # udp peer not listening yet
                pass
            return None
        self.stats.rx_bytes += len(data)
        out.extend(parse_frames(self.parser, data, self.stats))
        return data

    def _heard(self, addr) -> None:
        """A udpin datagram from ``addr``: (re)start its peer's clock."""
        now = self._peer_heard[addr] = self._clock()
        if addr not in self._peers:
            self._no_expiry_until = min(self._no_expiry_until, now + self.peer_timeout)
            self._peers.append(addr)
            for old in self._peers[:-MAX_UDP_PEERS]:
                self._peer_heard.pop(old, None)
            del self._peers[:-MAX_UDP_PEERS]

    def _expire_peers(self) -> None:
        """Forget the udpin peers silent for longer than :attr:`peer_timeout`."""
        now = self._clock()
        if now <= self._no_expiry_until:  # (checked on every send: the common case is cheap)
            return
        keep = [a for a in self._peers if now - self._peer_heard.get(a, now) <= self.peer_timeout]
        # each peer kept was heard at most peer_timeout ago: none expires before the oldest
        self._no_expiry_until = min((self._peer_heard.get(a, now) for a in keep),
                                    default=math.inf) + self.peer_timeout
        if len(keep) != len(self._peers):
            for a in self._peers:
                if a not in keep:
                    self._peer_heard.pop(a, None)
                    self.stats.peers_expired += 1
            self._peers = keep

    @property
    def peers(self) -> list:
        """udp peer addresses sent to (udpin: those heard within :attr:`peer_timeout`)."""
        if self.kind == "udpin":
            self._expire_peers()
        return list(self._peers) if self.kind in ("udpin", "udpout") else []

    def _recv_tcpin(self, out: list):
        if self._sock is None:
            return None
        try:
            c, _ = self._sock.accept()
            c.setblocking(False)
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._peers.append(c)
            self._tcp_parsers[c] = self._new_parser()
        except (BlockingIOError, InterruptedError, OSError):
            pass
        total = b""
        for c in list(self._peers):
            try:
                data = c.recv(_READ_CHUNK)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:
                self._peers.remove(c)
                self._tcp_parsers.pop(c, None)
                c.close()
                continue
            self.stats.rx_bytes += len(data)
            out.extend(parse_frames(self._tcp_parsers[c], data, self.stats))
            total += data
        return total or None

    def _drop_tcp(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self.parser = self._new_parser()

    def _new_parser(self):
        p = new_parser(key=self._key, require_signing=self.require_signing,
                       link_id=self._link_id, state=self.signing)
        if self._key is None:  # (with a key every frame's signature is pymavlink's to check)
            p.decode_only = self._decode_only
        return p

    def decode_only(self, types) -> None:
        """Decode only the message types in ``types`` (names; None: all): the other good
        frames are read as :class:`RawFrame` s, with their type, ids and bytes, which is all
        a router needs. Not on a link with a signing key (there pymavlink's parser checks
        every frame's signature)."""
        self._decode_only = None if types is None else frozenset(types)
        for p in [self.parser, *self._tcp_parsers.values()]:
            if self._key is None:
                p.decode_only = self._decode_only

    @property
    def link_id(self) -> int:
        """The MAVLink 2 signing link id of what is sent on this link."""
        return self._link_id

    # -- writing -------------------------------------------------------------------
    def send(self, buf: bytes) -> None:
        """Write one packed message to every peer of the link (dropped if it would block)."""
        k = self.kind
        try:
            if self._fd is not None:
                os.write(self._fd, buf)
            elif k in ("udpin", "udpout"):
                if self._sock is None:
                    self.stats.tx_dropped += 1
                    return
                if k == "udpin":
                    self._expire_peers()
                for addr in self._peers:
                    try:
                        self._sock.sendto(buf, addr)
                    except (BlockingIOError, ConnectionRefusedError):
                        self.stats.tx_dropped += 1
            elif k == "tcp":
                if self._sock is None:
                    self.stats.tx_dropped += 1
                    return
                self._sock.send(buf)
            else:
                for c in self._peers:
                    try:
                        c.send(buf)
                    except (BlockingIOError, OSError):
                        self.stats.tx_dropped += 1
        except (BlockingIOError, InterruptedError):
            self.stats.tx_dropped += 1
            return
        except OSError:
            self.stats.tx_dropped += 1
            if k == "tcp":
                self._drop_tcp()
            return
        self.stats.tx_msgs += 1

    @property
    def has_peer(self) -> bool:
        """Whether a send would reach anyone (a udpin link before any peer is heard: no)."""
        if self._fd is not None:
            return True
        if self.kind == "tcp":
            return self._sock is not None
        if self.kind == "udpin":
            self._expire_peers()
        return bool(self._peers)

    def close(self) -> None:
        for c in self._peers if self.kind == "tcpin" else ():
            c.close()
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def open_link(url: str, name: str, **kw) -> Link:
    """:class:`Link` for ``url`` (``ValueError`` naming a bad URL or an unusable port)."""
    return Link(url, name, **kw)
