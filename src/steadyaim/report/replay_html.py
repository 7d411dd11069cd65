"""A replayed flight as one self-contained, interactive HTML page (``replay --html``).

Offline (plotly's bundle embedded), with the flight's facts, its track in local ENU and the
time series on one linked axis; hovering a series moves the vehicle and its line of sight on
the track. What the page holds: docs/replay.md (``--html``).
"""

from __future__ import annotations

import functools
import html
import json
import math
import re
from pathlib import Path

import numpy as np

from steadyaim.io.files import write_output
from steadyaim.report._decimate import DISPLAY_POINTS, minmax_indices

__all__ = ["replay_html", "fleet_index_html", "write_plotly_js", "plotly_js"]

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;
max-width:1260px;padding:8px 12px;color:#1a1a1a;background:#fff}
h1{font-size:1.3rem;margin:.4rem 0} h2{font-size:1.05rem;margin:.8rem 0 .3rem}
table.meta{border-collapse:collapse;font-size:.85rem;margin-bottom:.4rem}
table.meta th,table.meta td{border:1px solid #bbb;padding:2px 8px;text-align:left;
vertical-align:top}
table.meta th{background:#f0f0f0;font-weight:600}
.grid{display:grid;grid-template-columns:minmax(300px,4fr) 7fr;gap:8px}
@media (max-width:1000px){.grid{grid-template-columns:1fr}}
.note{font-size:.8rem;color:#333} ul.warn{font-size:.8rem;margin:.2rem 0;padding-left:1.2rem}
#readout{font-size:.85rem;font-family:ui-monospace,monospace;min-height:1.2em}
"""


def _finite_or_none(a: np.ndarray) -> list:
    """JSON-safe list: NaN/inf become null (plotly draws a gap)."""
    a = np.asarray(a, dtype=float)
    out = a.astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def _stride(n: int, max_points: int) -> int:
    return max(1, math.ceil(n / max_points))


def _local_enu(lat, lon, alt, lat0, lon0, alt0):
    import pymap3d

    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, lat0, lon0, alt0)
    return np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)


def _header_rows(log, result) -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = [("file", Path(log.path).name), ("format", log.format)]
    meta = getattr(log, "meta", {}) or {}
    for key, label in (
        ("vehicle", "vehicle"),
        ("droneType", "vehicle"),
        ("firmware", "firmware"),
        ("sys_name", "system"),
        ("ver_sw", "firmware"),
        ("ver_hw", "hardware"),
    ):
        if key in meta and meta[key] not in (None, ""):
            rows.append((label, str(meta[key])))
    if len(log.time):
        rows.append(("duration", f"{float(log.time[-1] - log.time[0]):.1f} s"))
    rows.append(("attitude source", log.attitude_source))
    rates = []
    for name, st in (getattr(log, "streams", {}) or {}).items():
        r = getattr(st, "rate_hz", float("nan"))
        rates.append(f"{name} {r:.1f} Hz" if math.isfinite(r) else f"{name} (<2 samples)")
    if rates:
        rows.append(("stream rates", ", ".join(rates)))
    sessions = getattr(log, "sessions", None) or []
    if sessions:
        parts = [f"#{ses.get('index', i)}: {ses.get('start_s', float('nan')):.1f}–"
                 f"{ses.get('end_s', float('nan')):.1f} s, "
                 f"{ses.get('attitude_samples', '?')} attitude samples"
                 + (f", placed by {ses['placed_by']}" if ses.get("placed_by") else "")
                 for i, ses in enumerate(sessions)]
        rows.append((f"boot sessions ({len(sessions)})", "; ".join(parts)))
    alt_src = getattr(result, "alt_source", None)
    if alt_src is None:
        alt_src = getattr(log, "alt_source", None)
    if alt_src is not None and len(alt_src):
        vals, counts = np.unique(np.asarray(alt_src).astype(str), return_counts=True)
        rows.append(("altitude source", ", ".join(f"{v} ({c} rows)" for v, c in
                                                   zip(vals, counts))))
    src = getattr(result, "recorded_gimbal_source", "")
    if src:
        rows.append(("recorded gimbal", src))
    rows.append(("rows valid", f"{int(result.valid.sum())} of {len(result)}"))
    rows.append(("filter", result.filter))
    return rows


def _merged_spans(t, mask, min_gap: float) -> list[tuple[float, float]]:
    """``(t0, t1)`` of each run of ``mask``; runs closer than ``min_gap`` s are merged (a
    flickering fix of a long flight would otherwise be thousands of shapes, each drawn on
    every pan, all narrower than a pixel)."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    a, b = edges[::2], edges[1::2] - 1
    if a.size == 0:
        return []
    keep = np.r_[True, t[a[1:]] - t[b[:-1]] >= min_gap]  # a run that starts a merged span
    starts = a[keep]
    ends = b[np.r_[np.flatnonzero(keep)[1:] - 1, a.size - 1]]
    return [(float(t[i]), float(t[j])) for i, j in zip(starts, ends)]


def _figures(log, result, max_points: int):
    """The series figure, the track figure, the hover data, the samples of each series
    trace (``(name, samples, points drawn, bucket size)``) and the track's stride."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    t = np.asarray(result.time, float)
    k = _stride(t.size, max_points)  # the track and the hover data: every k-th row
    sl = slice(None, None, k)
    rec_err = getattr(result, "recorded_gimbal_error", None)
    if rec_err is None:
        rec_err = getattr(result, "gimbal_error", None)
    has_gimbal = rec_err is not None
    gps = getattr(log, "gps", None)
    titles = ["attitude [deg]", "turntable azimuth [deg]", "turntable pitch [deg]"]
    if has_gimbal:
        titles.append("recorded gimbal: angle off the target [deg]")
    titles.append("GPS: satellites and fix type; shaded: no usable position")
    nrows = len(titles)
    fig = make_subplots(
        rows=nrows, cols=1, shared_xaxes=True, vertical_spacing=0.035, subplot_titles=titles
    )
    counts: list[tuple[str, int, int, int]] = []

    def series(row, x, y, name, line, **kw):
        """One time-series trace, min/max-decimated (:func:`minmax_indices`)."""
        y = np.asarray(y, float)
        idx, size = minmax_indices(y, max_points)
        counts.append((name, int(y.size), int(idx.size), size))
        fig.add_trace(go.Scatter(x=np.asarray(x, float)[idx], y=y[idx].astype(np.float32),
                                 name=name, mode="lines", line=line, **kw), row=row, col=1)

    def angle(row, y, name, dash="solid", width=1.2, **kw):  # y in rad, drawn in degrees
        series(row, t, np.degrees(y), name, {"dash": dash, "width": width}, **kw)

    for name, a, dash in (("yaw", result.body_yaw, "solid"), ("pitch", result.body_pitch, "dash"),
                          ("roll", result.body_roll, "dot")):
        angle(1, a, f"body {name}", dash, legendgroup="att")
    for row, (raw, filt, label) in enumerate(
        ((result.azimuth, result.azimuth_filtered, "azimuth"),
         (result.pitch, result.pitch_filtered, "pitch")),
        start=2,
    ):  # raw solid, filtered dashed
        angle(row, raw, f"{label} command, raw")
        if result.filter != "none":
            angle(row, filt, f"{label} command, {result.filter} filter", "dash", 1.6)
    row = 4
    if rec_err is not None:  # has_gimbal
        angle(row, rec_err, "recorded gimbal vs target")
        row += 1
    if gps is not None and len(gps.time):
        for y, name, line in ((gps.n_sats, "GPS satellites", {"width": 1.2}),
                              (gps.fix_type, "GPS fix type (3 = 3-D)",
                               {"dash": "dash", "width": 1.2})):
            series(row, gps.time, y, name, line)
    # shade position gaps on the last row, merged below the resolution of a decimated trace
    invalid = ~np.asarray(result.valid, bool)
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    min_gap = span / (max_points // 2) if t.size > max_points else 0.0
    for x0, x1 in _merged_spans(t, invalid, min_gap):
        fig.add_vrect(x0=x0, x1=x1, fillcolor="#888", opacity=0.25,
                      line_width=0, row=row, col=1)
    sessions = getattr(log, "sessions", None) or []
    for ses in sessions[1:]:  # a reboot: a dotted line through every panel, labelled
        x = ses.get("start_s")
        if x is not None and math.isfinite(x):
            fig.add_vline(x=float(x), line_dash="dot", line_width=1.5, line_color="#444",
                          annotation_text=f"boot #{ses.get('index', '')}",
                          annotation_position="top left")
    fig.update_xaxes(showspikes=True, spikemode="across", spikesnap="cursor", spikethickness=1)
    fig.update_xaxes(title_text="time [s] (log clock)", row=nrows, col=1)
    fig.update_layout(
        height=170 * nrows + 80, margin={"l": 60, "r": 10, "t": 40, "b": 40},
        hovermode="x unified", legend={"orientation": "h", "y": -0.06},
        template="plotly_white",
    )

    # track in local ENU
    v = np.asarray(result.valid, bool) & np.isfinite(result.lat_deg)
    track: dict[str, list] = {"e": [], "n": [], "u": [], "te": [], "tn": [], "tu": []}
    fig_t = go.Figure()
    if v.any():
        i0 = int(np.flatnonzero(v)[0])
        lat0, lon0, alt0 = result.lat_deg[i0], result.lon_deg[i0], result.alt_m[i0]
        e, n, u = _local_enu(result.lat_deg, result.lon_deg, result.alt_m, lat0, lon0, alt0)
        te, tn, tu = _local_enu(result.target_lat_deg, result.target_lon_deg,
                                result.target_alt_m, lat0, lon0, alt0)
        track = {key: _finite_or_none(np.round(a[sl], 3))
                 for key, a in zip(track, (e, n, u, te, tn, tu))}
        fig_t.add_trace(go.Scatter(x=e[sl].astype(np.float32), y=n[sl].astype(np.float32),
                                   mode="lines", name="track",
                                   line={"width": 1.5, "color": "#1f77b4"}))
        thin = max(1, int(v.sum()) // 200)  # a fixed target is one point; look points move
        fig_t.add_trace(go.Scatter(x=_finite_or_none(te[v][::thin]),
                                     y=_finite_or_none(tn[v][::thin]),
                                     mode="markers", name="target",
                                     marker={"symbol": "x", "size": 11, "color": "#d62728"}))
        j = i0 // k
        fig_t.add_trace(go.Scatter(x=[track["e"][j], track["te"][j]],
                                   y=[track["n"][j], track["tn"][j]], mode="lines",
                                   name="line of sight (hovered time)",
                                   line={"dash": "dash", "width": 2, "color": "#2ca02c"}))
        fig_t.add_trace(go.Scatter(x=[track["e"][j]], y=[track["n"][j]], mode="markers",
                                   name="vehicle (hovered time)",
                                   marker={"symbol": "triangle-up", "size": 13,
                                           "color": "#111"}))
    fig_t.update_layout(
        title={"text": "track, local East-North-Up [m]", "font": {"size": 13}},
        xaxis_title="east [m]", yaxis_title="north [m]", height=520,
        margin={"l": 60, "r": 10, "t": 40, "b": 40}, template="plotly_white",
        legend={"orientation": "h", "y": -0.15},
    )
    fig_t.update_yaxes(scaleanchor="x", scaleratio=1)
    return fig, fig_t, t[sl], track, counts, k


def _samples_html(counts, k: int, n_rows: int) -> tuple[str, str]:
    """The note on decimation (empty when no trace is) and the table of each trace's
    samples."""
    cut = [c for c in counts if c[3] > 1]
    if cut:
        shown = max(c[2] for c in cut)
        total = max(c[1] for c in cut)
        sizes = sorted({c[3] for c in cut}, reverse=True)
        note = (f"Long flight: showing at most {shown:,} of {total:,} samples per trace, "
                f"min/max per bucket of {' or '.join(f'{s:,}' for s in sizes)} samples (every "
                "bucket's lowest and highest sample is drawn, so no peak is lost; a gap "
                "stays a gap); the track and the hover show every "
                f"{k:,}th of {n_rows:,} rows. The CSV of <code>--out</code> has them all. ")
        head = "<tr><th>trace</th><th>samples</th><th>drawn</th></tr>"
        body = "".join(f"<tr><td>{html.escape(nm)}</td><td>{n:,}</td><td>{m:,}</td></tr>"
                       for nm, n, m, _ in counts)
    else:
        note = ""
        head = "<tr><th>trace</th><th>samples</th></tr>"
        body = "".join(f"<tr><td>{html.escape(nm)}</td><td>{n:,}</td></tr>"
                       for nm, n, _, _ in counts)
    table = (f'<details id="samples"><summary class="note">samples per trace</summary>'
             f'<table class="meta" aria-label="samples per trace">{head}{body}</table>'
             "</details>")
    return note, table


def replay_html(log, result, path, *, title: str | None = None,
                max_points: int = DISPLAY_POINTS, plotly_src: str | None = None) -> Path:
    """Write the interactive report of one replayed flight.

    Parameters
    ----------
    log : steadyaim.io.logs.FlightLog
        The loaded log (header facts, GPS record, streams).
    result : steadyaim.analysis.replay.ReplayResult
        Its replay (angles, positions, target).
    path : path-like
        The ``.html`` file to write (its folder is created).
    title : str, optional
        Page title; default the log's file name.
    max_points : int
        Longer time series are decimated for the page to about this many points each, the
        min/max of each bucket (:func:`steadyaim.report._decimate.minmax_indices`); the
        track and the hover data keep every k-th row, about as many.
    plotly_src : str, optional
        A relative URL of a shared local copy of plotly's script (``fleet --html``, see
        :func:`write_plotly_js`); default: plotly's bundle is embedded, the page stands alone.

    Returns
    -------
    Path
        ``path``.
    """
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2; got {max_points}")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, fig_t, ts, track, counts, k = _figures(log, result, max_points)
    name = title or Path(log.path).name
    rows = "".join(
        f'<tr><th scope="row">{html.escape(a)}</th><td>{html.escape(b)}</td></tr>'
        for a, b in _header_rows(log, result)
    )
    warns = list(getattr(log, "warnings", [])) + list(getattr(result, "warnings", []))
    warn_html = (
        "<h2>Warnings</h2><ul class='warn'>"
        + "".join(f"<li>{html.escape(str(w))}</li>" for w in warns)
        + "</ul>"
        if warns
        else "<p class='note'>No warnings from the loader or the replay.</p>"
    )
    figs = {div: _json_for_script(f.to_json()) for f, div in ((fig, "series"), (fig_t, "track"))}
    data = json.dumps({"t": [float(x) for x in ts], **track})
    script = r"""
window.steadyaimPlotly.then(function(Plotly){
  var config = {displaylogo: false, responsive: true};
  return Promise.all([__FIGS__].map(function(f){
    return Plotly.newPlot(f[0], f[1].data, f[1].layout, config);
  }));
}).then(function(){
  var D = __DATA__;
  var series = document.getElementById('series');
  var trackDiv = document.getElementById('track');
  var readout = document.getElementById('readout');
  function nearest(t){
    var lo = 0, hi = D.t.length - 1;
    while (hi - lo > 1){ var m = (lo + hi) >> 1; if (D.t[m] < t) lo = m; else hi = m; }
    return (Math.abs(D.t[hi] - t) < Math.abs(D.t[lo] - t)) ? hi : lo;
  }
  function show(i){
    if (!trackDiv.data || trackDiv.data.length < 4 || D.e.length === 0) return;
    var e = D.e[i], n = D.n[i];
    if (e === null || n === null) { readout.textContent = 't = ' + D.t[i].toFixed(2) +
      ' s: no usable position'; return; }
    Plotly.restyle(trackDiv, {x: [[e, D.te[i]]], y: [[n, D.tn[i]]]}, [2]);
    Plotly.restyle(trackDiv, {x: [[e]], y: [[n]]}, [3]);
    readout.textContent = 't = ' + D.t[i].toFixed(2) + ' s: vehicle E ' + e.toFixed(1) +
      ' m, N ' + n.toFixed(1) + ' m, up ' + (D.u[i] === null ? '?' : D.u[i].toFixed(1)) + ' m';
    trackDiv.setAttribute('data-hover-index', String(i));
    trackDiv.setAttribute('data-hover-time', String(D.t[i]));
  }
  series.on('plotly_hover', function(ev){
    if (!ev.points || !ev.points.length) return;
    show(nearest(Number(ev.points[0].x)));
  });
  window.steadyaimShowTime = function(t){ show(nearest(t)); };
  window.steadyaimDrawnMs = performance.now();  // both plots drawn (bench_reports reads it)
}).catch(function(err){
  document.getElementById('readout').textContent = 'The plots could not be drawn: ' + err;
  console.error(err);
});
""".replace("__DATA__", data).replace(
        "__FIGS__", ", ".join(f"['{div}', {js}]" for div, js in figs.items()))
    decimated, samples = _samples_html(counts, k, len(result.time))
    if plotly_src is None:
        plotly_tag = (f'<script type="application/gzip;base64" id="plotly-gz">{_plotly_gz()}'
                      f'</script>\n<script type="text/javascript">{_UNPACK_JS}</script>')
    else:
        plotly_tag = (f'<script type="text/javascript" src="{html.escape(plotly_src)}"></script>'
                      '\n<script type="text/javascript">'
                      'window.steadyaimPlotly = Promise.resolve(window.Plotly);</script>')
    doc = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(name)} — steadyaim replay</title>
<style>{_CSS}</style>
{plotly_tag}
</head><body>
<header><h1>{html.escape(name)}: steadyaim replay</h1></header>
<main>
<section aria-labelledby="h-meta"><h2 id="h-meta">Flight</h2>
<table class="meta" aria-label="flight facts">{rows}</table>{warn_html}</section>
<p class="note">Hover a time series: the track shows the vehicle and its line of sight to
the target at that time. {decimated}Raw commands are solid lines, filtered ones
dashed; the shaded spans on the last panel have no usable position.</p>
{samples}
<p id="readout" role="status" aria-live="polite"></p>
<div class="grid">
<section aria-label="track in local east-north-up metres" id="track-section">
<div id="track" class="plotly-graph-div"></div></section>
<section aria-label="time series on one time axis" id="series-section">
<div id="series" class="plotly-graph-div"></div></section>
</div>
</main>
<script type="text/javascript">{script}</script>
</body></html>
"""
    write_output(out, doc, "HTML page")
    return out


#: Unpacks the embedded bundle (:func:`_plotly_gz`) with the browser's own gzip
#: (``DecompressionStream``: Chromium 80, Firefox 113, Safari 16.4) and runs it; the plots
#: are drawn when ``window.steadyaimPlotly`` resolves.
_UNPACK_JS = r"""
window.steadyaimPlotly = (function(){
  if (typeof DecompressionStream === 'undefined')
    return Promise.reject(new Error('this browser cannot unpack the embedded plotly ' +
      '(it needs DecompressionStream: Chromium 80, Firefox 113, Safari 16.4 or newer)'));
  var b = atob(document.getElementById('plotly-gz').textContent.trim());
  var u = new Uint8Array(b.length);
  for (var i = 0; i < b.length; i++) u[i] = b.charCodeAt(i);
  var s = new Blob([u]).stream().pipeThrough(new DecompressionStream('gzip'));
  return new Response(s).text().then(function(code){
    var el = document.createElement('script');
    el.textContent = code;
    document.head.appendChild(el);
    return window.Plotly;
  });
})();
"""


#: plotly.js's "basic" partial bundle (scatter, bar and pie traces; the pages draw only
#: scatter lines and markers), minified: 1.2 MB against the full bundle's 4.8 MB, so a
#: browser parses and compiles a quarter of it. From npm's ``plotly.js-basic-dist-min``,
#: MIT (``plotly-basic.LICENSE`` beside it); used only while its version is the one the
#: installed ``plotly`` package bundles (the figures' JSON is written for that one).
PLOTLY_BASIC = "data/plotly-basic.min.js"


def _bundle_version(js: str) -> str | None:
    """``x.y.z`` of a plotly.js bundle's header (``plotly.js (basic - minified) v4.1.1``)."""
    m = re.search(r"plotly\.js[^\n]*? v(\d+\.\d+\.\d+)", js[:300])
    return m.group(1) if m else None


@functools.lru_cache(maxsize=1)
def plotly_js() -> str:
    """The plotly.js script the pages run: :data:`PLOTLY_BASIC` when it is the version the
    installed ``plotly`` package bundles, else that package's full bundle."""
    from importlib import resources

    from plotly.offline import get_plotlyjs

    full = get_plotlyjs()
    basic = resources.files("steadyaim").joinpath(PLOTLY_BASIC)
    if basic.is_file():
        js = basic.read_text(encoding="utf-8")
        if _bundle_version(js) is not None and _bundle_version(js) == _bundle_version(full):
            return js
    return full


@functools.lru_cache(maxsize=1)
def _plotly_gz() -> str:
    """:func:`plotly_js`, gzip-compressed, base64: the standalone page embeds this (~0.53 MB
    for the basic bundle; the full one would be ~2.0 MB)."""
    import base64
    import gzip

    return base64.b64encode(gzip.compress(plotly_js().encode(), 9, mtime=0)).decode()


def _json_for_script(text: str) -> str:
    """JSON safe inside a ``<script>`` element (no ``</`` to end it early)."""
    return text.replace("</", "<\\/")


def write_plotly_js(path) -> Path:
    """Write :func:`plotly_js` (the script :func:`replay_html` embeds) to ``path``, for pages
    that reference it with ``plotly_src`` instead of carrying a copy each."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_output(out, plotly_js(), "plotly script")
    return out


def fleet_index_html(rows: list[dict], path, *, title: str = "steadyaim fleet") -> Path:
    """An index page linking every flight's report.

    ``rows``: one dict per log with at least ``file``; ``html`` (the report's path,
    relative to the index), ``format``, ``duration_s``, ``error`` and any scalar
    metrics are shown as columns.
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    keys = [k2 for k2 in dict.fromkeys(k2 for r in rows for k2 in r) if k2 != "html"]
    head = "".join(f'<th scope="col">{html.escape(k2)}</th>' for k2 in keys)
    body = []
    for r in rows:
        cells = []
        for k2 in keys:
            val = r.get(k2, "")
            if isinstance(val, float):
                val = "" if not math.isfinite(val) else f"{val:.4g}"
            txt = html.escape(str(val))
            if k2 == "file" and r.get("html"):
                txt = f'<a href="{html.escape(str(r["html"]))}">{txt}</a>'
            cells.append(f"<td>{txt}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    write_output(
        out,
        f"""<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">
<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>
<h1>{html.escape(title)}</h1><table class="meta" aria-label="flights">
<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table></body></html>
""",
        "fleet index",
    )
    return out
