"""``steadyaim serve``: a MAVLink Gimbal Protocol v2 gimbal manager (see docs/live.md)."""

from __future__ import annotations

import argparse
import math
import os
import re
import select
import sys
import time

from ._common import (
    CLIError,
    add_mount_args,
    assumed_mount_matrix,
    run_until_signalled,
    signing_key,
)
from ._inputs import check_link_options, number, out_dir, out_file

#: Longest ``--duration`` of ``serve`` and ``gimbal``, s (a week): ``inf`` or ``1e300`` is
#: refused like ``reproduce --runs 1e9``; to serve until stopped, give no ``--duration``.
MAX_DURATION_S = 7 * 86400.0

#: Printed on stderr at start-up for each listening link whose URL asked for port 0.
LISTENING = "steadyaim serve: {name} listening on {kind}:{host}:{port}"
_LISTENING_RE = re.compile(rb"steadyaim (?:serve|gimbal): (\S+) listening on \w+:\S+:(\d+)$")


def listening_ports(fd: int, count: int, timeout: float = 60.0) -> dict[str, int]:
    """``{link name: port}`` from the :data:`LISTENING` lines of a starting ``steadyaim
    serve`` (``fd``: its stderr), once ``count`` links have said where they listen; they
    are all bound then. For whoever starts serve with ``udpin:HOST:0`` links (tests,
    benchmarks). Reads one byte at a time, so nothing after those lines is taken from the
    pipe; ``RuntimeError`` if serve exits or ``timeout`` s pass first.
    """
    ports: dict[str, int] = {}
    said = bytearray()  # everything read, for the error
    line = b""
    end = time.monotonic() + timeout
    while len(ports) < count:
        left = end - time.monotonic()
        b = os.read(fd, 1) if left > 0 and select.select([fd], [], [], left)[0] else None
        if not b:
            why = "exited" if b == b"" else f"did not start in {timeout:g} s"
            raise RuntimeError(f"steadyaim serve {why}: {said.decode(errors='replace')[-2000:]}")
        said += b
        line += b
        if b == b"\n":
            m = _LISTENING_RE.match(line.strip())
            if m:
                ports[m.group(1).decode()] = int(m.group(2))
            line = b""
    return ports


def stderr_console(text: str, final: bool = False) -> None:
    """:class:`~steadyaim.live.Service`'s console: its messages and status line on stderr."""
    sys.stderr.write(text)
    sys.stderr.flush()


def register(sub) -> None:
    p = sub.add_parser(
        "serve",
        help="run a MAVLink gimbal manager between autopilot, ground stations and gimbal",
        description="Gimbal manager (MAVLink Gimbal Protocol v2) on the companion computer: "
        "routes MAVLink between the autopilot, the ground stations and the gimbal device, "
        "takes pointing commands and drives the device with steadyaim's aiming chain. "
        "URLs in pymavlink's forms: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "tcpin:HOST:PORT, /dev/ttyS1:921600. MAVLink 2 only. See docs/live.md.",
    )
    p.add_argument("--autopilot", required=True, metavar="URL", help="link to the autopilot")
    p.add_argument("--gcs", action="append", default=[], metavar="URL",
                   help="link to a ground station (repeat for several)")
    p.add_argument("--gimbal", default="sim", metavar="URL|sim",
                   help="link to the gimbal device, or 'sim' for the built-in simulated "
                   "device (default sim)")
    add_mount_args(p)
    p.add_argument("--setpoint", choices=("turntable", "camera"), default="turntable",
                   help="what GIMBAL_DEVICE_SET_ATTITUDE carries: the joint angles computed "
                   "with the mount, as the attitude of a perfectly installed gimbal (default; "
                   "for encoder turntables), or the camera's attitude (for devices that "
                   "stabilise with their own IMU)")
    p.add_argument("--sim-mount", metavar="Y,P,R",
                   help="with --gimbal sim: the simulated gimbal's TRUE installation, degrees "
                   "(default: the --mount/--mount-file one), to see an uncalibrated mount")
    p.add_argument("--filter", choices=("none", "paper", "cv"), default="none",
                   help="Kalman filter on the vehicle attitude (default none)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                   help="GIMBAL_DEVICE_SET_ATTITUDE rate, 1..1000 Hz (default 50)")
    p.add_argument("--sysid", type=int, default=1, help="vehicle system id (default 1)")
    p.add_argument("--compid", type=int, default=191,
                   help="manager component id (default 191, MAV_COMP_ID_ONBOARD_COMPUTER)")
    p.add_argument("--device-compid", type=int, default=154,
                   help="gimbal device component id (default 154, MAV_COMP_ID_GIMBAL)")
    p.add_argument("--on-attitude-loss", choices=("hold", "neutral"), default="hold",
                   help="what to do after 0.5 s without vehicle attitude (default hold)")
    p.add_argument("--signing-key-file", metavar="FILE",
                   help="MAVLink 2 signing key: a file of 32 bytes, 64 hex digits or a "
                   "passphrase (SHA-256, as MAVProxy); or set STEADYAIM_SIGNING_KEY (64 hex "
                   "digits or a passphrase). See docs/security.md")
    p.add_argument("--signing-key", metavar="...", help=argparse.SUPPRESS)  # refused: see run
    p.add_argument("--signing-state", metavar="FILE", type=out_file,
                   help="where the signed streams' last time stamps are kept across restarts "
                   "(default: FILE.timestamps beside --signing-key-file; none with "
                   "STEADYAIM_SIGNING_KEY: then only the clock refuses old captures)")
    p.add_argument("--require-signing", choices=("gcs", "all"),
                   help="drop unsigned/wrongly signed messages on these links")
    p.add_argument("--udp-peer-timeout", type=float, default=10.0, metavar="S",
                   help="a peer heard on a udpin link is sent to until it has been silent "
                   "for S seconds (default 10)")
    p.add_argument("--status-json", metavar="FILE", type=out_file,
                   help="rewrite FILE with the status each second")
    p.add_argument("--record", metavar="DIR", type=out_dir,
                   help="write the session as a .tlog into DIR")
    p.add_argument("--http", metavar="HOST:PORT",
                   help="serve a live status page there (loopback only unless --http-bind)")
    p.add_argument("--http-bind", action="store_true",
                   help="allow --http on an address other than loopback (the page can set the "
                   "target with the token printed at start-up)")
    p.add_argument("--duration", type=number(lo=0.0, lo_open=True, hi=MAX_DURATION_S),
                   metavar="S", help="stop after S seconds (at most "
                   f"{MAX_DURATION_S:g}; without it: until stopped)")
    p.add_argument("--quiet", action="store_true", help="no status line on the terminal")
    p.add_argument("--realtime", action="store_true",
                   help="run at real-time priority (SCHED_FIFO 10; needs root or "
                   "CAP_SYS_NICE): the set-point latency tail then no longer waits for "
                   "other processes")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..io.mavlink import LinkError, parse_url
    from ..io.mavlink.signing import KEY_ENV, state_path_for
    from ..live import ManagerConfig, Service, ServiceConfig

    links = [("--autopilot", args.autopilot)] + [("--gcs", g) for g in args.gcs] + (
        [("--gimbal", args.gimbal)] if args.gimbal != "sim" else [])
    check_link_options(links)
    if not (1.0 <= args.rate <= 1000.0) or not math.isfinite(args.rate):
        raise CLIError(f"--rate must be within 1..1000 Hz; got {args.rate:g}")
    for name in ("sysid", "compid", "device_compid"):
        v = getattr(args, name)
        if not 1 <= v <= 255:
            raise CLIError(f"--{name.replace('_', '-')} must be within 1..255; got {v}")
    key = signing_key(args)
    if args.require_signing and key is None:
        raise CLIError(f"--require-signing needs --signing-key-file or {KEY_ENV}")
    sign_state = args.signing_state or (state_path_for(args.signing_key_file)
                                        if args.signing_key_file else None)
    if not (args.udp_peer_timeout > 0 and math.isfinite(args.udp_peer_timeout)):
        raise CLIError(f"--udp-peer-timeout must be > 0 s; got {args.udp_peer_timeout:g}")
    http = None
    if args.http:
        import ipaddress

        from ..live.http import parse_bind

        try:
            http = parse_bind(args.http)
        except ValueError as e:
            raise CLIError(f"--http: {e}") from None
        try:
            loopback = http[0] == "localhost" or ipaddress.ip_address(http[0]).is_loopback
        except ValueError:
            loopback = False
        if not loopback and not args.http_bind:
            raise CLIError(f"--http {args.http}: not a loopback address; add --http-bind to "
                           "serve the page beyond this machine")
        if not loopback:
            print(f"steadyaim serve: warning: the live page on {args.http} is reachable from "
                  "other machines; anyone with the token can move the gimbal", file=sys.stderr)
    mount = assumed_mount_matrix(args, "zxy")
    mc = ManagerConfig(sysid=args.sysid, compid=args.compid, device_compid=args.device_compid,
                       rate=args.rate, mount=(0.0, 0.0, 0.0) if mount is None else mount,
                       filter=args.filter, on_attitude_loss=args.on_attitude_loss,
                       setpoint=args.setpoint)
    sim_mount = None
    if args.sim_mount is not None:  # "" too: an empty value is an error
        from ._inputs import parse_attitude

        # the rule of --mount: pitch within ±90°, yaw and roll reduced exactly
        sim_mount = tuple(math.radians(v) for v in parse_attitude(args.sim_mount, "--sim-mount"))
    cfg = ServiceConfig(autopilot=args.autopilot, gcs=list(args.gcs), gimbal=args.gimbal,
                        manager=mc, key=key, require_signing=args.require_signing,
                        status_json=args.status_json, record=args.record,
                        status_line=not args.quiet and sys.stderr.isatty(),
                        sim_mount=sim_mount, http=http,
                        udp_peer_timeout=args.udp_peer_timeout,
                        signing_state=sign_state if key is not None else None)
    if args.realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (AttributeError, PermissionError, OSError) as e:
            raise CLIError(f"--realtime: cannot set SCHED_FIFO ({e})") from None
    try:
        svc = Service(cfg, console=stderr_console)
    except LinkError as e:  # named by its option: "--gcs udpin:...: cannot bind: ..."
        opt = next((o for o, u in links if u == e.url), "--http" if args.http else "link")
        raise CLIError(f"{opt} {args.http if opt == '--http' else e.url}: {e.reason}"
                       ) from None
    for link in svc.links:  # a listener asked for port 0: say which one it got
        if link.kind in ("udpin", "tcpin") and parse_url(link.url)[2] == 0:
            print(LISTENING.format(name=link.name, kind=link.kind, host=link.host,
                                   port=link.port), file=sys.stderr, flush=True)
    if svc.http is not None:
        print(f"steadyaim serve: live page {svc.http.login_url} (the token is its cookie "
              "once opened)", file=sys.stderr, flush=True)

    run_until_signalled(svc, args.duration)
    if getattr(svc, "record_path", None):
        print(f"steadyaim serve: recorded {svc.record_path}", file=sys.stderr)
    return 0
