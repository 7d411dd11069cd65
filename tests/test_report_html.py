"""The interactive replay report (``replay --html``), checked in a real headless Chromium.

Chromium and ChromeDriver come from Debian's packages (``.ci/run`` installs them);
on a machine without them the browser tests are skipped, unless
``STEADYAIM_REQUIRE_BROWSER=1`` (set by ``.ci/run``) turns that into a failure.
Screenshots go to ``tests/_artifacts/`` (or ``$STEADYAIM_ARTIFACTS``) for a person
to look at.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from _browser import ARTIFACTS, headless_chromium

import steadyaim as sa
from steadyaim.analysis.replay import gimbal_look_points, replay
from steadyaim.cli import main
from steadyaim.report.replay_html import replay_html

DATA = Path(__file__).parent / "data"
DJI = DATA / "dji" / "phantom4pro_flight_part1.csv"


@pytest.fixture(scope="module")
def dji():
    log = sa.load_log(DJI)
    la, lo, al, _ = gimbal_look_points(log)
    return log, replay(log, (la, lo, al), filter="cv")


@pytest.fixture(scope="module")
def report(dji, tmp_path_factory):
    log, res = dji
    return replay_html(log, res, tmp_path_factory.mktemp("html") / "dji.html")


def test_report_is_self_contained(report):
    """Works offline: no external script, stylesheet or image; plotly's bundle is inline."""
    text = report.read_text()
    assert not re.search(r"<script[^>]+src=", text)
    assert not re.search(r"<link[^>]+href=", text)
    markup = re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.S)  # the page itself
    assert not re.search(r"""(src|href)=["']?https?://""", markup)
    assert '<html lang="en">' in text


def test_the_embedded_bundle_is_plotly_basic_of_the_installed_version(report):
    """The page carries plotly.js's basic bundle, gzip-compressed (the browser unpacks it):
    unpacked here it is the vendored basic bundle, of the plotly.js version the installed
    plotly package bundles (whose figure JSON the page holds); every trace is a type that
    bundle has (scatter); the whole page is smaller than a quarter of the full script."""
    import base64
    import gzip
    import json

    from plotly.offline import get_plotlyjs

    from steadyaim.report import replay_html as rh

    text = report.read_text()
    packed = re.search(r'<script type="application/gzip;base64" id="plotly-gz">([^<]+)</script>',
                       text).group(1)
    js = gzip.decompress(base64.b64decode(packed)).decode()
    assert js == rh.plotly_js()
    version = re.search(r"plotly\.js v(\d+\.\d+\.\d+)", get_plotlyjs()[:200]).group(1)
    assert re.match(rf"/\*\*\s*\* plotly\.js \(basic - minified\) v{re.escape(version)}\n", js)
    dec = json.JSONDecoder()
    figs = [dec.raw_decode(text, m.end())[0]
            for m in re.finditer(r"\['(?:series|track)', ", text)]
    types = {t.get("type", "scatter") for f in figs for t in f["data"]}
    assert len(figs) == 2 and types == {"scatter"}
    assert len(text) < len(get_plotlyjs()) // 4


def test_plotly_basic_is_used_only_for_its_own_version(monkeypatch):
    """Another installed plotly (another plotly.js in its bundle) gets its own full bundle."""
    import plotly.offline

    from steadyaim.report import replay_html as rh

    fake = "/**\n* plotly.js v9.9.9\n*/\nwindow.Plotly = {};"
    monkeypatch.setattr(plotly.offline, "get_plotlyjs", lambda: fake)
    rh.plotly_js.cache_clear()
    try:
        assert rh.plotly_js() == fake
    finally:
        rh.plotly_js.cache_clear()


def test_header_states_the_logs_own_facts(report, dji):
    log, res = dji
    text = report.read_text()
    assert "dji-csv" in text and log.meta["droneType"] in text
    assert f"{log.time[-1] - log.time[0]:.1f} s" in text
    assert f"{int(res.valid.sum())} of {len(res)}" in text


def test_cli_writes_the_report_and_names_it(tmp_path, capsys):
    out = tmp_path / "r.html"
    rc = main(["replay", str(DJI), "--target", "gimbal", "--html", str(out), "--json"])
    from steadyaim.report.replay_html import _plotly_gz

    assert rc == 0 and _plotly_gz() in out.read_text()  # the page, with plotly embedded
    assert f'"html": "{out}"' in capsys.readouterr().out


def _samples_table(text: str) -> dict[str, list[int]]:
    """The page's "samples per trace" table: trace name -> its numbers."""
    from html.parser import HTMLParser

    class Rows(HTMLParser):
        def __init__(self):
            super().__init__()
            self.rows, self._row, self._in = [], None, False

        def handle_starttag(self, tag, attrs):
            if tag == "table" and ("aria-label", "samples per trace") in attrs:
                self._in = True
            if self._in and tag == "tr":
                self._row = []

        def handle_data(self, data):
            if self._row is not None:
                self._row.append(data)

        def handle_endtag(self, tag):
            if tag == "tr" and self._row is not None:
                self.rows.append(self._row)
                self._row = None
            if tag == "table":
                self._in = False

    p = Rows()
    p.feed(text)
    return {r[0]: [int(x.replace(",", "")) for x in r[1:]] for r in p.rows[1:]}


def test_a_short_flight_is_drawn_whole_and_says_nothing_of_decimation(report, dji):
    """Below the threshold every sample is drawn: no decimation sentence; the table gives
    each trace's samples, the log's own counts."""
    log, res = dji
    text = report.read_text()
    assert "min/max" not in text and "Long flight" not in text and "decimat" not in text
    table = _samples_table(text)
    assert len(table) == 10
    assert table["body yaw"] == [len(res)] and table["recorded gimbal vs target"] == [len(res)]
    assert table["GPS satellites"] == [len(log.gps.time)]


def test_max_points_is_checked(dji, tmp_path):
    with pytest.raises(ValueError, match="max_points"):
        replay_html(*dji, tmp_path / "x.html", max_points=1)


# ---------------------------------------------------------------- in the browser


@pytest.fixture(scope="module")
def browser():
    with headless_chromium(60.0) as d:
        yield d


def _wait(pred, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError("timed out waiting for the page")


def test_report_renders_and_hover_moves_the_line_of_sight(browser, report, dji):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    log, res = dji
    browser.get(report.as_uri())
    _wait(lambda: browser.execute_script(
        "var s=document.getElementById('series'), t=document.getElementById('track');"
        "return !!(s && t && s._fullLayout && t._fullLayout);"))
    # both plots drew SVG, with the expected traces: 3 attitude, 2 x (raw + cv) commands,
    # the recorded gimbal error, GPS satellites and fix type
    assert len(browser.find_elements(By.CSS_SELECTOR, "#series .main-svg")) >= 1
    assert browser.execute_script("return document.getElementById('series').data.length") == 10
    names = browser.execute_script(
        "return document.getElementById('track').data.map(function(d){return d.name})")
    assert names == ["track", "target", "line of sight (hovered time)", "vehicle (hovered time)"]
    # axis titles carry units
    text = browser.find_element(By.ID, "series").text
    for label in ("attitude [deg]", "turntable azimuth [deg]", "time [s]"):
        assert label in text

    drag = browser.find_element(By.CSS_SELECTOR, "#series .nsewdrag")
    seen = []
    for dx in (-200, 150):
        ActionChains(browser).move_to_element_with_offset(drag, dx, 5).perform()
        t_hover = float(_wait(lambda: browser.execute_script(
            "return document.getElementById('track').getAttribute('data-hover-time')")))
        # the marker must sit where the log's own position puts the vehicle at that time
        i = int(np.argmin(np.abs(res.time - t_hover)))
        v = np.flatnonzero(res.valid & np.isfinite(res.lat_deg))
        i0 = v[0]
        e, n, _ = pymap3d.geodetic2enu(log.lat_deg[i], log.lon_deg[i], log.alt_m[i],
                                       log.lat_deg[i0], log.lon_deg[i0], log.alt_m[i0])
        mx, my = browser.execute_script(
            "var d=document.getElementById('track').data[3]; return [d.x[0], d.y[0]];")
        assert mx == pytest.approx(e, abs=0.05) and my == pytest.approx(n, abs=0.05)
        lx = browser.execute_script("return document.getElementById('track').data[2].x")
        assert lx[0] == pytest.approx(e, abs=0.05)
        seen.append((t_hover, mx, my))
    assert seen[0][0] < seen[1][0]  # two different times, two different places
    assert (seen[0][1], seen[0][2]) != (seen[1][1], seen[1][2])

    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not severe, severe
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "replay_report_dji.png"))


@pytest.fixture(scope="module")
def fleet_site(tmp_path_factory):
    """``fleet --html`` over a DJI CSV, a PX4 ULog and a junk file: the index's path."""
    import shutil as sh

    tmp = tmp_path_factory.mktemp("fleet")
    logs = tmp / "logs"
    logs.mkdir()
    sh.copy(DJI, logs)
    sh.copy(DATA / "px4" / "sample_log_small.ulg", logs)
    (logs / "junk.txt").write_text("not a log\n")
    index = tmp / "site" / "index.html"
    index.parent.mkdir()  # an output file goes into an existing folder (docs/errors.md)
    rc = main(["fleet", str(logs), "--target", "55.5075,10.7175,30", "--out",
               str(tmp / "out"), "--scheduler", "none", "--html", str(index), "--json"])
    assert rc == 0
    return index


def _fleet_pages(index):
    return sorted(index.parent.glob("*_flights/*.html"))


def test_fleet_index_links_every_flights_report(fleet_site):
    """``fleet --html``: an index row per file, a working link per replayed flight, the
    junk file's row says why it has none."""
    from html.parser import HTMLParser

    index = fleet_site

    class Links(HTMLParser):
        def __init__(self):
            super().__init__()
            self.links, self.rows, self._row = [], [], None

        def handle_starttag(self, tag, attrs):
            if tag == "a":
                self.links.append(dict(attrs)["href"])
            if tag == "tr":
                self._row = []

        def handle_data(self, data):
            if self._row is not None:
                self._row.append(data)

        def handle_endtag(self, tag):
            if tag == "tr" and self._row is not None:
                self.rows.append("".join(self._row))
                self._row = None

    p = Links()
    p.feed(index.read_text())
    assert len(p.rows) == 1 + 3  # header + one per file
    assert len(p.links) == 2
    for href in p.links:
        page = (index.parent / href).resolve()
        assert page.is_file()
        assert re.search(r"<title>[^<]+ — steadyaim replay</title>", page.read_text())
    junk = [r for r in p.rows if "junk.txt" in r]
    assert len(junk) == 1 and "LogFormatError" in junk[0]  # the reason, in its row


def test_fleet_pages_share_one_local_plotly(fleet_site):
    """The flights' pages load plotly from the one copy beside the index (relative, offline)
    instead of each embedding the bundle; the copy is the script a standalone page embeds."""
    from steadyaim.report.replay_html import plotly_js

    index = fleet_site
    shared = sorted(index.parent.rglob("*.js"))
    assert shared == [index.parent / "plotly.min.js"]  # exactly one script file, once
    assert shared[0].read_text(encoding="utf-8") == plotly_js()
    pages = _fleet_pages(index)
    assert len(pages) == 2
    bundle_probe = plotly_js()[-2000:]  # a piece of the bundle a copy would contain
    for page in pages:
        text = page.read_text(encoding="utf-8")
        srcs = re.findall(r"<script[^>]+src=[\"']([^\"']+)", text)
        assert len(srcs) == 1 and (page.parent / srcs[0]).resolve() == shared[0].resolve()
        assert not re.search(r"https?://", srcs[0])
        assert not re.search(r"""<script[^>]+src=["']?https?://""", text)
        assert bundle_probe not in text and len(text) < len(bundle_probe) + 1_000_000


def test_fleet_page_renders_with_the_shared_script(browser, fleet_site):
    """A fleet page, opened from disk, draws both plots with plotly from the shared copy."""
    from selenium.webdriver.common.by import By

    page = [p for p in _fleet_pages(fleet_site) if p.name.endswith(DJI.name + ".html")][0]
    browser.get(page.as_uri())
    _wait(lambda: browser.execute_script(
        "var s=document.getElementById('series'), t=document.getElementById('track');"
        "return !!(window.Plotly && s && t && s._fullLayout && t._fullLayout);"))
    assert len(browser.find_elements(By.CSS_SELECTOR, "#series .main-svg")) >= 1
    names = browser.execute_script(
        "return document.getElementById('track').data.map(function(d){return d.name})")
    assert names == ["track", "target", "line of sight (hovered time)", "vehicle (hovered time)"]
    assert browser.execute_script(  # the series carry the flight's samples
        "return document.getElementById('series')._fullData"
        ".some(function(d){return d.x.length > 100})")
    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not severe, severe
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "fleet_report_dji.png"))


# ------------------------------------------------------- a long 400 Hz flight (15 minutes)


@pytest.fixture(scope="module")
def long_page(tmp_path_factory):
    """``replay --html`` of the benchmark's synthetic 400 Hz flight, cut to 15 minutes
    (360,000 rows, decimated 180:1, with roll spikes and a GPS dropout; the 1-hour page's
    size and render time are benchmark figures, benchmarks/bench_reports.py)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        from bench_reports import long_flight_replay
    finally:
        sys.path.pop(0)
    log, res = long_flight_replay(900.0)
    return replay_html(log, res, tmp_path_factory.mktemp("long") / "long.html"), log, res


def test_a_long_flight_states_its_decimation_and_each_traces_samples(long_page):
    page, log, res = long_page
    text = page.read_text()
    n = len(log.time)
    assert n == 360_000
    size = -(-n // 2000)  # ceil(n / (DISPLAY_POINTS // 2))
    assert re.search(rf"showing at most [\d,]+ of {n:,} samples per trace, min/max per "
                     rf"bucket of {size:,}", text)
    table = _samples_table(text)
    assert table["body roll"][0] == n and table["GPS satellites"][0] == len(log.gps.time)
    assert table["body roll"][1] <= 4_000  # no gap: two points per bucket at most
    # a bucket holding a gap draws up to two NaN points more, to break the line
    nan = np.isnan(res.pitch)
    gap_buckets = np.add.reduceat(nan, np.arange(0, n, size)).astype(bool).sum()
    assert 0 < gap_buckets and table["pitch command, raw"][1] <= 4_000 + 2 * gap_buckets


def test_a_long_flights_page_draws_every_peak(browser, long_page):
    """The page of the long flight draws in headless Chromium; each trace holds the points
    the table says, and its extremes are the raw series' (the one-sample roll spikes)."""
    from selenium.webdriver.common.by import By

    page, log, res = long_page
    browser.get(page.as_uri())
    _wait(lambda: browser.execute_script(
        "var s=document.getElementById('series'), t=document.getElementById('track');"
        "return !!(s && t && s._fullLayout && t._fullLayout);"), timeout=60)
    assert len(browser.find_elements(By.CSS_SELECTOR, "#series .main-svg")) >= 1
    assert len(browser.find_elements(By.CSS_SELECTOR, "#series path.js-line")) >= 10
    got = browser.execute_script(
        "return document.getElementById('series')._fullData.map(function(d){"
        "var lo=Infinity, hi=-Infinity, gaps=0; for (var i=0;i<d.y.length;i++){"
        "var v=d.y[i]; if (v===null||isNaN(v)) {gaps++; continue;}"
        "if (v<lo) lo=v; if (v>hi) hi=v;} return [d.name, d.x.length, lo, hi, gaps];})")
    table = _samples_table(page.read_text())
    raw = {"body roll": res.body_roll, "pitch command, raw": res.pitch,
           "azimuth command, cv filter": res.azimuth_filtered,
           "recorded gimbal vs target": res.recorded_gimbal_error}
    for name, length, lo, hi, _ in got:
        assert length == table[name][1]
        if name in raw:
            deg = np.degrees(raw[name])
            assert hi == pytest.approx(np.nanmax(deg), rel=1e-6)  # float32 on the page
            assert lo == pytest.approx(np.nanmin(deg), rel=1e-6)
    by_name = {g[0]: g for g in got}
    assert by_name["body roll"][3] > 30  # the 25-degree spikes on 12 degrees of bank
    assert by_name["pitch command, raw"][4] > 0  # the GPS dropouts stay gaps
    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not severe, severe
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "replay_report_15min_400hz.png"))
