"""MAVLink routing table (the rules of the MAVLink routing spec, as mavlink-router uses them),
with one route per component.

* Every message teaches the table where its source ``(sysid, compid)`` lives: the first
  endpoint it is heard on. The same identity arriving on another endpoint is *not*
  admitted (:meth:`Router.admit` is false: the caller drops and counts it) until it has
  been silent on its own endpoint for :data:`ROUTE_TIMEOUT` s; then the route moves.
  A :meth:`~Router.pin` ned identity (the autopilot on its link, the gimbal device on its
  link, the in-process components) never moves.
* A message with no target, or ``target_system == 0``, is a broadcast: it goes to
  every endpoint except the one it came in on.
* A message addressed to ``(sys, comp)`` goes to the endpoint of that component;
  ``comp == 0`` (or a component not heard yet on a known system) goes to the endpoints
  of the system's components. An unknown target system is not forwarded.
* Nothing is ever sent back on the endpoint it came from.

Endpoints are any hashable objects (``Link`` instances, in-process components); the
router only computes where a message goes. Time is passed in (``now``, s, monotonic).
"""

from __future__ import annotations

__all__ = ["Router", "target_of", "ROUTE_TIMEOUT"]

#: A component silent on its endpoint for this long (s) may be heard on another one.
ROUTE_TIMEOUT = 10.0


def target_of(msg) -> tuple[int, int]:
    """``(target_system, target_component)`` of a pymavlink message (0, 0 when it has none)."""
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    try:
        return int(ts), int(tc)
    except (TypeError, ValueError):
        return 0, 0


class Router:
    """Where each message goes (see the module docstring).

    Parameters
    ----------
    timeout : float
        :data:`ROUTE_TIMEOUT` unless told.
    """

    def __init__(self, timeout: float = ROUTE_TIMEOUT):
        self.timeout = float(timeout)
        self.endpoints: list = []
        self._route: dict[tuple[int, int], list] = {}  # (sys, comp) -> [endpoint, heard, pinned]
        self._by_sys: dict[int, list] = {}
        self.routed = 0

    def add(self, endpoint) -> None:
        self.endpoints.append(endpoint)

    def _rebuild_sys(self, sysid: int) -> None:
        lst: list = []
        for (s, _c), (e, _t, _p) in self._route.items():
            if s == sysid and e not in lst:
                lst.append(e)
        self._by_sys[sysid] = lst

    def pin(self, sysid: int, compid: int, endpoint, now: float = 0.0) -> None:
        """``(sysid, compid)`` lives on ``endpoint`` for good (replacing any learnt route)."""
        self._route[(sysid, compid)] = [endpoint, now, True]
        self._rebuild_sys(sysid)

    def learn(self, sysid: int, compid: int, endpoint, now: float = 0.0) -> None:
        """Same as :meth:`admit`, the answer ignored."""
        self.admit(sysid, compid, endpoint, now)

    def owner(self, sysid: int, compid: int):
        """The endpoint ``(sysid, compid)`` is routed to (None: not heard)."""
        r = self._route.get((sysid, compid))
        return None if r is None else r[0]

    def admit(self, sysid: int, compid: int, endpoint, now: float = 0.0) -> bool:
        """Whether a message from ``(sysid, compid)`` heard on ``endpoint`` at ``now`` is
        believed: its first endpoint (learnt now), or its own, or another one after
        :attr:`timeout` s of silence on its own (then the route moves). System 0 (no
        sender) is admitted and not learnt."""
        if sysid == 0:
            return True
        r = self._route.get((sysid, compid))
        if r is None:
            self._route[(sysid, compid)] = [endpoint, now, False]
            self._rebuild_sys(sysid)
            return True
        if r[0] is endpoint or r[0] == endpoint:
            r[1] = now
            return True
        if r[2] or now - r[1] <= self.timeout:
            return False
        r[0], r[1] = endpoint, now
        self._rebuild_sys(sysid)
        return True

    def known(self) -> dict:
        """``{(sysid, compid): [endpoint]}`` as learnt so far (a copy)."""
        return {k: [v[0]] for k, v in self._route.items()}

    def destinations(self, msg, source, now: float = 0.0) -> list:
        """The endpoints ``msg`` (which came from ``source``) must go to; learns its source.
        A message whose source identity is not admitted from ``source`` goes nowhere."""
        hdr = msg._header
        if not self.admit(hdr.srcSystem, hdr.srcComponent, source, now):
            return []
        ts = getattr(msg, "target_system", 0)
        if not ts:
            out = [e for e in self.endpoints if e is not source]
        else:
            tc = getattr(msg, "target_component", 0)
            r = self._route.get((ts, tc)) if tc else None
            lst = [r[0]] if r is not None else self._by_sys.get(ts, [])
            out = [e for e in lst if e is not source]
        if out:
            self.routed += 1
        return out
