"""``fleet --html``: each flight's interactive report and an index page linking them."""

from __future__ import annotations

import os
from pathlib import Path

from steadyaim.analysis.fleet import FleetTask, load_and_replay
from steadyaim.report.replay_html import fleet_index_html, replay_html

__all__ = ["replay_one_with_report", "write_fleet_index", "INDEX_COLUMNS"]

#: The columns of ``fleet.parquet`` the index page shows.
INDEX_COLUMNS = ("file", "format", "sessions", "duration_s", "attitude_rate_hz",
                 "gps_usable_fraction", "rows", "rows_valid", "recorded_gimbal_error_deg",
                 "warnings", "error")


def replay_one_with_report(task: FleetTask) -> dict:
    """:func:`steadyaim.analysis.fleet.replay_one`, and the flight's report at ``task.html``
    (a failed log, or one whose report cannot be written, gets no page: its row says why)."""
    row, log, res = load_and_replay(task)
    if log is not None and task.html:
        try:
            replay_html(log, res, task.html)
            row["html"] = task.html
        except Exception as e:  # noqa: BLE001 - a report never aborts the fleet
            row["error"] = f"report: {type(e).__name__}: {e}"
    return row


def write_fleet_index(rows: list[dict], path) -> Path:
    """The index page at ``path``: one row per log, linking its report (relative link)."""
    out = Path(path)
    shown = []
    for r in rows:
        d = {k: "" if r.get(k) is None else r[k] for k in INDEX_COLUMNS}
        if r.get("html"):
            d["html"] = os.path.relpath(r["html"], out.parent)
        shown.append(d)
    return fleet_index_html(shown, out, title=f"steadyaim fleet: {len(rows)} logs")
