"""``fleet --html``: each flight's interactive report and an index page linking them."""

from __future__ import annotations

import os
from pathlib import Path

from steadyaim.analysis.fleet import FleetTask, load_and_replay
from steadyaim.report.replay_html import fleet_index_html, replay_html, write_plotly_js

__all__ = ["replay_one_with_report", "write_fleet_index", "INDEX_COLUMNS", "PLOTLY_JS"]

#: The one local copy of plotly's script, beside the index; the flights' pages (in a folder
#: beside the index, ``cli/fleet.py``) reference it instead of embedding 4-5 MB each.
PLOTLY_JS = "plotly.min.js"

#: The columns of ``fleet.parquet`` the index page shows.
INDEX_COLUMNS = ("file", "format", "sessions", "duration_s", "attitude_rate_hz",
                 "gps_usable_fraction", "rows", "rows_valid", "recorded_gimbal_error_deg",
                 "warnings", "error")


def replay_one_with_report(task: FleetTask) -> dict:
    """:func:`steadyaim.analysis.fleet.replay_one`, and the flight's report at ``task.html``
    (a failed log, or one whose report cannot be written, gets no page: its row says why).
    The page loads plotly from :data:`PLOTLY_JS` in its folder's parent (the index's folder),
    which :func:`write_fleet_index` writes."""
    row, log, res = load_and_replay(task)
    if log is not None and task.html:
        try:
            page = Path(task.html)
            src = os.path.relpath(page.parent.parent / PLOTLY_JS, page.parent)
            replay_html(log, res, page, plotly_src=Path(src).as_posix())
            row["html"] = task.html
        except Exception as e:  # noqa: BLE001 - a report never aborts the fleet
            row["error"] = f"report: {type(e).__name__}: {e}"
    return row


def write_fleet_index(rows: list[dict], path) -> Path:
    """The index page at ``path``: one row per log, linking its report (relative link), and
    beside it :data:`PLOTLY_JS`, the one copy of plotly's script the reports load."""
    out = Path(path)
    write_plotly_js(out.parent / PLOTLY_JS)
    shown = []
    for r in rows:
        d = {k: "" if r.get(k) is None else r[k] for k in INDEX_COLUMNS}
        if r.get("html"):
            d["html"] = os.path.relpath(r["html"], out.parent)
        shown.append(d)
    return fleet_index_html(shown, out, title=f"steadyaim fleet: {len(rows)} logs")
