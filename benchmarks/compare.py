"""Two benchmark result files side by side: ``python benchmarks/compare.py BEFORE.json AFTER.json``.

Both are files written by ``benchmarks/run.py`` (``benchmarks/results/*.json``). Rows are
matched by section and name; for every timed row (``median_s``) it prints the two medians
and after / before (above 1: slower), then the median of those ratios per section. Rows
only one file has are listed as such (a renamed or new measurement is not a slowdown).
The machines are shared and noisy: read the per-section medians, and the load averages
printed at the top, before reading a single row.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path


def _load(path: str) -> dict:
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"compare: cannot read {path}: {e}") from None
    if not isinstance(record, dict) or not isinstance(record.get("results"), dict):
        raise SystemExit(f"compare: {path} is not a benchmarks/run.py result file")
    return record


def _timed(rows: list) -> dict[str, float]:
    out: dict[str, float] = {}
    for r in rows:
        m = r.get("median_s") if isinstance(r, dict) else None
        if isinstance(m, (int, float)) and m > 0:
            out[str(r["name"])] = float(m)
    return out


def compare(before: dict, after: dict) -> dict[str, list[tuple[str, float | None, float | None]]]:
    """Per section: (row name, before median s or None, after median s or None)."""
    table: dict[str, list[tuple[str, float | None, float | None]]] = {}
    sections = [*before["results"], *(s for s in after["results"] if s not in before["results"])]
    for section in sections:
        b = _timed(before["results"].get(section, []))
        a = _timed(after["results"].get(section, []))
        names = [*b, *(n for n in a if n not in b)]
        table[section] = [(n, b.get(n), a.get(n)) for n in names]
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    args = ap.parse_args(argv)
    before, after = _load(args.before), _load(args.after)
    for label, rec in (("before", before), ("after", after)):
        m = rec.get("machine", {})
        print(f"{label}: commit {str(m.get('commit'))[:10]}, {m.get('date')}, load average "
              f"{m.get('load_average_before')} -> {rec.get('load_average_after')}")
    for section, rows in compare(before, after).items():
        print(f"\n== {section} ==")
        ratios = []
        for name, b, a in rows:
            if b is None or a is None:
                print(f"  {name[:70]:<70s}  only {'after' if b is None else 'before'}")
                continue
            ratios.append(a / b)
            print(f"  {name[:70]:<70s} {b:10.3g} s {a:10.3g} s  {a / b:6.2f}x")
        if ratios:
            med = statistics.median(ratios)
            print(f"  median after/before over {len(ratios)} rows: {med:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
