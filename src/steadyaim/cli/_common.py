"""Helpers shared by the CLI commands: parsing degree triples, JSON output."""

from __future__ import annotations

import json
import math
import sys

import numpy as np


class CLIError(Exception):
    """A user error at the command line: printed as one line, exit code 2."""


def floats(text: str, n: int, name: str) -> tuple[float, ...]:
    """Parse ``"a,b,c"`` into ``n`` finite floats; :class:`CLIError` naming ``name`` otherwise."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != n:
        raise CLIError(f"{name} needs {n} comma-separated numbers; got {text!r}")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise CLIError(f"{name} needs {n} comma-separated numbers; got {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise CLIError(f"{name} must be finite; got {text!r}")
    return vals


def _default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def print_json(obj) -> None:
    """Print ``obj`` as one JSON object (numpy scalars and arrays converted)."""
    json.dump(obj, sys.stdout, default=_default, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def add_mount_args(parser, *, mount_angles: bool = True) -> None:
    """``--mount Y,P,R`` and/or ``--mount-file MOUNT.toml`` (mutually exclusive)."""
    g = parser.add_mutually_exclusive_group()
    if mount_angles:
        g.add_argument("--mount", metavar="Y,P,R", help="turntable relative to body, degrees")
    g.add_argument(
        "--mount-file", metavar="MOUNT.toml", help="mount written by `steadyaim calibrate`"
    )


def resolve_mount_args(args, sequence: str | None = None):
    """``(mount_angles_deg, sequence)`` from ``--mount`` / ``--mount-file``.

    A mount file carries its own sequence; if it differs from ``sequence`` the
    mount is converted through its matrix so attitude and mount may differ.
    Returns a 3x3 matrix in that case.
    """
    from ..mountfile import load_mount_file

    if getattr(args, "mount_file", None):
        spec = load_mount_file(args.mount_file)
        if (
            sequence is None
            or spec.sequence == sequence
            or {spec.sequence, sequence} <= {"zxy", "ned-zyx"}
        ):
            return tuple(math.degrees(a) for a in spec.angles), spec.sequence
        from ..rotations import mount_matrix

        return mount_matrix(spec.angles, sequence=spec.sequence), spec.sequence
    if getattr(args, "mount", None):
        return floats(args.mount, 3, "--mount"), sequence
    return (0.0, 0.0, 0.0), sequence
