"""Helpers of the tests that open ``steadyaim serve``'s live page (tests/test_live_page.py,
tests/test_sitl_mission.py): its printed URL, a snapshot of the page with the
/status.json snapshot it shows, and the check that the pilot's elements show that
snapshot's values.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
import urllib.request

import pytest


def num(text: str) -> float:
    """A number as the page prints it ("–": none)."""
    return float(text.replace("–", "nan"))


def get(url, token, timeout=5.0):
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"})
    with urllib.request.urlopen(req, timeout=timeout) as r:
        return r.status, r.read()


def page_url(proc, timeout=20.0) -> tuple[str, str]:
    """The live page's URL and token, as the service prints them at start-up (stderr)."""
    os.set_blocking(proc.stderr.fileno(), False)
    buf = b""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        chunk = proc.stderr.read()
        if chunk:
            buf += chunk
            m = re.search(rb"live page (http://\S+?)/\?token=(\S+)", buf)
            if m:
                return m.group(1).decode(), m.group(2).decode()
        time.sleep(0.05)
    raise AssertionError(f"no token printed: {buf[-500:]!r}")


def snapshot_pair(browser, base, token, script, timeout=10.0):
    """``script``'s result on the page (a dict with the page's ``data-uptime`` as
    ``uptime``, read in one go between two redraws) and the /status.json snapshot it was
    drawn from: a snapshot is fetched, then the page read until it draws that one (the page
    is a little behind the endpoint; a snapshot the page skipped: the next one)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        st = json.loads(get(base + "/status.json", token)[1])
        until = min(end, time.monotonic() + 1.0)
        while time.monotonic() < until:
            page = browser.execute_script(script)
            shown = float(page["uptime"] or "nan")
            if shown == st["uptime_s"]:
                return page, st
            if shown > st["uptime_s"]:
                break
            time.sleep(0.01)
    raise AssertionError("the page never showed the endpoint's snapshot")


PILOT_SCRIPT = """
const $ = id => document.getElementById(id), tv = $('topview');
const tr = el => ((el.getAttribute('transform') || '').match(/-?[0-9.]+/g) || []).map(Number);
const line = el => ['x1', 'y1', 'x2', 'y2'].map(k => Number(el.getAttribute(k)));
return {uptime: document.body.getAttribute('data-uptime'),
  heading: $('att-heading').textContent, pitch: $('att-pitch').textContent,
  roll: $('att-roll').textContent, nose: tr($('compass-nose')), adi: tr($('adi-horizon')),
  mpp: Number(tv.getAttribute('data-m-per-unit')),
  centre: (tv.getAttribute('data-centre-enu') || '').split(',').map(Number),
  vehicle: tr($('tv-vehicle')), target: tr($('tv-target')),
  target_shown: $('tv-target').getAttribute('visibility'),
  los: line($('tv-los')), scale: line($('tv-scale')),
  scale_label: $('tv-scale-label').textContent,
  tv_v: ['e', 'n', 'u'].map(k => $('tv-v-' + k).textContent),
  tv_t: ['e', 'n', 'u'].map(k => $('tv-t-' + k).textContent),
  origin: $('tv-origin').textContent, terr: $('terr').textContent,
  chart: $('line').getAttribute('points'), clip: $('clip-note').textContent,
  hi: $('clipped-hi').getAttribute('d'), lo: $('clipped-lo').getAttribute('d'),
  texts: Array.from(document.querySelectorAll('#statustext tr')).map(
    r => [r.className, Array.from(r.cells).map(c => c.textContent)]),
  injected: document.querySelectorAll('#statustext img').length};
"""


def check_pilot_view(page, st):
    """The page's pilot elements show ``st``'s values (the snapshot they were drawn from):
    numbers as printed, the drawings' geometry back in metres and degrees."""
    a = st["vehicle_attitude_deg"]
    assert num(page["heading"]) == pytest.approx(a["heading"], abs=0.051)
    assert num(page["pitch"]) == pytest.approx(a["pitch"], abs=0.051)
    assert num(page["roll"]) == pytest.approx(a["roll"], abs=0.051)
    assert page["nose"][0] == pytest.approx(a["heading"], abs=0.051)
    assert page["adi"][0] == pytest.approx(-a["roll"], abs=0.051)
    tv = st["top_view"]
    assert page["origin"] == tv["origin"]
    mpp, (ce, cn) = page["mpp"], page["centre"]

    def metres(x, y):  # SVG units -> (east, north) m: north up, the centre at (150, 150)
        return ce + (x - 150) * mpp, cn - (y - 150) * mpp
    v = tv["vehicle_enu_m"]
    assert metres(*page["vehicle"][:2]) == pytest.approx(v[:2], abs=0.06 * mpp)
    assert page["vehicle"][2] == pytest.approx(a["heading"], abs=0.051)
    assert [num(x) for x in page["tv_v"]] == pytest.approx(v, abs=0.051)
    t = tv["target_enu_m"]
    if t is not None:
        assert page["target_shown"] == "visible"
        assert metres(*page["target"][:2]) == pytest.approx(t[:2], abs=0.06 * mpp)
        assert [num(x) for x in page["tv_t"]] == pytest.approx(t, abs=0.051)
        # every point inside the view
        for x, y in (page["vehicle"][:2], page["target"][:2]):
            assert 0 <= x <= 300 and 0 <= y <= 300
    x1, y1, x2, y2 = page["los"]
    assert (x1, y1) == pytest.approx(page["vehicle"][:2], abs=0.06)
    az = math.degrees(math.atan2(x2 - x1, y1 - y2)) % 360.0
    assert (az - tv["boresight_deg"]["azimuth"] + 180) % 360 - 180 == pytest.approx(0, abs=0.1)
    sx1, _, sx2, _ = page["scale"]
    assert (sx2 - sx1) * mpp == pytest.approx(float(page["scale_label"].split()[0]), rel=1e-3)
    assert page["scale_label"].endswith(" m")
    # the chart: fixed log scale 0.01..10 deg over 132 units (y 150 at 0.01, 18 at 10)
    assert "log scale 0.01–10" in page["clip"]
    recent = [e for t, e in st["error_history"] if e is not None and st["uptime_s"] - t <= 60]
    assert len(page["chart"].split()) == len(recent)
    assert page["hi"].count("M") == sum(e > 10.0 for e in recent)  # clipped, marked
    assert page["lo"].count("M") == sum(e < 0.01 for e in recent)
    e = st["target_error_deg"]
    if e is not None:
        assert num(page["terr"]) == pytest.approx(e, abs=0.0006)
        y_last = float(page["chart"].split()[-1].split(",")[1])
        lg = math.log10(min(max(e, 0.01), 10.0))
        assert y_last == pytest.approx(150 - 132 * (lg + 2) / 3, abs=0.06)
    shown = [c[1] for c in page["texts"]]
    want = [[f"{m['age_s']:.0f}", m["level"], m["text"]]
            for m in st["autopilot_statustext"][-8:][::-1]]
    assert shown == want
    for (cls, _), m in zip(page["texts"], st["autopilot_statustext"][-8:][::-1]):
        assert cls == ("sev-error" if m["severity"] <= 3 else
                       "sev-warn" if m["severity"] == 4 else "")
