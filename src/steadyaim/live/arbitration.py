"""Who may move the gimbal: primary and secondary control (MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE).

Pure functions on an immutable :class:`Controllers`. The rules (docs/live.md):

* each of the four ids (primary system, primary component, secondary system, secondary
  component) is read on its own: ``0..255`` that id, ``-1`` leave it unchanged, ``-2`` the
  sender's id, ``-3`` nobody if the sender holds that control (its system *and* component
  id; PX4 compares each id alone); anything else leaves that id unchanged (as PX4 does);
* a controller whose system id is 0 is nobody;
* the pointing commands and messages of the protocol are taken from the primary or the
  secondary controller only: while nobody is in control they are DENIED (as PX4 does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Controllers", "NOBODY", "configure", "may_command"]

NOBODY = (0, 0)


@dataclass(frozen=True)
class Controllers:
    """Primary and secondary control, ``(sysid, compid)`` each, ``(0, 0)`` for nobody."""

    primary: tuple = NOBODY
    secondary: tuple = NOBODY


def _id(v) -> int | None:
    """A parameter as an integer id or sentinel; None when it is neither."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(f) or f != round(f) or not -3 <= f <= 255:
        return None
    return int(f)


def _one(cur: tuple, sender: tuple, sys_v, comp_v) -> tuple:
    out = list(cur)
    for k, v in enumerate((_id(sys_v), _id(comp_v))):
        if v is None or v == -1:
            continue
        if v == -2:
            out[k] = sender[k]
        elif v == -3:
            if tuple(cur) == tuple(sender):
                out[k] = 0
        else:
            out[k] = v
    return NOBODY if out[0] == 0 else (out[0], out[1])


def configure(ctrl: Controllers, sender: tuple, p1, p2, p3, p4) -> Controllers:
    """The control after DO_GIMBAL_MANAGER_CONFIGURE(p1..p4) from ``sender``."""
    return Controllers(_one(ctrl.primary, sender, p1, p2), _one(ctrl.secondary, sender, p3, p4))


def may_command(ctrl: Controllers, sender: tuple) -> bool:
    """``sender`` holds primary or secondary control."""
    s = tuple(sender)
    return s != NOBODY and (s == ctrl.primary or s == ctrl.secondary)
