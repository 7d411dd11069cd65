"""The conventions of steadyaim, declared once (in prose, with a worked example:
docs/conventions.md).

* ``geo``: East-North-Up (ENU, the paper's eq. 15); azimuth clockwise from North in
  ``(-π, π]``, pitch positive up in ``[-π/2, π/2]``. ``body`` and ``turntable``: x right,
  y forward, z up (RFU). ``ned`` / ``frd`` (PX4, ArduPilot, MAVLink) only at the edges.
* Matrices are passive, ``v_body = C_body_from_geo @ v_geo``: the paper's
  ``L1 = C_body_from_geo``, ``L2 = C_turntable_from_geo``, ``L3 = C_turntable_from_body``.
* Euler sequences: ``"zxy"`` (default) ``Ly(γ) @ Lx(β) @ Lz(α)``, heading then pitch then
  roll, the same matrix as the aerospace ZYX (alias ``"ned-zyx"``); ``"paper"``: eq. 14 as
  printed, ``Lz(α) @ Lx(β) @ Ly(γ)``, equal to ``"zxy"`` only to first order.
* A quaternion ``q_a_from_b`` means what ``C_a_from_b`` does; its order is always stated,
  ``"wxyz"`` (PX4, ArduPilot, MAVLink) or ``"xyzw"`` (scipy).
* SI and radians inside; degrees only at the CLI, in files and with ``degrees=True``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final, Literal

if TYPE_CHECKING:
    import numpy as np

Sequence = Literal["zxy", "paper", "ned-zyx"]
QuatOrder = Literal["wxyz", "xyzw"]

#: Accepted Euler sequence names and the kernel code each maps to. ``ned-zyx``
#: and ``zxy`` produce the same matrix for the same angles (proved in
#: ``tests/test_rotations.py::test_ned_zyx_is_zxy``), so they share one code.
SEQUENCE_CODES: Final[dict[str, int]] = {"zxy": 0, "ned-zyx": 0, "paper": 1}
SEQUENCES: Final[tuple[str, ...]] = tuple(SEQUENCE_CODES)
#: The sequence of every yaw/pitch/roll triple the package returns (logs, replay).
DEFAULT_SEQUENCE: Final[str] = "zxy"
QUAT_ORDERS: Final[tuple[str, ...]] = ("wxyz", "xyzw")

GEO_FRAME: Final[str] = "ENU"
BODY_AXES: Final[str] = "x right, y forward, z up"
TURNTABLE_AXES: Final[str] = BODY_AXES
#: The ellipsoid of every geodetic conversion (WGS-84): semi-major axis (m), flattening and
#: first eccentricity squared.
WGS84_A: Final[float] = 6378137.0
WGS84_F: Final[float] = 1.0 / 298.257223563
WGS84_E2: Final[float] = WGS84_F * (2.0 - WGS84_F)
#: Imperial units met at the edges (DJI exports in feet and miles per hour): metres per
#: international foot and metres per second per mile per hour (1609.344 m / 3600 s).
FT: Final[float] = 0.3048
MPH: Final[float] = 1609.344 / 3600.0

#: The passive permutations (each its own inverse), read-only (3, 3) arrays made on first
#: use (PEP 562: importing the conventions loads no numpy): ``C_ENU_FROM_NED`` between ENU
#: and NED coordinates, ``v_enu = C_ENU_FROM_NED @ v_ned``; ``C_RFU_FROM_FRD`` the same
#: between body FRD and body RFU, ``v_rfu = C_RFU_FROM_FRD @ v_frd``.
C_ENU_FROM_NED: np.ndarray
C_RFU_FROM_FRD: np.ndarray
_PERMUTATIONS = ("C_ENU_FROM_NED", "C_RFU_FROM_FRD")


def __getattr__(name: str):
    if name not in _PERMUTATIONS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import numpy as np

    C = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    C.setflags(write=False)
    globals()[name] = C  # one array per name, made once
    return C


def sequence_code(sequence: str) -> int:
    """Kernel code of an Euler sequence name; ``ValueError`` naming ``sequence`` otherwise."""
    try:
        return SEQUENCE_CODES[sequence]
    except (KeyError, TypeError):
        raise ValueError(
            f"sequence must be one of {', '.join(repr(s) for s in SEQUENCES)}; got {sequence!r}"
        ) from None


def check_quat_order(order: str) -> str:
    """Return ``order`` if it is ``"wxyz"`` or ``"xyzw"``; ``ValueError`` otherwise."""
    if order not in QUAT_ORDERS:
        raise ValueError(f"order must be 'wxyz' or 'xyzw'; got {order!r}")
    return order
