"""``steadyaim gimbal``: a simulated MAVLink Gimbal Protocol v2 gimbal device (docs/live.md)."""

from __future__ import annotations

import argparse
import math
import sys

from ._common import CLIError, run_until_signalled, signing_key
from ._inputs import check_link_options, number
from .serve import MAX_DURATION_S


def register(sub) -> None:
    p = sub.add_parser(
        "gimbal",
        help="run the simulated two-joint gimbal as a MAVLink gimbal device",
        description="A MAVLink Gimbal Protocol v2 gimbal device (component 154 by default): "
        "steadyaim's two-joint servo plant at 1 kHz, stabilised with its own simulated IMU, "
        "driven by GIMBAL_DEVICE_SET_ATTITUDE from a gimbal manager (ArduPilot MNT1_TYPE 6, "
        "PX4, steadyaim serve --gimbal URL) and moved by the vehicle's attitude from "
        "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE. URLs as for serve. See docs/live.md.",
    )
    p.add_argument("--link", required=True, metavar="URL",
                   help="link to the gimbal manager (e.g. udpin:127.0.0.1:14580)")
    p.add_argument("--sysid", type=int, default=None,
                   help="system id (default: the autopilot's, from its first HEARTBEAT)")
    p.add_argument("--compid", type=int, default=154,
                   help="component id (default 154, MAV_COMP_ID_GIMBAL)")
    p.add_argument("--mount", metavar="Y,P,R", default="0,0,0",
                   help="installation on the vehicle (turntable from body), degrees")
    p.add_argument("--report-yaw", choices=("vehicle", "earth"), default="vehicle",
                   help="yaw frame of GIMBAL_DEVICE_ATTITUDE_STATUS (default vehicle: how "
                   "ArduPilot reads it; both are flagged per common.xml)")
    p.add_argument("--status-rate", type=float, default=50.0, metavar="HZ",
                   help="GIMBAL_DEVICE_ATTITUDE_STATUS rate (default 50)")
    p.add_argument("--signing-key-file", metavar="FILE",
                   help="sign what it sends with this MAVLink 2 key (as serve's option; or set "
                   "STEADYAIM_SIGNING_KEY). See docs/security.md")
    p.add_argument("--signing-key", metavar="...", help=argparse.SUPPRESS)  # refused: see run
    p.add_argument("--duration", type=number(lo=0.0, lo_open=True, hi=MAX_DURATION_S),
                   metavar="S", help="stop after S seconds (at most "
                   f"{MAX_DURATION_S:g}; without it: until stopped)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..io.mavlink import LinkError, parse_url
    from ..live.device import SimGimbalDevice
    from ..live.gimbal import DeviceLink
    from ._common import floats

    check_link_options([("--link", args.link)])
    kind, host, port = parse_url(args.link)
    for name in ("sysid", "compid"):
        v = getattr(args, name)
        if v is not None and not 1 <= v <= 255:
            raise CLIError(f"--{name} must be within 1..255; got {v}")
    if not (0.1 <= args.status_rate <= 1000.0):
        raise CLIError(f"--status-rate must be within 0.1..1000 Hz; got {args.status_rate:g}")
    mount = tuple(math.radians(v) for v in floats(args.mount, 3, "--mount"))
    key = signing_key(args)
    # its own IMU: the device knows its true installation (assumed = true mount)
    dev = SimGimbalDevice(args.sysid, args.compid, mount=mount, assumed_mount=mount,
                          status_rate=args.status_rate, report_frame=args.report_yaw)
    try:
        runner = DeviceLink(args.link, dev, key=key)
    except LinkError as e:
        raise CLIError(f"--link {args.link}: {e.reason}") from None
    ln = runner.link
    if ln.kind in ("udpin", "tcpin") and port == 0:
        print(f"steadyaim gimbal: link listening on {ln.kind}:{ln.host}:{ln.port}",
              file=sys.stderr, flush=True)

    run_until_signalled(runner, args.duration)
    print(f"steadyaim gimbal: {runner.received} messages in, {runner.sent} out, "
          f"{dev.steps} plant steps", file=sys.stderr)
    return 0
