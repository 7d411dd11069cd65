"""MOUNT.toml: the installation error (``C_turntable_from_body``) as a file.

Format (degrees, as every config file here)::

    [mount]
    sequence = "zxy"        # Euler sequence of the three angles
    yaw_deg = 0.52
    pitch_deg = -1.10
    roll_deg = 0.31
    # optional, written by `steadyaim calibrate`:
    yaw_std_deg = 0.01
    pitch_std_deg = 0.01
    roll_std_deg = 0.02
    [mount.meta]            # free-form provenance
    source = "calibrate --kind paired flight.csv"

Written by ``steadyaim calibrate --out``; read by ``--mount-file`` of ``aim``,
``simulate``, ``replay`` and ``stabilize``.
"""

from __future__ import annotations

import math
from pathlib import Path

import tomli_w

from steadyaim._validate import (
    MAX_CONFIG_BYTES,
    InputError,
    check_keys,
    reduce_degrees,
)
from steadyaim.conventions import SEQUENCES, sequence_code
from steadyaim.geometry.mount_spec import MountSpec
from steadyaim.io.files import read_toml, write_output

__all__ = ["MountSpec", "load_mount_file", "write_mount_file", "pitch_encoder_zero_deg"]


#: Keys of the ``[mount]`` table; anything else is refused (a misspelt key would be ignored).
_ANGLE_KEYS = ("yaw_deg", "pitch_deg", "roll_deg")
_STD_KEYS = ("yaw_std_deg", "pitch_std_deg", "roll_std_deg")
_MOUNT_KEYS = ("sequence", *_ANGLE_KEYS, *_STD_KEYS, "meta")


def load_mount_file(path) -> MountSpec:
    """Read a MOUNT.toml; ``ValueError`` naming the file and the missing or bad field.

    The file must be a regular UTF-8 file of at most 1 MiB; unknown keys (top level
    or in ``[mount]``), a pitch beyond ±90°, a partial or negative 1σ are refused.

    Examples
    --------
    The file holds degrees; the :class:`MountSpec` radians, so a round trip is exact
    to the last bit or two:

    >>> import tempfile
    >>> from pathlib import Path
    >>> import steadyaim as sa
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = Path(d) / "MOUNT.toml"
    ...     sa.write_mount_file(p, sa.MountSpec(0.01, -0.02, 0.005))
    ...     m = sa.load_mount_file(p)
    >>> print(f"{m.yaw:.12f} {m.pitch:.12f} {m.roll:.12f} {m.sequence}")
    0.010000000000 -0.020000000000 0.005000000000 zxy
    """
    p = Path(path)
    data = read_toml(path, "mount file", max_bytes=MAX_CONFIG_BYTES)
    check_keys(data, ("mount",), f"mount file {p}")
    m = data.get("mount")
    if not isinstance(m, dict):
        raise InputError(f"mount file {p}: missing [mount] table")
    check_keys(m, _MOUNT_KEYS, f"mount file {p}: [mount]")
    seq = m.get("sequence", "zxy")
    if seq not in SEQUENCES:
        raise InputError(
            f"mount file {p}: mount.sequence must be one of {SEQUENCES}; got {seq!r}")
    sequence_code(seq)
    vals = []
    for k in _ANGLE_KEYS:
        v = m.get(k)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise InputError(f"mount file {p}: mount.{k} must be a finite number; got {v!r}")
        if k == "pitch_deg" and abs(v) > 90:
            raise InputError(f"mount file {p}: mount.pitch_deg must be within ±90°; got {v!r}")
        vals.append(math.radians(reduce_degrees(v) if k != "pitch_deg" else v))
    std = None
    given = [k for k in _STD_KEYS if k in m]
    if given and len(given) != 3:
        missing = [k for k in _STD_KEYS if k not in m]
        raise InputError(f"mount file {p}: mount.{', mount.'.join(missing)} missing (give all "
                         "three 1-sigma values or none)")
    if given:
        sd = []
        for k in _STD_KEYS:
            v = m[k]
            if (not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)
                    or v < 0):
                raise InputError(
                    f"mount file {p}: mount.{k} must be a finite number >= 0; got {v!r}"
                )
            sd.append(math.radians(v))
        std = (sd[0], sd[1], sd[2])
    meta = m.get("meta", {})
    if not isinstance(meta, dict):
        raise InputError(f"mount file {p}: mount.meta must be a table; got {meta!r}")
    return MountSpec(vals[0], vals[1], vals[2], sequence=seq, std=std, meta=dict(meta))


def write_mount_file(path, spec: MountSpec) -> None:
    """Write ``spec`` (radians) as a MOUNT.toml in degrees.

    Examples
    --------
    0.01 rad is 0.5729577951308232°:

    >>> import tempfile
    >>> from pathlib import Path
    >>> import steadyaim as sa
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = Path(d) / "MOUNT.toml"
    ...     sa.write_mount_file(p, sa.MountSpec(0.01, 0.0, 0.0))
    ...     print(p.read_text().splitlines()[2])
    yaw_deg = 0.5729577951308232
    """
    m: dict = {
        "sequence": spec.sequence,
        "yaw_deg": math.degrees(spec.yaw),
        "pitch_deg": math.degrees(spec.pitch),
        "roll_deg": math.degrees(spec.roll),
    }
    if spec.std is not None:
        for k, s in zip(("yaw", "pitch", "roll"), spec.std):
            m[f"{k}_std_deg"] = math.degrees(s)
    if spec.meta:
        m["meta"] = spec.meta
    write_output(path, tomli_w.dumps({"mount": m}), "mount file")


def pitch_encoder_zero_deg(spec: MountSpec) -> float | None:
    """The pitch-encoder zero, degrees, that ``steadyaim calibrate --joint-pitch-offset``
    stores in the file's ``[mount.meta]`` (``joint_pitch_offset_deg``); None if there is
    none or it is zero. Measured encoder = true pitch + zero.

    Examples
    --------
    >>> from steadyaim.geometry.mount_spec import MountSpec
    >>> pitch_encoder_zero_deg(MountSpec(0.0, 0.0, 0.0, meta={"joint_pitch_offset_deg": 0.29}))
    0.29
    >>> pitch_encoder_zero_deg(MountSpec(0.0, 0.0, 0.0)) is None
    True
    """
    off = spec.meta.get("joint_pitch_offset_deg")
    return float(off) if isinstance(off, (int, float)) and off else None
