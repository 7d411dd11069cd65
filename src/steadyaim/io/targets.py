"""``fleet --targets FILE.csv``: the target of each log of a fleet (``file,lat,lon,alt``).

Which target a log takes (exact path, path relative to a PATH argument, base name,
``*``) is :func:`steadyaim.analysis.fleet.target_for`.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from steadyaim._validate import MAX_TEXT_BYTES
from steadyaim.io.files import read_text

__all__ = ["read_targets"]


def read_targets(path) -> dict[str, tuple[float, float, float]]:
    """``--targets FILE.csv``: columns ``file,lat,lon,alt`` (header required; ``file`` is a
    path as listed, a path relative to a PATH argument, or a base name; ``*`` = every other
    log). ValueError naming the file, line and column of a bad value."""
    p = Path(path)
    # a regular, bounded UTF-8 file (never /dev/zero, a FIFO or a directory): errors name it
    text = read_text(path, "--targets", max_bytes=MAX_TEXT_BYTES, kind="CSV text file")
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip().lower() for c in rows[0]] != ["file", "lat", "lon", "alt"]:
        raise ValueError(f"--targets {p}: the first line must be the header file,lat,lon,alt")
    out: dict[str, tuple[float, float, float]] = {}
    for n, r in enumerate(rows[1:], start=2):
        if not r or not "".join(r).strip():
            continue
        if len(r) != 4:
            raise ValueError(f"--targets {p} line {n}: needs 4 columns (file,lat,lon,alt); "
                             f"got {len(r)}")
        vals = []
        for name, v in zip(("lat", "lon", "alt"), r[1:]):
            try:
                x = float(v)
            except ValueError:
                raise ValueError(f"--targets {p} line {n}: {name} must be a number; "
                                 f"got {v!r}") from None
            if not math.isfinite(x):
                raise ValueError(f"--targets {p} line {n}: {name} must be finite; got {v!r}")
            vals.append(x)
        if abs(vals[0]) > 90:
            raise ValueError(f"--targets {p} line {n}: lat must be within ±90; got {r[1]!r}")
        key = r[0].strip()
        if key in out:
            raise ValueError(f"--targets {p} line {n}: {key!r} is listed twice")
        out[key] = (vals[0], vals[1], vals[2])
    if not out:
        raise ValueError(f"--targets {p}: no targets listed")
    return out
