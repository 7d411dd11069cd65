"""The ``steadyaim serve`` loop: links + router + gimbal manager (+ simulated device).

One thread, one ``select()``: every wake-up reads the links until they are empty (in
passes of at most :data:`READ_BUDGET` bytes per link, the autopilot link first in each,
so a flooded ground-station link cannot hold up the autopilot's; for at most
:data:`READ_TIME` s, so the components' output stays on time), routes every message by the
MAVLink rules, hands those addressed to (or broadcast past) the in-process components
to them, and then lets the components emit what is due.

Who is believed (docs/security.md): the router keeps one link per component. The identity
of the first autopilot HEARTBEAT on the ``--autopilot`` link is pinned there (the manager
takes attitude, position, home and autopilot state from it alone); the gimbal device's
identity is pinned to the device's link (``--gimbal``, else the autopilot's; the
in-process device with ``sim``); the in-process components' to themselves. A message
claiming an identity that lives on another link is dropped before routing (it is never
routed as that component, nor handed to one), counted in the link's ``identity_dropped``
and reported once per identity and link (a STATUSTEXT and ``identity_conflicts`` in the
status). Messages the service itself
originates are packed (and signed, with a key) by each component's own encoder, one per
link it sends on, so each link sees that component's sequence numbers count up by one.
"""

from __future__ import annotations

import collections
import json
import math
import time
import traceback
from dataclasses import dataclass, field

from ..geometry.rotations import attitude_from_quat, euler_from_matrix
from ..io.files import output_dir, output_file, replace_file
from ..io.mavlink import Link, Router
from ..io.mavlink.codec import mavlink2 as M
from ..io.mavlink.codec import new_encoder
from ..io.mavlink.link import UDP_PEER_TIMEOUT, LinkError, wait_readable
from ..io.mavlink.signing import SigningState
from ..io.mavlink.tlog import TlogRecorder
from .device import SimGimbalDevice
from .http import PUBLISH_HZ, StatusServer
from .http import finite as _finite
from .inputs import yaw_frame
from .manager import GimbalManager, ManagerConfig
from .mission import MissionFollower
from .outputs import pack_next, statustext

__all__ = ["Service", "ServiceConfig", "READ_BUDGET", "READ_TIME", "MAX_CONFLICTS"]

#: Identity conflicts reported one by one (each further one is only counted).
MAX_CONFLICTS = 64

READ_BUDGET = 4096
#: Set-point latencies kept for the status' summary (a list of 100 000 of which the last
#: 10 000 were used grew RSS by ~3 MB over the first 33 min at 50 Hz, benchmarks/live_rss.py).
LATENCY_SAMPLES = 10_000
#: Longest time one round spends reading before the components run (s).
READ_TIME = 0.005


@dataclass
class ServiceConfig:
    """What ``steadyaim serve`` was asked to run (see ``steadyaim serve --help``)."""

    autopilot: str
    gcs: list = field(default_factory=list)
    gimbal: str | None = "sim"
    manager: ManagerConfig = field(default_factory=ManagerConfig)
    key: bytes | None = None
    require_signing: str | None = None  # None, "gcs" or "all"
    status_json: str | None = None
    record: str | None = None
    status_line: bool = False
    sim_mount: object = None  # the simulated device's true installation (None: the mount)
    http: tuple | None = None  # (host, port) of the live page, None: no page
    http_token: str | None = None  # the page's POST token (default: a random one)
    udp_peer_timeout: float = UDP_PEER_TIMEOUT  # a udpin peer silent this long expires (s)
    signing_state: str | None = None  # the incoming streams' last time stamps (a file)


def _warm_up(mc: ManagerConfig) -> None:
    """Run the manager and a sim device once on a throwaway vehicle sample (JIT, caches)."""
    enc = new_encoder(mc.sysid, 1)
    att = M.MAVLink_attitude_quaternion_message(0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                [0.0] * 4)
    pack_next(att, enc)
    mgr = GimbalManager(mc)
    dev = SimGimbalDevice(mc.sysid, mc.device_compid, mount=mc.mount,
                          mount_sequence=mc.mount_sequence)
    for m in (mgr.handle(att, 0.0) + mgr.update(0.01)):
        pack_next(m, enc)
        dev.handle(m, 0.01)
    dev.handle(att, 0.0)
    dev.update(0.0)
    dev.update(0.01)


class _Internal:
    """An in-process component as a routing endpoint."""

    def __init__(self, name, component, sysid, compid, key, clock):
        self.name = name
        self.component = component
        self._ids = (sysid, compid, key, clock)
        self.encoder = new_encoder(sysid, compid)  # the header of what it emits (unsigned)
        #: the message types it acts on (None: all); routing hands it no others
        self.wants = getattr(component, "HANDLED_TYPES", None)
        self._per_link: dict = {}

    def frame_for(self, link, msg) -> bytes:
        """``msg`` packed with this component's encoder for ``link`` (its own sequence and,
        signed, its own strictly increasing time stamps on the link's signing link id)."""
        enc = self._per_link.get(link)
        if enc is None:
            sysid, compid, key, clock = self._ids
            enc = self._per_link[link] = new_encoder(sysid, compid, key=key,
                                                     link_id=link.link_id, clock=clock)
        return pack_next(msg, enc)

    def __repr__(self):
        return f"<internal {self.name}>"


def _quiet(text: str, final: bool = False) -> None:
    """The default console: says nothing (``steadyaim serve`` passes stderr's)."""


class Service:
    """Run the gimbal manager service (see the module docstring).

    ``console(text, final)`` is where the operator's messages go: whole lines ending in a
    newline (start-up notes, internal errors, the live page's log) and, with
    ``status_line``, the status line once a second (``"\\r"`` first, the ``final`` one
    ending the line); the command line passes one writing to stderr."""

    def __init__(self, config: ServiceConfig, *, clock=time.time, console=_quiet):
        self.cfg = config
        self.clock = clock  # wall time (Unix s) of the signing time stamps
        self.console = console
        mc = config.manager
        self.router = Router()
        # what close() releases, set first: a failure anywhere below closes what was opened
        self.links: list[Link] = []
        self.http = None
        self._rec = None
        req = config.require_signing
        key = config.key
        if req and key is None:
            raise ValueError("--require-signing needs --signing-key")
        # the output paths, before any link is opened (docs/errors.md, "Output paths")
        if config.status_json is not None:
            output_file(config.status_json, "status file")
        if config.record is not None:
            output_dir(config.record, "record directory")
        _warm_up(mc)  # compile the numba kernels before any link is open
        try:
            self.signing = SigningState(config.signing_state, clock=clock)
            self._signing_save_failed = False
            lk = {"key": key, "peer_timeout": config.udp_peer_timeout, "signing": self.signing}
            self.autopilot = Link(config.autopilot, "autopilot", require_signing=req == "all",
                                  link_id=1, **lk)
            self.links.append(self.autopilot)
            for i, u in enumerate(config.gcs):
                self.links.append(Link(u, f"gcs{i}", require_signing=req in ("gcs", "all"),
                                       link_id=2 + i, **lk))
            self.device = None
            if config.gimbal and config.gimbal != "sim":
                self.links.append(Link(config.gimbal, "gimbal", require_signing=req == "all",
                                       link_id=20, **lk))
        except Exception:
            self.close()
            raise
        self.manager = GimbalManager(mc)
        self.manager.set_autopilot(None)  # nobody's vehicle state until the autopilot's heartbeat
        self.vehicle_id: tuple | None = None
        self.conflicts: dict = {}  # (sysid, compid, link name) -> report
        self._mgr = _Internal("manager", self.manager, mc.sysid, mc.compid, key, clock)
        self.router.add(self._mgr)
        self.router.pin(mc.sysid, mc.compid, self._mgr)
        self.mission = MissionFollower(self.manager)  # emits as the manager
        self.internals = [self._mgr]
        if config.gimbal == "sim":
            true_mount = mc.mount if config.sim_mount is None else config.sim_mount
            self.device = SimGimbalDevice(
                mc.sysid, mc.device_compid, mount=true_mount, mount_sequence=mc.mount_sequence,
                # an encoder turntable assumes a perfect installation; an IMU-stabilised
                # device ("camera" set-points) effectively knows its true one
                assumed_mount=None if mc.setpoint == "turntable" else true_mount)
            self._dev = _Internal("gimbal(sim)", self.device, mc.sysid, mc.device_compid, key,
                                  clock)
            self.router.add(self._dev)
            self.router.pin(mc.sysid, mc.device_compid, self._dev)
            self.internals.append(self._dev)
        else:  # the device lives on its own link, or behind the autopilot
            dev_link = self.links[-1] if config.gimbal else self.autopilot
            self.router.pin(mc.sysid, mc.device_compid, dev_link)
        # in-process components first (a set-point leaves before the forwarded copies)
        for ln in self.links:
            self.router.add(ln)
            ln.decode_only(self._decoded_types())
        self.stop = False
        self.started = time.monotonic()
        self.msg_count = 0
        self.errors = 0
        self._errors_seen: set = set()
        self._last_status = 0.0
        self._count_att = 0
        self._rate_att = 0.0
        self._rate_sp = 0.0
        self._sp_last = 0
        # arrival -> set-point sent, s (attitude-triggered): the last LATENCY_SAMPLES only
        self.latencies: collections.deque = collections.deque(maxlen=LATENCY_SAMPLES)
        self._read_time = time.perf_counter()
        self._next_publish = 0.0
        self._err_history: collections.deque = collections.deque(maxlen=int(60 * PUBLISH_HZ))
        if config.http is not None:
            try:
                self.http = StatusServer(config.http[0], config.http[1], token=config.http_token,
                                         log=self._http_log)
            except OSError as e:  # busy or not this machine's: a LinkError as for the links
                self.close()
                raise LinkError(f"{config.http[0]}:{config.http[1]}",
                                f"cannot listen: {e.strerror or e}") from None
            except Exception:
                self.close()
                raise
        if config.record is not None:
            try:
                self._rec = TlogRecorder(config.record)
                self.record_path = self._rec.path
            except BaseException:
                self.close()
                raise

    def _decoded_types(self):
        """The message types anyone here reads the fields of (None: all): the in-process
        components' ``HANDLED_TYPES``, the mission follower's MISSION_* and the autopilot's
        HEARTBEAT (:meth:`_believed`); every other frame is routed undecoded (its source and
        target ids read from the frame, its CRC checked)."""
        wants = [ep.wants for ep in self.internals]
        if any(w is None for w in wants):
            return None
        names = {cls.msgname for cls in M.mavlink_map.values()}
        return frozenset().union(*wants, {"HEARTBEAT"},
                                 {t for t in names if t.startswith("MISSION_")})

    def _http_log(self, line: str) -> None:
        self.console(f"steadyaim serve: {line}\n")

    # ------------------------------------------------------------------ routing
    def _record(self, msg):
        if self._rec is not None:
            self._rec.write(msg.get_msgbuf())

    def dispatch(self, msg, source, now: float, depth: int = 0) -> None:
        """Route ``msg`` from ``source``; in-process recipients handle it at once. A message
        an in-process component originated is packed anew for each link it goes to."""
        self.msg_count += 1
        own = isinstance(source, _Internal)
        if not own and not self._believed(msg, source, now):
            return
        self._record(msg)
        t = msg.get_type()
        if not own and t.startswith("MISSION_"):
            # the mission follower sees the mission traffic to anyone (uploads included)
            for o in self._guarded(self._mgr, self.mission.handle, msg, now):
                self.emit(self._mgr, o, now, depth + 1)
        for d in self.router.destinations(msg, source, now):
            if isinstance(d, Link):
                d.send(source.frame_for(d, msg) if own else msg.get_msgbuf())
            elif depth < 4 and (d.wants is None or t in d.wants):
                try:
                    outs = d.component.handle(msg, now)
                except Exception as e:  # noqa: BLE001 - one bad message must not end the service
                    self._error(d, e)
                    continue
                for o in outs:
                    self.emit(d, o, now, depth + 1)

    def _believed(self, msg, source, now: float) -> bool:
        """Whether ``msg``'s source identity lives on ``source`` (pinning the autopilot's
        at its first heartbeat on the autopilot link); a conflict is counted and reported."""
        hdr = msg._header
        ident = (hdr.srcSystem, hdr.srcComponent)
        if self.vehicle_id is None and source is self.autopilot and \
                msg.get_type() == "HEARTBEAT" and msg.autopilot != M.MAV_AUTOPILOT_INVALID:
            self.vehicle_id = ident
            self.router.pin(ident[0], ident[1], source, now)
            self.manager.set_autopilot(ident)
            if ident[0] != self.cfg.manager.sysid:
                self._report(f"autopilot is system {ident[0]}, not {self.cfg.manager.sysid}",
                             now)
        if self.router.admit(ident[0], ident[1], source, now):
            return True
        source.stats.identity_dropped += 1
        key = (ident[0], ident[1], source.name)
        c = self.conflicts.get(key)
        if c is not None:
            c["dropped"] += 1
        elif len(self.conflicts) < MAX_CONFLICTS:
            owner = self.router.owner(*ident)
            self.conflicts[key] = {"sysid": ident[0], "compid": ident[1], "link": source.name,
                                   "owner": getattr(owner, "name", str(owner)), "dropped": 1}
            self._report(f"{ident[0]}/{ident[1]} on {source.name} dropped: on "
                         f"{getattr(owner, 'name', owner)}", now)
        return False

    def _report(self, text: str, now: float) -> None:
        """A STATUSTEXT from the manager (and in the status' ``statustext``)."""
        self.manager.note(text)
        self.emit(self._mgr, statustext(text), now)

    def emit(self, endpoint: _Internal, msg, now: float, depth: int = 0) -> None:
        """Pack ``msg`` as ``endpoint``'s component and route it."""
        pack_next(msg, endpoint.encoder)
        t = msg.get_type()
        if t == "GIMBAL_DEVICE_SET_ATTITUDE" and self.manager.take_output_trigger() is not None:
            self.latencies.append(time.perf_counter() - self._read_time)
        self.dispatch(msg, endpoint, now, depth)

    def _guarded(self, endpoint, fn, *args) -> list:
        """``fn(*args)``'s messages; an exception counted as ``endpoint``'s error."""
        try:
            return fn(*args)
        except Exception as e:  # noqa: BLE001 - one bad message must not end the service
            self._error(endpoint, e)
            return []

    def _error(self, endpoint, exc) -> None:
        """Count an internal error; the first of each kind is reported on stderr."""
        self.errors += 1
        key = (endpoint.name, type(exc).__name__, str(exc)[:80])
        if key not in self._errors_seen and len(self._errors_seen) < 20:
            self._errors_seen.add(key)
            self.console(f"\nsteadyaim serve: internal error in {endpoint.name} "
                         f"(counted, serving on):\n" + "".join(traceback.format_exception(exc)))

    # ------------------------------------------------------------------ loop
    def step(self, timeout: float) -> None:
        """One round: wait at most ``timeout`` s, read, route, run the components."""
        wait_readable(self.links, timeout)
        end = time.perf_counter() + READ_TIME
        busy = True
        while busy and time.perf_counter() < end:  # drain the sockets, fairly, bounded
            busy = False
            for ln in self.links:
                msgs = ln.read(READ_BUDGET)
                if not msgs:
                    continue
                busy = True
                self._read_time = time.perf_counter()
                now = time.monotonic()
                for m in msgs:
                    self.dispatch(m, ln, now)
        now = time.monotonic()
        self._read_time = time.perf_counter()
        for ep in self.internals:
            try:
                outs = ep.component.update(now)
            except Exception as e:  # noqa: BLE001
                self._error(ep, e)
                continue
            for o in outs:
                self.emit(ep, o, now)
        for o in self._guarded(self._mgr, self.mission.update, now):
            self.emit(self._mgr, o, now)
        if now - self._last_status >= 1.0:
            self._status(now)
        if self.http is not None:
            self._page_commands(self.http, now)
            if now >= self._next_publish:
                self._next_publish = now + 1.0 / PUBLISH_HZ
                self.http.publish(self.page_snapshot(now))

    def run(self, duration: float | None = None) -> None:
        """Serve until :attr:`stop` is set (by a signal handler) or ``duration`` s passed."""
        import gc

        gc.collect()
        gc.freeze()  # start-up objects never scanned again: shorter collector pauses
        self._read_time = time.perf_counter()
        end = math.inf if duration is None else time.monotonic() + duration
        try:
            while not self.stop and time.monotonic() < end:
                now = time.monotonic()
                nxt = self.manager.next_deadline(now)
                if self.device is not None:
                    nxt = min(nxt, now + 0.001)
                self.step(min(nxt - now, 0.05))
        finally:
            self._status(time.monotonic(), final=True)
            self.close()

    def close(self) -> None:
        http = getattr(self, "http", None)
        if http is not None:
            http.close()
            self.http = None
        for ln in self.links:
            ln.close()
        self._save_signing()
        if getattr(self, "_rec", None) is not None:
            self._rec.close()
            self._rec = None

    def _save_signing(self) -> None:
        """Keep the incoming streams' time stamps (a failure is said once, on stderr)."""
        st = getattr(self, "signing", None)
        if st is None:
            return
        try:
            st.save()
        except OSError as e:
            if not self._signing_save_failed:
                self._signing_save_failed = True
                self.console(f"steadyaim serve: cannot write the signing state "
                             f"{st.path}: {e.strerror or e} (the clock alone guards "
                             "against replays after a restart)\n")

    # ------------------------------------------------------------------ status
    def status(self, now: float | None = None) -> dict:
        """Everything the status line and ``--status-json`` show (plain JSON types)."""
        now = time.monotonic() if now is None else now
        m = self.manager
        err = m.pointing_error()
        links = {}
        for ln in self.links:
            d = ln.stats.as_dict()
            d["url"] = ln.url
            d["connected"] = ln.connected
            d["require_signing"] = ln.require_signing
            links[ln.name] = d
        j = m.last_joint
        delay = m.attitude_delay
        return {
            "uptime_s": round(now - self.started, 3),
            "links": links,
            "mode": m.mode,
            "primary": list(m.primary),
            "secondary": list(m.secondary),
            "target": m.target_summary(now),
            "joint_setpoint_deg": [math.degrees(j[0]), math.degrees(j[1])],
            "pointing_error_deg": math.degrees(err) if math.isfinite(err) else None,
            "attitude_lost": m.attitude_lost,
            "attitude_source": m.attitude_source,
            "attitude_delay_ms": delay * 1e3 if math.isfinite(delay) else None,
            "home": list(m.home) if m.home else None,
            "setpoints_sent": m.setpoints_sent,
            "setpoint_latency_us": self._latency_summary(),
            "setpoint_rate_hz": round(self._rate_sp, 1),
            "denied": m.denied,
            "messages_routed": self.router.routed,
            "errors": self.errors + m.errors,
            "signing": self.cfg.key is not None,
            "autopilot_id": list(self.vehicle_id) if self.vehicle_id else None,
            "identity_conflicts": list(self.conflicts.values()),
            "statustext": m.statustexts[-5:],
            "mission": self.mission.summary(),
            "record": getattr(self, "record_path", None),
        }

    def _latency_summary(self) -> dict | None:
        """Median / p99 of attitude read -> set-point packed inside the process, µs."""
        if not self.latencies:
            return None
        import numpy as np

        x = np.fromiter(self.latencies, float, len(self.latencies)) * 1e6
        return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)),
                "samples": int(x.size)}

    def page_snapshot(self, now: float) -> dict:
        """:meth:`status` plus what the live page draws (positions, reported angles, history)."""
        st = self.status(now)
        m = self.manager
        v = m.position
        st["vehicle"] = {"lat": v.lat, "lon": v.lon, "alt_msl": v.alt}
        rep = None
        ds = m.device_status
        if ds is not None and all(math.isfinite(x) for x in ds.q) and \
                sum(x * x for x in ds.q) > 1e-6:  # (ArduPilot sends q = 0 before a gimbal)
            yaw, pitch, _ = euler_from_matrix(attitude_from_quat(ds.q, check=False), check=False)
            earth = yaw_frame(ds.flags) == "earth"
            rep = {"pitch": math.degrees(pitch), "yaw": math.degrees(yaw),
                   "yaw_frame": "earth" if earth else "vehicle",
                   "age_s": now - m.device_status_time}
        st["reported_gimbal_deg"] = rep
        los = m.last_los  # wanted line of sight, ENU
        st["wanted_los_deg"] = None if los is None else {
            "pitch": math.degrees(math.atan2(los[2], math.hypot(los[0], los[1]))),
            "yaw": math.degrees(math.atan2(los[0], los[1]))}
        st.update(m.pilot_view(now))
        self._err_history.append((st["uptime_s"], st["target_error_deg"]))
        st["error_history"] = list(self._err_history)  # the error against the target
        st["rejected_page_requests"] = (self.http.rejected_posts + self.http.rejected_requests
                                        if self.http else 0)
        return st

    def _page_commands(self, http: StatusServer, now: float) -> None:
        """Pass targets set on the live page (token already checked by the server) to the
        manager, which refuses them while a MAVLink controller holds control."""
        for cmd, reply in http.commands():
            kind = cmd["kind"]
            if kind == "angles":
                why = self.manager.request_local("angles", now,
                                                 pitch=math.radians(cmd["pitch_deg"]),
                                                 yaw=math.radians(cmd["yaw_deg"]))
            elif kind == "location":
                why = self.manager.request_local("location", now, lat=cmd["lat"],
                                                 lon=cmd["lon"], alt=cmd["alt_msl"])
            else:
                why = self.manager.request_local("neutral", now)
            if why is None:
                reply(200, "accepted")
            else:
                reply(409, f"refused: {why}")

    def _status(self, now: float, final: bool = False) -> None:
        dt = now - self._last_status if self._last_status else 1.0
        self._rate_sp = (self.manager.setpoints_sent - self._sp_last) / max(dt, 1e-6)
        self._sp_last = self.manager.setpoints_sent
        self._last_status = now
        self._save_signing()
        st = None
        if self.cfg.status_json:
            st = self.status(now)
            try:  # never replaces anything but a regular file (a device stays a device)
                replace_file(self.cfg.status_json, json.dumps(_finite(st), allow_nan=False,
                                                              default=str), "status file")
            except (OSError, ValueError):
                pass
        if self.cfg.status_line:
            st = st or self.status(now)
            parts = []
            for name, d in st["links"].items():
                drop = d["unsigned_dropped"] + d["badsig_dropped"]
                parts.append(f"{name}:{'up' if d['connected'] else '--'}"
                             + (f"(drop {drop})" if drop else ""))
            err = st["pointing_error_deg"]
            js = st["joint_setpoint_deg"]
            line = (" ".join(parts) + f" | {st['mode']}"
                    + (" NO-ATT" if st["attitude_lost"] else "")
                    + f" | joint {js[0]:7.2f} {js[1]:6.2f}"
                    + (f" | err {err:.2f}°" if err is not None else " | err  -  "))
            line += f" | sp {st['setpoint_rate_hz']:.0f}/s routed {st['messages_routed']}"
            self.console("\r" + line[:160].ljust(160) + ("\n" if final else ""), final)
