"""The autopilot's mission, followed by the gimbal manager: its ROI items flown by ``serve``.

With an external gimbal manager (ArduPilot ``MNT1_TYPE 0``, PX4 ``MNT_MODE_IN -1``) the
autopilot executes a mission's DO_SET_ROI_* items itself and nothing reaches the companion.
:class:`MissionFollower` (I/O-free, like the manager: ``handle(msg, now)`` and
``update(now)`` return the messages to send as the manager's component) therefore

1. **downloads** the mission by the MAVLink mission protocol (MISSION_REQUEST_LIST ->
   MISSION_COUNT -> MISSION_REQUEST_INT per item, in order -> MISSION_ITEM_INT ... ->
   MISSION_ACK): each request is repeated after :data:`TIMEOUT` s without its answer, at
   most :data:`RETRIES` times, then the download is abandoned (a STATUSTEXT) and tried again
   :data:`RETRY_AFTER` s later. It downloads once the autopilot is known, again when
   MISSION_CURRENT's ``total`` changes (not compared with the count: the spec lets an
   autopilot leave out its home item, and ArduPilot does), and after an upload is
   seen (a MISSION_COUNT or MISSION_CLEAR_ALL to the autopilot from someone else: the
   ground station's upload going through serve's router; read once the autopilot ACKs it
   to them, at the latest :data:`UPLOAD_WAIT` s later);
2. **follows** it: ArduPilot runs the DO items between two NAV items when it starts the
   second NAV item (``AP_Mission::advance_current_nav_cmd`` starts the first DO found on
   the way to the next NAV command, ``advance_current_do_cmd`` the others up to that NAV
   command). So when MISSION_CURRENT's ``seq`` becomes a NAV item ``s`` (or
   MISSION_ITEM_REACHED reports the NAV item before it), the ROI items after the previous
   NAV item and before ``s`` are applied, in order;
3. **applies** each through the manager's own command handler
   (:meth:`GimbalManager.mission_command`: the code path of its COMMAND_INT form), as
   the autopilot: DO_SET_ROI_LOCATION (ArduCopter 4.6.2 hands it back as 195), the older
   DO_SET_ROI (201), DO_SET_ROI_NONE, DO_SET_ROI_SYSID,
   DO_SET_ROI_WPNEXT_OFFSET (the waypoint flown to, :attr:`GimbalManager.next_waypoint`,
   kept up to date as the mission goes on, PX4's reading), DO_MOUNT_CONTROL (as angles:
   ArduPilot's mission does not keep its mode) and
   DO_GIMBAL_MANAGER_PITCHYAW (which needs control: while nobody is primary the
   autopilot takes it first, as PX4's navigator does for its mission).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..io.mavlink.codec import mavlink2 as M
from . import outputs as out_

__all__ = ["MissionFollower", "MissionItem", "ROI_COMMANDS", "TIMEOUT", "RETRIES",
           "RETRY_AFTER", "UPLOAD_WAIT", "is_nav"]

#: Seconds without the answer to a mission request before it is sent again (the spec asks
#: for a timeout and a bounded number of repeats without fixing them: a choice).
TIMEOUT = 1.5
#: Repeats of one request before the download is abandoned.
RETRIES = 5
#: Seconds before an abandoned download is tried again.
RETRY_AFTER = 10.0
#: Longest wait for the autopilot's MISSION_ACK of an upload seen (s); then it is read.
UPLOAD_WAIT = 30.0

MISSION = M.MAV_MISSION_TYPE_MISSION

#: The mission items the manager executes (the gimbal's), by MAV_CMD.
ROI_COMMANDS = frozenset({
    M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
    M.MAV_CMD_DO_SET_ROI_NONE, M.MAV_CMD_DO_SET_ROI_SYSID, M.MAV_CMD_DO_SET_ROI,
    M.MAV_CMD_DO_MOUNT_CONTROL, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW})

#: NAV commands above MAV_CMD_NAV_LAST (ArduPilot's ``AP_Mission::is_nav_cmd``).
_NAV_EXTRA = frozenset({M.MAV_CMD_NAV_SET_YAW_SPEED, 42702, 42703})


def is_nav(command: int) -> bool:
    """A NAV command (ArduPilot: id <= MAV_CMD_NAV_LAST, and three later ones)."""
    return command <= M.MAV_CMD_NAV_LAST or command in _NAV_EXTRA


@dataclass(frozen=True)
class MissionItem:
    """One item in MISSION_ITEM_INT form: ``p`` = param1-4, x, y (lat, lon deg * 1e7 in the
    global frames), z."""

    seq: int
    frame: int
    command: int
    p: tuple

    @property
    def has_location(self) -> bool:
        return self.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT,
                              M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                              M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) and \
            (self.p[4] != 0 or self.p[5] != 0)


def _item(msg) -> MissionItem:
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":  # the float form: degrees (a non-finite one: 0)
        x, y = (int(round(v * 1e7)) if math.isfinite(v) and abs(v) <= 360 else 0
                for v in (x, y))
    return MissionItem(int(msg.seq), int(msg.frame), int(msg.command),
                       (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z))


class MissionFollower:
    """Download and follow the autopilot's mission for ``manager`` (module docstring).

    Attributes
    ----------
    items : list of MissionItem or None
        The mission last downloaded (None: none yet).
    downloads, failures : int
        Downloads completed and abandoned.
    applied : list
        ``(seq, command, MAV_RESULT)`` of every item applied, oldest first (last 50).
    """

    def __init__(self, manager, *, timeout: float = TIMEOUT, retries: int = RETRIES,
                 retry_after: float = RETRY_AFTER):
        self.mgr = manager
        self.timeout, self.retries, self.retry_after = timeout, retries, retry_after
        self.items: list[MissionItem] | None = None
        self.state = "idle"  # idle, count (MISSION_REQUEST_LIST sent), items
        self._count = 0
        self._got: list[MissionItem] = []
        self._deadline = math.inf
        self._tries = 0
        self._due = 0.0  # when a download should start (inf: not wanted)
        self._upload_until = -math.inf  # someone's upload runs: no download before then
        self.current: int | None = None  # MISSION_CURRENT seq
        self.total: int | None = None
        self.mission_state = 0
        self._active = False
        self._block_for: int | None = None  # the NAV item whose DO block was applied last
        self._wpnext: MissionItem | None = None  # the WPNEXT_OFFSET item in force
        self._wpnext_control = None
        self._interval_asked = 0
        self._interval_time = -math.inf
        self._current_heard = -math.inf
        self.downloads = 0
        self.failures = 0
        self.applied: list[tuple] = []

    def summary(self) -> dict:
        """What the status shows: items, MISSION_CURRENT seq, downloads, failures, the last
        items applied ``[seq, command, MAV_RESULT]``."""
        return {"items": None if self.items is None else len(self.items),
                "current": self.current, "downloads": self.downloads,
                "failures": self.failures, "applied": [list(a) for a in self.applied[-5:]]}

    # ------------------------------------------------------------------ helpers
    @property
    def autopilot(self) -> tuple | None:
        return self.mgr.autopilot

    def _me(self) -> tuple:
        return (self.mgr.cfg.sysid, self.mgr.cfg.compid)

    def _from_autopilot(self, msg) -> bool:
        h = msg._header
        return self.autopilot is not None and (h.srcSystem, h.srcComponent) == self.autopilot

    def _to_me(self, msg) -> bool:
        return (msg.target_system, msg.target_component) == self._me()

    def _request(self, now: float, msg) -> list:
        self._deadline = now + self.timeout
        return [msg]

    def _ask_count(self, now):
        self.state = "count"
        self._tries = 0
        return self._request(now, M.MAVLink_mission_request_list_message(*self.autopilot,
                                                                          MISSION))

    def _ask_item(self, now):
        return self._request(now, M.MAVLink_mission_request_int_message(
            *self.autopilot, len(self._got), MISSION))

    # ------------------------------------------------------------------ in
    def handle(self, msg, now: float) -> list:
        """One mission message seen on any link (addressed to anyone): what to send."""
        t = msg.get_type()
        out: list = []
        if self.autopilot is None:
            return out
        if getattr(msg, "mission_type", MISSION) != MISSION:
            return out  # fence and rally points are not the mission
        if t in ("MISSION_COUNT", "MISSION_CLEAR_ALL") and not self._from_autopilot(msg) \
                and (msg.target_system, msg.target_component) == self.autopilot:
            # an upload (or clear) has begun: read the mission once the autopilot ACKs it
            # (or UPLOAD_WAIT s later); a download of ours under way would mix two missions
            self._upload_until = now + UPLOAD_WAIT
            self._due = min(self._due, now)
            if self.state != "idle":
                self.state, self._got, self._deadline = "idle", [], math.inf
            return out
        if not self._from_autopilot(msg):
            return out
        if t == "MISSION_ACK" and not self._to_me(msg):
            if now < self._upload_until:  # someone's upload ended: read the mission back
                self._upload_until = -math.inf
                self._due = min(self._due, now)
        elif t == "MISSION_COUNT" and self._to_me(msg) and self.state == "count":
            self._count, self._got, self._tries = int(msg.count), [], 0
            self.state = "items"
            if self._count == 0:
                return self._finish(now)
            out += self._ask_item(now)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM") and self._to_me(msg) and \
                self.state == "items" and msg.seq == len(self._got):
            self._got.append(_item(msg))
            self._tries = 0
            if len(self._got) == self._count:
                return self._finish(now)
            out += self._ask_item(now)
        elif t == "MISSION_ACK" and self._to_me(msg) and self.state != "idle":
            self._abandon(now, f"mission download refused (MAV_MISSION_RESULT {msg.type})",
                          out)
        elif t == "MISSION_CURRENT":
            out += self._on_current(msg, now)
        elif t == "MISSION_ITEM_REACHED":
            nxt = self._next_nav(int(msg.seq) + 1)
            if nxt is not None:
                out += self._enter(nxt.seq, now)
        return out

    def _on_current(self, msg, now) -> list:
        self._current_heard = now
        total = getattr(msg, "total", 0)  # 0: not supported; ArduPilot excludes home
        self.mission_state = getattr(msg, "mission_state", 0)
        if total and self.total and total != self.total:
            self._due = min(self._due, now)  # MISSION_CURRENT shows another mission
        self.total = total or self.total
        seq = int(msg.seq)
        active = self.mission_state in (0, M.MISSION_STATE_ACTIVE)  # 0: not reported
        began = active and not self._active  # e.g. AUTO entered at the current item
        changed = seq != self.current
        self.current, self._active = seq, active
        if self.mission_state in (M.MISSION_STATE_NOT_STARTED, M.MISSION_STATE_COMPLETE):
            self._block_for = None  # a new run of the mission runs its items again
        if not active or not (changed or began):
            return []
        return self._enter(seq, now)

    # ------------------------------------------------------------------ download
    def _finish(self, now) -> list:
        self.items = self._got
        self._got = []
        self.state = "idle"
        self._deadline = math.inf
        self._due = math.inf
        self.downloads += 1
        self._block_for = None
        out = [M.MAVLink_mission_ack_message(*self.autopilot, M.MAV_MISSION_ACCEPTED, MISSION)]
        self.mgr.statustexts.append(f"mission: {len(self.items)} items downloaded")
        if self.current is not None and self.mission_state in (0, M.MISSION_STATE_ACTIVE):
            out += self._enter(self.current, now)
        return out

    def _abandon(self, now, why, out) -> None:
        self.state = "idle"
        self._got = []
        self._deadline = math.inf
        self._due = now + self.retry_after
        self.failures += 1
        self.mgr._text(f"gimbal: {why}; retry in {self.retry_after:g} s", out)

    def update(self, now: float) -> list:
        """Start a download when one is due, repeat an unanswered request (bounded), ask for
        MISSION_CURRENT when the autopilot does not stream it."""
        out: list = []
        if self.autopilot is None:
            return out
        if self.state == "idle" and now >= self._due and now >= self._upload_until:
            out += self._ask_count(now)
        elif self.state != "idle" and now >= self._deadline:
            if self._tries >= self.retries:
                what = "count" if self.state == "count" else f"item {len(self._got)}"
                self._abandon(now, f"no answer to the mission {what} request", out)
            else:
                self._tries += 1
                out += (self._request(now, M.MAVLink_mission_request_list_message(
                    *self.autopilot, MISSION)) if self.state == "count" else
                        self._ask_item(now))
        if now - self._current_heard > 3.0 and self._interval_asked < 3 and \
                now - self._interval_time > 3.0:
            self._interval_asked += 1
            self._interval_time = now
            out.append(out_.command_long(self.autopilot, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                         42, 1_000_000))  # MISSION_CURRENT at 1 Hz
        return out

    # ------------------------------------------------------------------ following
    def _next_nav(self, start: int) -> MissionItem | None:
        for it in (self.items or [])[max(start, 0):]:
            if is_nav(it.command):
                return it
        return None

    def _waypoint(self, seq: int):
        """The location flown to from NAV item ``seq`` on (for WPNEXT_OFFSET)."""
        for it in (self.items or [])[max(seq, 0):]:
            if is_nav(it.command) and it.has_location:
                return (it.p[4], it.p[5], it.p[6], it.frame)
        return None

    def block(self, seq: int) -> list[MissionItem]:
        """The ROI items ArduPilot runs when it starts NAV item ``seq``: those after the
        NAV item before it."""
        items = self.items or []
        prev = max((it.seq for it in items[:seq] if is_nav(it.command)), default=-1)
        return [it for it in items[prev + 1:seq] if it.command in ROI_COMMANDS]

    def _enter(self, seq: int, now: float) -> list:
        """The mission is now flying to item ``seq``."""
        out: list = []
        if self.items is None or not 0 <= seq < len(self.items):
            return out
        self.mgr.set_next_waypoint(self._waypoint(seq))
        if seq == self._block_for:
            return out
        self._block_for = seq
        todo = self.block(seq)
        if not todo and self._wpnext is not None and self.mgr.control is self._wpnext_control:
            todo = [self._wpnext]  # WPNEXT: on to the next waypoint, the same offsets
        for it in todo:
            out += self._apply(it, now)
        return out

    def _apply(self, it: MissionItem, now: float) -> list:
        mgr = self.mgr
        out: list = []
        if it.command == M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW and mgr.primary == (0, 0):
            _, o = mgr.mission_command(M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                                       (-2, -2, -1, -1, 0, 0, 0), M.MAV_FRAME_MISSION, now)
            out += o
        p, command = it.p, it.command
        if command == M.MAV_CMD_DO_SET_ROI_LOCATION and not any(p[4:7]):
            command = M.MAV_CMD_DO_SET_ROI_NONE  # ArduCopter's do_roi: a zero location clears
        elif command == M.MAV_CMD_DO_MOUNT_CONTROL:
            # ArduPilot's mission keeps only pitch, roll, yaw (AP_Mission: the mode, param7,
            # is not stored; it comes back 0 = RETRACT) and points at those angles
            p = (*p[:6], M.MAV_MOUNT_MODE_MAVLINK_TARGETING)
        result, o = mgr.mission_command(command, p, it.frame, now)
        out += o
        self.applied.append((it.seq, it.command, result))
        del self.applied[:-50]
        if it.command == M.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET and result == M.MAV_RESULT_ACCEPTED:
            self._wpnext, self._wpnext_control = it, mgr.control
        elif result == M.MAV_RESULT_ACCEPTED:
            self._wpnext = self._wpnext_control = None
        if result != M.MAV_RESULT_ACCEPTED:
            mgr._text(f"gimbal: mission item {it.seq} (command {it.command}) not applied "
                      f"(MAV_RESULT {result})", out)
        else:
            mgr.statustexts.append(f"mission: item {it.seq} (command {it.command}) applied")
            del mgr.statustexts[:-20]
        return out
