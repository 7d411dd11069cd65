"""Helpers shared by the CLI commands: parsing degree triples, JSON output.

The input rules themselves are in :mod:`steadyaim.cli._inputs` (argparse side) and
:mod:`steadyaim._validate` (shared with the library).
"""

from __future__ import annotations

import json
import math
import sys
from contextlib import contextmanager
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


class CLIError(ValueError):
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
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _first_non_finite(o, path="$"):
    """JSON path of the first NaN/inf in ``o`` (after numpy conversion), or None."""
    import numpy as np

    if isinstance(o, np.ndarray):
        o = o.tolist()
    elif isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return path
    if isinstance(o, dict):
        for k, v in o.items():
            bad = _first_non_finite(v, f"{path}.{k}")
            if bad:
                return bad
    elif isinstance(o, (list, tuple)):
        for i, v in enumerate(o):
            bad = _first_non_finite(v, f"{path}[{i}]")
            if bad:
                return bad
    return None


def print_json(obj) -> None:
    """Print ``obj`` as one JSON object (numpy scalars and arrays converted).

    The whole text is made before anything is written, so stdout never holds half
    an object; a NaN or inf (JSON has none: commands report a missing value as
    ``null``) is a RuntimeError naming its place, i.e. a bug, never silent output.
    """
    try:
        text = json.dumps(obj, default=_default, indent=2, allow_nan=False)
    except ValueError:
        raise RuntimeError(f"non-finite number in the JSON output at "
                           f"{_first_non_finite(obj)}") from None
    sys.stdout.write(text + "\n")


@contextmanager
def counting_bar(enabled: bool, desc: str, unit: str, *, leave: bool = True):
    """A ``progress(done, total)`` callback (:data:`steadyaim.analysis.Progress`) that draws
    a tqdm bar on stderr, or None when not ``enabled`` (``--json``, stderr not a terminal).

    The bar is made at the first call (when the total is known) and closed on leaving
    the ``with`` block::

        with counting_bar(not args.json and sys.stderr.isatty(), "sweep", "run") as progress:
            run_sweep(spec, out, progress=progress)
    """
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    bar = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit=unit, leave=leave, file=sys.stderr)
        elif bar.total != total:
            bar.total = total
        if done > bar.n:
            bar.update(done - bar.n)

    try:
        yield progress
    finally:
        if bar is not None:
            bar.close()


def with_sensor_options(scenario, args):
    """``scenario`` with ``--sensors PRESET`` and ``--latency MS`` (argparse checked its
    range) applied, when given."""
    if getattr(args, "sensors", None) is not None:  # "" too: an empty value is an error
        from steadyaim.sim.sensors import sensor_preset

        try:
            scenario = scenario.with_sensors(sensor_preset(args.sensors))
        except ValueError as e:
            raise CLIError(f"--sensors: {e}") from None
    if getattr(args, "latency", None) is not None:
        scenario = scenario.with_sensors(
            scenario.error_model.replace(attitude_latency=args.latency * 1e-3))
    return scenario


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
    from steadyaim.io.mountfile import load_mount_file

    if getattr(args, "mount_file", None) is not None:  # "" too: an empty path is an error
        spec = load_mount_file(args.mount_file)
        if (
            sequence is None
            or spec.sequence == sequence
            or {spec.sequence, sequence} <= {"zxy", "ned-zyx"}
        ):
            return tuple(math.degrees(a) for a in spec.angles), spec.sequence
        from steadyaim.geometry.rotations import mount_matrix

        return mount_matrix(spec.angles, sequence=spec.sequence), spec.sequence
    if getattr(args, "mount", None) is not None:
        from steadyaim.cli._inputs import parse_attitude

        floats(args.mount, 3, "--mount")  # the count and finiteness first, as ever
        return parse_attitude(args.mount, "--mount"), sequence
    return (0.0, 0.0, 0.0), sequence


def assumed_mount_matrix(args, sequence: str = "zxy") -> np.ndarray | None:
    """``C_turntable_from_body`` (3, 3) from ``--mount`` / ``--mount-file``; None if neither.

    ``--mount`` angles are degrees in ``sequence``; a mount file carries its own
    sequence. Used by the simulation commands, where None means "the aiming
    assumes the scenario's true mount".
    """
    import numpy as np

    if getattr(args, "mount", None) is None and getattr(args, "mount_file", None) is None:
        return None
    from steadyaim.geometry.rotations import mount_matrix

    mount, mseq = resolve_mount_args(args, sequence)
    if isinstance(mount, np.ndarray):
        return mount
    return mount_matrix(mount, sequence=mseq or sequence, degrees=True)


def mount_report(C_turntable_from_body, sequence: str = "zxy"):
    """JSON value for an assumed mount: ``"true"`` for None, else its angles in degrees."""
    if C_turntable_from_body is None:
        return "true"
    from steadyaim.geometry.rotations import euler_from_matrix

    return [float(a) for a in euler_from_matrix(C_turntable_from_body, sequence=sequence,
                                                degrees=True)]


def pitch_encoder_zero_deg(args) -> float | None:
    """The pitch-encoder zero (degrees) stored in ``--mount-file`` by
    ``calibrate --joint-pitch-offset``, or None. Measured encoder = true pitch + zero."""
    if not getattr(args, "mount_file", None):
        return None
    from steadyaim.io.mountfile import load_mount_file
    from steadyaim.io.mountfile import pitch_encoder_zero_deg as zero_of

    return zero_of(load_mount_file(args.mount_file))


def signing_key(args) -> bytes | None:
    """The MAVLink 2 signing key of ``--signing-key-file`` or ``$STEADYAIM_SIGNING_KEY``
    (None: unsigned); ``--signing-key`` on the command line is refused, with the reason."""
    from ..io.mavlink import load_signing_key
    from ..io.mavlink.signing import KEY_ENV, key_from_env

    if args.signing_key is not None:
        raise CLIError("--signing-key is no longer accepted: a secret on the command line is "
                       "in the process list (ps). Put the key or passphrase in a file "
                       f"(--signing-key-file FILE) or in the {KEY_ENV} environment variable")
    try:
        return load_signing_key(args.signing_key_file) if args.signing_key_file else \
            key_from_env()
    except ValueError as e:
        raise CLIError(str(e)) from None


def run_until_signalled(runner, duration: float | None) -> None:
    """``runner.run(duration)`` with SIGINT/SIGTERM setting ``runner.stop`` (a clean end:
    links closed, files written), the previous handlers restored afterwards."""
    import signal

    def _stop(signum, frame):
        runner.stop = True

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        runner.run(duration)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
