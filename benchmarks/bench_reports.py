"""Reports that scale (issue 27): ``fleet --html`` bytes on 50 logs, and the replay page of a
1-hour 400 Hz flight: its bytes and its render time in headless Chromium, from outside.

* ``fleet --html`` over 50 logs (the shared logs in ``../shared/data``, copied round-robin
  into a temporary folder until there are 50), run as a fresh ``steadyaim`` process with
  ``--scheduler none``: the HTML written (pages, index and the one ``plotly.min.js``)
  against the goal 5 MB + 300 kB per log.
* ``replay_html`` of :func:`long_flight` (3,600 s at 400 Hz: 1,440,000 attitude rows,
  10 Hz GPS with two dropouts, a 50 Hz gimbal, spikes): the page's bytes (goal <= 3 MB,
  the plotly bundle it embeds included: ``replay_html.plotly_js``, the basic one) and how
  long Debian's headless Chromium takes to load it and draw (``chromium --headless
  --dump-dom``, a fresh browser each time, median of 3; the
  same for an empty page and for the page of a short flight drawn whole are the
  yardsticks: browser start-up, and plotly's own start-up); and, from
  inside, the page's own navigation-to-drawn time (``window.steadyaimDrawnMs``, Selenium),
  beside the same flight as a fleet page (plotly's script a separate file, not packed).
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import row

ROOT = Path(__file__).resolve().parents[1]
FLEET_LOGS = 50
FLEET_GOAL = 5_000_000 + 300_000 * FLEET_LOGS
PAGE_GOAL = 3_000_000
#: The target the synthetic vehicle orbits (lat, lon, alt MSL).
TARGET = (47.3977, 8.5456, 420.0)


def long_flight(duration_s: float = 3600.0, rate_hz: float = 400.0, seed: int = 27):
    """A synthetic ``FlightLog`` (through the loaders' own :func:`assemble`): an orbit of
    radius 150 m around :data:`TARGET` at 100 m above it, attitude at ``rate_hz`` with noise
    and one-sample roll spikes every ~97 s, GPS at 10 Hz (two dropouts of 20 s), an
    earth-frame gimbal at 50 Hz looking at the target with a slow 0.5 deg error.
    """
    from steadyaim.geometry.rotations import attitude_matrix
    from steadyaim.io.logs._assemble import LogRecords, assemble

    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = 10.0 + np.arange(n) / rate_hz
    w = 2 * np.pi / 120.0  # one orbit in 2 minutes
    yaw = np.mod(w * t + np.pi / 2, 2 * np.pi) + 0.01 * rng.standard_normal(n)  # clockwise
    pitch = np.radians(3.0) * np.sin(0.3 * t) + 0.005 * rng.standard_normal(n)
    roll = np.radians(12.0) + 0.005 * rng.standard_normal(n)
    spikes = np.arange(int(37 * rate_hz), n, int(97 * rate_hz))
    roll[spikes] += np.radians(25.0)
    C = attitude_matrix(yaw, pitch, roll)
    tg = np.arange(t[0], t[-1], 0.1)
    m_lat, m_lon = 111_132.0, 111_320.0 * np.cos(np.radians(TARGET[0]))
    lat = TARGET[0] + 150.0 * np.cos(w * tg) / m_lat
    lon = TARGET[1] + 150.0 * np.sin(w * tg) / m_lon
    fix = np.full(tg.size, 3)
    for a in (900.0, 2400.0):
        fix[(tg >= a) & (tg < a + 20.0)] = 0
    sats = 14 + np.round(2 * np.sin(tg / 300.0)).astype(int)
    gps = {"time": tg, "lat_deg": lat, "lon_deg": lon, "alt_m": np.full(tg.size, TARGET[2] + 100),
           "fix_type": fix, "n_sats": np.where(fix > 0, sats, 0), "source": "synthetic GPS"}
    tgim = np.arange(t[0], t[-1], 0.02)
    az = np.mod(w * tgim + np.pi, 2 * np.pi)  # from the orbit towards its centre
    el = -np.arctan2(100.0, 150.0) + np.radians(0.5) * np.sin(tgim / 50.0)
    gimbal = {"time": tgim, "yaw": az, "pitch": el, "roll": np.zeros(tgim.size),
              "frame": "earth", "source": "synthetic gimbal", "device": "1"}
    return assemble(LogRecords(path=f"synthetic_{duration_s:.0f}s_{rate_hz:.0f}Hz.bin",
                               fmt="synthetic", att_time=t, C_body_from_geo=C,
                               attitude_source="synthetic attitude", gps=gps,
                               gimbals=[gimbal]))


def long_flight_replay(duration_s: float = 3600.0, rate_hz: float = 400.0):
    """:func:`long_flight` and its replay towards :data:`TARGET` (``cv`` filter)."""
    from steadyaim.analysis.replay import replay

    log = long_flight(duration_s, rate_hz)
    return log, replay(log, TARGET, filter="cv")


def _short_flight_page(path) -> Path:
    """The ``replay --html`` page of the tests' DJI flight (1,585 rows at 10 Hz, drawn whole:
    the yardstick of a page whose flight needs no decimation)."""
    import steadyaim as sa
    from steadyaim.analysis.replay import gimbal_look_points, replay
    from steadyaim.report.replay_html import replay_html

    log = sa.load_log(ROOT / "tests" / "data" / "dji" / "phantom4pro_flight_part1.csv")
    la, lo, al, _ = gimbal_look_points(log)
    return replay_html(log, replay(log, (la, lo, al), filter="cv"),
                       Path(path).with_name("short_flight_dji_1585_rows.html"))


def _shared_logs() -> list[Path]:
    for d in (ROOT.parent / "shared" / "data", ROOT.parent.parent / "shared" / "data"):
        if d.is_dir():
            return sorted(p for p in d.rglob("*")
                          if p.suffix.lower() in (".bin", ".tlog", ".ulg", ".csv")
                          and "imu" not in p.parts and "gimbal_bench" not in p.parts)
    return []


def _render_s(page: Path, chromium: str, tmp: Path) -> float:
    """Seconds for a fresh headless Chromium to load ``page``, run its scripts and dump the
    DOM (checked: both plots drew their SVG). The virtual time budget lets the page's
    pending work finish before the dump; idle time is skipped, not waited."""
    t0 = time.perf_counter()
    dom = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                          "--disable-dev-shm-usage", "--no-first-run", "--disable-sync",
                          "--disable-background-networking", "--disable-component-update",
                          f"--user-data-dir={tmp / 'profile'}", "--window-size=1280,1600",
                          # without it the DOM may be dumped before the promise that
                          # unpacks plotly and draws has run (seen: no plot in the dump)
                          "--virtual-time-budget=60000", "--dump-dom", page.as_uri()],
                         check=True, capture_output=True, text=True, timeout=120).stdout
    dt = time.perf_counter() - t0
    if "plotly" in page.read_text() and dom.count('class="main-svg"') < 4:
        raise RuntimeError(f"chromium did not draw the plots of {page}")
    return dt


def _drawn_ms(pages: list[Path], repeat: int) -> list[float]:
    """Per page, the median over ``repeat`` loads (one Selenium-driven headless Chromium) of
    the page's own ``window.steadyaimDrawnMs``: navigation start to both plots drawn."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1280,800"):
        opts.add_argument(a)
    opts.binary_location = shutil.which("chromium")
    d = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)
    d.set_page_load_timeout(120)
    try:
        out = []
        for page in pages:
            got = []
            for _ in range(repeat):
                d.get(page.as_uri())
                end = time.monotonic() + 120
                ms = None
                while ms is None and time.monotonic() < end:
                    ms = d.execute_script("return window.steadyaimDrawnMs || null")
                    time.sleep(0.05)
                if ms is None:
                    raise RuntimeError(f"{page} did not draw in 120 s")
                got.append(float(ms))
            out.append(statistics.median(got))
        return out
    finally:
        d.quit()


def run(quick: bool) -> list[dict]:
    out = []
    repeat = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="bench_reports_") as d:
        tmp = Path(d)
        # fleet --html on 50 logs
        src = _shared_logs()
        if src:
            logs = tmp / "logs"
            logs.mkdir()
            for i in range(FLEET_LOGS):
                p = src[i % len(src)]
                shutil.copy(p, logs / f"{i:02d}_{p.name}")
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"),
                                                 *filter(None, [env.get("PYTHONPATH")])])
            index = tmp / "site" / "index.html"
            index.parent.mkdir()  # an output file's folder must exist (docs/errors.md)
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "steadyaim", "fleet", str(logs), "--target",
                            "47.3977,8.5456,420", "--out", str(tmp / "fleet_out"),
                            "--scheduler", "none", "--html", str(index), "--json"],
                           check=True, capture_output=True, env=env, timeout=3600)
            wall = time.perf_counter() - t0
            files = [p for p in index.parent.rglob("*") if p.is_file()]
            total = sum(p.stat().st_size for p in files)
            pages = [p for p in files if p.suffix == ".html" and p != index]
            js = index.parent / "plotly.min.js"
            out.append(row(f"fleet --html, {FLEET_LOGS} logs ({len(src)} shared, repeated)",
                           wall, per="run", html_bytes=total, goal_bytes=FLEET_GOAL,
                           pages=len(pages), plotly_js_bytes=js.stat().st_size,
                           largest_page_bytes=max(p.stat().st_size for p in pages),
                           within_goal=bool(total <= FLEET_GOAL)))
        # the replay page of a 1-hour 400 Hz flight
        from plotly.offline import get_plotlyjs

        from steadyaim.report.replay_html import plotly_js, replay_html, write_plotly_js

        log, res = long_flight_replay()
        t0 = time.perf_counter()
        page = replay_html(log, res, tmp / "long.html")
        gen = time.perf_counter() - t0

        size = page.stat().st_size
        text = page.read_text(encoding="utf-8")
        packed = text.index("</script>", text.index('id="plotly-gz"')) - text.index(
            'id="plotly-gz"')
        out.append(row("replay_html of the 1-hour 400 Hz flight (write the page)", gen,
                       per="page", page_bytes=size, goal_bytes=PAGE_GOAL,
                       within_goal=bool(size <= PAGE_GOAL),
                       plotly_bundle_bytes=len(plotly_js().encode()),
                       full_plotly_bundle_bytes=len(get_plotlyjs().encode()),
                       embedded_packed_bundle_bytes=packed,
                       page_without_bundle_bytes=size - packed))
        short = _short_flight_page(tmp / "short.html")
        chromium = shutil.which("chromium")
        if chromium:
            empty = tmp / "empty.html"
            empty.write_text("<!DOCTYPE html><html><body>empty</body></html>")
            base = statistics.median(_render_s(empty, chromium, tmp) for _ in range(repeat))
            small = statistics.median(_render_s(short, chromium, tmp) for _ in range(repeat))
            secs = statistics.median(_render_s(page, chromium, tmp) for _ in range(repeat))
            out.append(row("chromium --headless --dump-dom, empty page (yardstick)", base,
                           per="launch"))
            out.append(row(f"chromium --headless --dump-dom, {short.stem} (yardstick)", small,
                           per="launch", page_bytes=short.stat().st_size))
            out.append(row("chromium --headless --dump-dom, the 1-hour page", secs,
                           per="launch", minus_empty_page_s=secs - base,
                           minus_short_flight_s=secs - small, goal_s=3.0))
            if shutil.which("chromedriver"):
                # the same flight as a fleet page (plotly's script as a file beside it, not
                # packed): what unpacking the embedded bundle costs in the browser
                write_plotly_js(tmp / "plotly.min.js")
                shared = replay_html(log, res, tmp / "flights" / "long.html",
                                     plotly_src="../plotly.min.js")
                packed_ms, shared_ms, short_ms = _drawn_ms([page, shared, short], repeat)
                out.append(row("in the page: navigation to both plots drawn, the 1-hour page",
                               packed_ms / 1e3, per="load"))
                out.append(row("in the page: same, plotly as a separate file (fleet page)",
                               shared_ms / 1e3, per="load",
                               page_bytes=shared.stat().st_size))
                out.append(row(f"in the page: same, {short.stem} (yardstick)", short_ms / 1e3,
                               per="load"))
    return out
