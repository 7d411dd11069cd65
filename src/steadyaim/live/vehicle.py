"""A flight log or a simulated flight played out as a MAVLink vehicle.

:class:`VehiclePlayer` (I/O-free) holds the attitude and position series and hands out,
for a play-back time, the messages due: HEARTBEAT (1 Hz), ATTITUDE_QUATERNION and
ATTITUDE at every attitude sample, GLOBAL_POSITION_INT at every sample with a usable
position (at most 50 Hz), HOME_POSITION (the first usable position, 1 Hz and on request)
and SYSTEM_TIME (1 Hz). Commands addressed to it are ACKed (REQUEST_MESSAGE for
HOME_POSITION is served, everything else is UNSUPPORTED) so clients do not stall.
:func:`play` runs it on a link at the recorded timing (``speed`` times faster).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..geometry.rotations import quat_from_attitude
from ..io.mavlink.codec import mavlink2 as M
from ..io.mavlink.codec import new_encoder
from .outputs import pack_next

__all__ = ["VehiclePlayer", "play", "player_from_log", "player_from_flight"]


class VehiclePlayer:
    """MAVLink vehicle from time series (see the module docstring).

    Parameters
    ----------
    t : (N,) sample times, s (strictly increasing; any origin)
    C_body_from_geo : (N, 3, 3)
    rates_body : (N, 3) or None
        Body rates, rad/s (x right, y forward, z up); differentiated from the attitude
        when None.
    lat_deg, lon_deg, alt_m : (N,) position (alt MSL), NaN where unknown
    sysid, compid : int
    """

    def __init__(self, t, C_body_from_geo, lat_deg, lon_deg, alt_m, *, rates_body=None,
                 sysid: int = 1, compid: int = 1):
        self.t = np.asarray(t, dtype=float) - float(t[0])
        n = self.t.shape[0]
        if n < 2:
            raise ValueError("a vehicle needs at least two attitude samples")
        self.q = quat_from_attitude(np.asarray(C_body_from_geo, dtype=float), check=False)
        C = np.asarray(C_body_from_geo)
        from ..geometry.rotations import euler_from_matrix

        self.ypr = np.stack(euler_from_matrix(C), axis=-1)
        if rates_body is None:
            rates_body = _rates_from_attitude(self.t, C)
        self.rates = np.asarray(rates_body, dtype=float)
        self.lat = np.asarray(lat_deg, dtype=float)
        self.lon = np.asarray(lon_deg, dtype=float)
        self.alt = np.asarray(alt_m, dtype=float)
        valid = np.isfinite(self.lat) & np.isfinite(self.lon) & np.isfinite(self.alt)
        self.valid = valid
        self.home: tuple[float, float, float] | None = None
        if valid.any():
            i = int(np.argmax(valid))
            self.home = (float(self.lat[i]), float(self.lon[i]), float(self.alt[i]))
        self.vel_ned = _velocity_ned(self.t, self.lat, self.lon, self.alt)
        self.sysid = sysid
        self.compid = compid
        self.duration = float(self.t[-1])
        self.reset()

    def reset(self) -> None:
        self._i = 0
        self._next_hb = 0.0
        self._next_slow = 0.0
        self._last_pos = -1.0
        self._offset_ms = 0  # boot-time offset added per loop, so time never goes backwards

    def due(self, t_play: float) -> list:
        """Messages due up to play-back time ``t_play`` (s from the start)."""
        out = []
        if t_play >= self._next_hb:
            self._next_hb += 1.0
            out.append(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC,
                                                   M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                                                   M.MAV_STATE_ACTIVE, 3))
        if t_play >= self._next_slow:
            self._next_slow += 1.0
            out.append(M.MAVLink_system_time_message(int(time.time() * 1e6),
                                                     self._boot_ms(t_play)))
            h = self.home_message(t_play)
            if h is not None:
                out.append(h)
        while self._i < self.t.shape[0] and self.t[self._i] <= t_play:
            out.extend(self._sample(self._i))
            self._i += 1
        return out

    @property
    def finished(self) -> bool:
        return self._i >= self.t.shape[0]

    def _boot_ms(self, t):
        return int(round(t * 1000)) + self._offset_ms

    def _sample(self, i):
        ms = self._boot_ms(self.t[i])
        q = self.q[i]
        wx, wy, wz = self.rates[i]
        y, p, r = self.ypr[i]
        # FRD body rates: roll = forward (y RFU), pitch = right (x), yaw = down (-z)
        out = [M.MAVLink_attitude_quaternion_message(ms, q[0], q[1], q[2], q[3], wy, wx, -wz,
                                                     [0.0, 0.0, 0.0, 0.0]),
               M.MAVLink_attitude_message(ms, r, p, y, wy, wx, -wz)]
        if self.valid[i] and self.t[i] - self._last_pos >= 0.02:
            self._last_pos = self.t[i]
            vn, ve, vd = self.vel_ned[i]
            home_alt = self.home[2] if self.home else 0.0
            hdg = int(round(math.degrees(y) % 360 * 100)) % 36000
            out.append(M.MAVLink_global_position_int_message(
                ms, int(round(self.lat[i] * 1e7)), int(round(self.lon[i] * 1e7)),
                int(round(self.alt[i] * 1e3)), int(round((self.alt[i] - home_alt) * 1e3)),
                _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), hdg))
        return out

    def home_message(self, t_play):
        if self.home is None:
            return None
        la, lo, al = self.home
        return M.MAVLink_home_position_message(int(round(la * 1e7)), int(round(lo * 1e7)),
                                               int(round(al * 1e3)), 0.0, 0.0, 0.0,
                                               [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                               int(time.time() * 1e6))

    def handle(self, msg, t_play: float) -> list:
        """ACK commands addressed to the vehicle (HOME_POSITION requests are served)."""
        t = msg.get_type()
        if t not in ("COMMAND_LONG", "COMMAND_INT"):
            return []
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (0, self.compid):
            return []
        hdr = msg._header
        if t == "COMMAND_LONG" and msg.command == 512 and int(msg.param1) == 242 and \
                self.home is not None:
            return [M.MAVLink_command_ack_message(512, M.MAV_RESULT_ACCEPTED, 0, 0,
                                                  hdr.srcSystem, hdr.srcComponent),
                    self.home_message(t_play)]
        if msg.target_component == 0:
            return []
        return [M.MAVLink_command_ack_message(msg.command, M.MAV_RESULT_UNSUPPORTED, 0, 0,
                                              hdr.srcSystem, hdr.srcComponent)]


def _i16(v):
    return int(max(-32767, min(32767, round(float(v))))) if math.isfinite(v) else 0


def _rates_from_attitude(t, C):
    """Body rates (RFU) from successive attitude matrices: ``[w x] ≈ -(dC/dt) C^T``."""
    w = np.zeros((t.shape[0], 3))
    if t.shape[0] < 2:
        return w
    dC = np.gradient(C, t, axis=0)
    W = -np.einsum("nij,nkj->nik", dC, C)
    w[:, 0] = 0.5 * (W[:, 2, 1] - W[:, 1, 2])
    w[:, 1] = 0.5 * (W[:, 0, 2] - W[:, 2, 0])
    w[:, 2] = 0.5 * (W[:, 1, 0] - W[:, 0, 1])
    return w


def _velocity_ned(t, lat, lon, alt):
    v = np.zeros((t.shape[0], 3))
    ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt)
    if ok.sum() < 2:
        return v
    import pymap3d

    i0 = int(np.argmax(ok))
    n, e, d = pymap3d.geodetic2ned(lat[ok], lon[ok], alt[ok], lat[i0], lon[i0], alt[i0])
    tt = t[ok]
    for k, comp in enumerate((n, e, d)):
        v[ok, k] = np.gradient(comp, tt)
    return v


def player_from_log(log, *, sysid: int = 1) -> VehiclePlayer:
    """:class:`VehiclePlayer` of a :class:`steadyaim.io.logs.FlightLog`."""
    rates = None
    if log.gyro is not None:
        g = log.gyro
        gt = np.asarray(g.time, dtype=float)
        gw = np.asarray(g.rates_body, dtype=float)
        if gw.ndim == 2 and gt.shape[0] >= 2:
            rates = np.stack([np.interp(log.time, gt, gw[:, k]) for k in range(3)], axis=-1)
    lat = np.where(log.position_valid, log.lat_deg, np.nan)
    lon = np.where(log.position_valid, log.lon_deg, np.nan)
    alt = np.where(log.position_valid, log.alt_m, np.nan)
    return VehiclePlayer(log.time, log.C_body_from_geo, lat, lon, alt, rates_body=rates,
                         sysid=sysid)


def player_from_flight(flight, position, *, sysid: int = 1) -> VehiclePlayer:
    """:class:`VehiclePlayer` of a simulated :class:`steadyaim.sim.Flight` (INS attitude),
    hovering at ``position`` = (lat deg, lon deg, alt m MSL)."""
    from ..geometry.rotations import attitude_matrix

    a = flight.attitude_ins
    C = attitude_matrix(a[:, 0], a[:, 1], a[:, 2])
    n = len(flight)
    lat = np.full(n, float(position[0]))
    lon = np.full(n, float(position[1]))
    alt = np.full(n, float(position[2]))
    return VehiclePlayer(flight.t, C, lat, lon, alt, rates_body=flight.gyro_body, sysid=sysid)


def play(player: VehiclePlayer, url, *, speed: float = 1.0, loop: bool = False,
         duration: float | None = None, key: bytes | None = None, should_stop=None,
         progress=None, stats: dict | None = None) -> int:
    """Play ``player`` on the link ``url`` (or an open :class:`~steadyaim.io.mavlink.Link`,
    closed at the end) at the recorded timing; messages sent (those the
    link took; ``stats``, if given, receives the link's counters, ``tx_dropped`` among them).

    Ends at the end of the series (or after ``duration`` s of wall time, or when
    ``should_stop()`` is true); ``loop`` starts over at the end. A link that cannot be
    opened (a refused ``tcp:``, a busy port, a device that is no serial port) is a
    :class:`~steadyaim.io.mavlink.LinkError` before anything is played.
    """
    from ..io.mavlink import Link

    if not (speed > 0 and math.isfinite(speed)):
        raise ValueError(f"speed must be > 0; got {speed}")
    link = url if isinstance(url, Link) else Link(url, "vehicle", key=key)
    enc = new_encoder(player.sysid, player.compid, key=key)
    sent = 0
    t_wall0 = time.monotonic()
    base = 0.0  # play time at the start of this loop
    loop_ms = 0
    try:
        while True:
            now = time.monotonic()
            if duration is not None and now - t_wall0 >= duration:
                break
            if should_stop is not None and should_stop():
                break
            t_play = (now - t_wall0) * speed - base
            for m in player.due(t_play):
                link.send(pack_next(m, enc))
                sent += 1
            for m in link.read():
                for r in player.handle(m, t_play):
                    link.send(pack_next(r, enc))
                    sent += 1
            if progress is not None:
                progress(min(t_play / max(player.duration, 1e-9), 1.0))
            if player.finished and t_play >= player.duration:
                if not loop:
                    break
                base += player.duration + 0.01
                loop_ms += int((player.duration + 0.01) * 1000)
                player.reset()
                player._offset_ms = loop_ms
                continue
            # sleep to the next sample (at most 5 ms, to answer commands promptly)
            nxt = player.t[player._i] if not player.finished else player.duration
            wait = (nxt - t_play) / speed
            link_fds = link.filenos()
            import select

            timeout = max(0.0, min(wait, 0.005))
            if link_fds:
                select.select(link_fds, [], [], timeout)
            else:
                time.sleep(timeout)
    finally:
        link.close()
        if stats is not None:
            stats.update(link.stats.as_dict())
    return min(sent, link.stats.tx_msgs)
