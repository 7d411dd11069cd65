"""The files the studies keep (:mod:`steadyaim.analysis.sweep`, :mod:`steadyaim.analysis.fleet`
compute the rows): Parquet tables written atomically (a temporary file renamed over the
target, so a crash never leaves half a table), and a sweep's directory
(:class:`SweepStore`: ``sweep.json`` with the spec's fingerprint, ``parts/`` saved as rows
finish, ``results.parquet``), from which a stopped sweep resumes (docs/scaling.md).
"""

from __future__ import annotations

import json
from pathlib import Path

from steadyaim.io.files import replace_file, write_output

__all__ = ["SweepStore", "read_parquet_rows", "write_parquet"]


def write_parquet(path, rows: list[dict], columns, types: dict | None = None) -> Path:
    """``rows`` as a Parquet table of ``columns`` (a missing key is a null), written atomically.

    ``types`` maps a column to its Arrow type name (``"float64"``, ``"int64"``,
    ``"string"``); other columns take the type Arrow infers from the values.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = types or {}
    table = pa.table({c: pa.array([r.get(c) for r in rows],
                                  type=getattr(pa, types[c])() if c in types else None)
                      for c in columns})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    # atomically, and never over a device, FIFO or directory (the output-path rule)
    replace_file(path, buf.getvalue().to_pybytes(), "results file")
    return path


def read_parquet_rows(path) -> list[dict]:
    """The rows of a Parquet table; ``[]`` for a table cut short by a crash (it cannot be
    read: its rows are lost, and a sweep re-runs them)."""
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path).to_pylist()
    except Exception:  # noqa: BLE001 - a part cut short by a crash: its rows are re-run
        return []


class SweepStore:
    """A sweep's output directory (see the module docstring).

    Parameters
    ----------
    out_dir : path
        Created (with ``parts/``) by :meth:`begin`.
    """

    def __init__(self, out_dir):
        self.dir = Path(out_dir)
        self.parts = self.dir / "parts"
        self.results = self.dir / "results.parquet"
        self._n_part = 0

    def begin(self, fingerprint: dict, axes: dict, seeds: int) -> None:
        """Create the directory; ValueError if it holds a sweep of another fingerprint
        (another base scenario, pipeline...); then record this one in ``sweep.json``."""
        self.parts.mkdir(parents=True, exist_ok=True)
        meta = self.dir / "sweep.json"
        if meta.exists():
            old = json.loads(meta.read_text()).get("fingerprint", {})
            for k, v in fingerprint.items():
                if old.get(k) != v:
                    raise ValueError(f"{self.dir} holds a sweep with another {k} "
                                     f"({old.get(k)!r}, this spec: {v!r}); use another --out")
        write_output(meta, json.dumps({"fingerprint": fingerprint, "axes": axes,
                                       "seeds": seeds}, indent=2), "sweep metadata")
        self._n_part = len(list(self.parts.glob("part-*.parquet")))

    def finished_rows(self) -> list[dict]:
        """Every row the directory holds: ``results.parquet``'s, then the parts' in the order
        they were saved (a later row of the same run replaces an earlier one)."""
        sources = sorted(self.parts.glob("part-*.parquet"))
        if self.results.exists():
            sources.insert(0, self.results)
        return [r for src in sources for r in read_parquet_rows(src)]

    def save_part(self, rows: list[dict], columns) -> Path:
        """Save ``rows`` (finished since the last part) as the next
        ``parts/part-NNNNNN.parquet``."""
        p = write_parquet(self.parts / f"part-{self._n_part:06d}.parquet", rows, columns)
        self._n_part += 1
        return p

    def write_results(self, rows: list[dict], columns) -> Path:
        """``results.parquet`` with every row, then the parts (now in it) removed."""
        p = write_parquet(self.results, rows, columns)
        for part in self.parts.glob("part-*.parquet"):
            part.unlink()
        return p
