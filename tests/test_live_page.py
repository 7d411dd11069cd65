"""The live page of ``steadyaim serve --http``: a running service with the simulated
gimbal and a vehicle played from a real log, opened in Debian's headless Chromium.

The page must show angles that change and agree with the JSON endpoint, update at
>= 5 Hz, and accept a target only with the token printed at start-up.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pymap3d
import pytest
from _browser import ARTIFACTS, headless_chromium
from _live import serve
from _live_page import PILOT_SCRIPT, check_pilot_view, get, num, page_url, snapshot_pair

LOG = Path(__file__).parent / "data" / "ardupilot" / "uob_2023-07-06_10-12-18_first1200k.bin"


def _post(url, body: dict, timeout=5.0):
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


@pytest.fixture(scope="module")
def running():
    # port 0: the service binds a free port and prints the page's URL with it
    with serve("--http", "127.0.0.1:0", duration=60.0) as (proc, ap, _gcs):
        base, token = page_url(proc)
        veh = subprocess.Popen([sys.executable, "-m", "steadyaim", "replay", str(LOG),
                                "--mavlink", f"udpout:127.0.0.1:{ap}"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            end = time.monotonic() + 20.0
            while time.monotonic() < end:  # until the vehicle's attitude has arrived
                st = json.loads(get(base + "/status.json", token)[1] or b"{}")
                if st.get("attitude_lost") is False and st.get("vehicle", {}).get("lat"):
                    break
                time.sleep(0.2)
            else:
                raise AssertionError(f"the vehicle never arrived: {st}")
            yield base, token, ap
        finally:
            veh.terminate()
            veh.wait(5)


def test_http_refuses_a_non_loopback_address_without_http_bind(capsys):
    from steadyaim.cli import main

    assert main(["serve", "--autopilot", "udpin:127.0.0.1:1", "--http", "0.0.0.0:8080"]) == 2
    assert "--http-bind" in capsys.readouterr().err


def test_status_json_and_events(running):
    base, token, _ = running
    code, body = get(base + "/status.json", token)
    st = json.loads(body)
    assert code == 200 and st["links"]["autopilot"]["rx_msgs"] > 0
    assert st["vehicle"]["lat"] == pytest.approx(st["vehicle"]["lat"])  # finite
    # Server-Sent Events at >= 5 Hz (timed from the second event: the first is the
    # snapshot already there when the stream opens)
    stamps = []
    req = urllib.request.Request(base + "/events", headers={"Authorization": f"Bearer {token}"})
    with urllib.request.urlopen(req, timeout=5.0) as r:
        while len(stamps) < 21:
            line = r.readline()
            if line.startswith(b"data: "):
                json.loads(line[6:])
                stamps.append(time.monotonic())
    rate = 19 / (stamps[-1] - stamps[1])
    assert rate >= 5.0, f"{rate:.1f} events/s"


def test_target_needs_the_token(running):
    base, token, _ = running
    assert _post(base + "/target", {"kind": "angles", "pitch_deg": -30, "yaw_deg": 10})[0] == 403
    assert _post(base + "/target", {"token": "nope", "kind": "neutral"})[0] == 403
    assert _post(base + "/target", {"token": token, "kind": "angles", "pitch_deg": 95,
                                    "yaw_deg": 0})[0] == 400
    code, body = _post(base + "/target", {"token": token, "kind": "angles", "pitch_deg": -30.0,
                                          "yaw_deg": 10.0})
    assert code == 200, body
    end = time.monotonic() + 2.0  # the snapshot is republished every 0.1 s
    while time.monotonic() < end:
        st = json.loads(get(base + "/status.json", token)[1])
        if st["mode"].startswith("angles"):
            break
        time.sleep(0.05)
    assert st["target"]["pitch_deg"] == pytest.approx(-30.0)
    assert st["target"]["yaw_deg"] == pytest.approx(10.0)
    assert st["rejected_page_requests"] >= 3


@pytest.fixture(scope="module")
def browser():
    with headless_chromium(30.0) as d:
        yield d


def test_page_shows_changing_angles_that_match_the_json(running, browser):
    from selenium.webdriver.common.by import By

    base, token, _ = running
    v = json.loads(get(base + "/status.json", token)[1])["vehicle"]
    lat, lon, alt = pymap3d.enu2geodetic(80.0, 60.0, -30.0, v["lat"], v["lon"], v["alt_msl"])
    code, _ = _post(base + "/target", {"token": token, "kind": "location", "lat": float(lat),
                                       "lon": float(lon), "alt_msl": float(alt)})
    assert code == 200
    browser.get(f"{base}/?token={token}")  # the printed URL: sets the cookie, shows the page
    end = time.monotonic() + 15
    while time.monotonic() < end and int(browser.find_element(By.TAG_NAME, "body")
                                         .get_attribute("data-updates") or 0) < 5:
        time.sleep(0.1)
    seen = []
    for _ in range(2):
        page, st = snapshot_pair(browser, base, token, (
            "return {yaw: document.getElementById('cmd-yaw').textContent,"
            " pitch: document.getElementById('cmd-pitch').textContent,"
            " uptime: document.body.getAttribute('data-uptime')}"))
        shown = (num(page["yaw"]), num(page["pitch"]))
        js = st["joint_setpoint_deg"]  # the snapshot the page drew: as printed (2 decimals)
        assert shown[0] == pytest.approx(js[0], abs=0.0051)
        assert shown[1] == pytest.approx(js[1], abs=0.0051)
        seen.append(shown)
        time.sleep(3.0)
    assert seen[0] != seen[1], "the shown angles did not change"
    assert browser.find_element(By.ID, "conn").text == "connected"
    rows = browser.execute_script(  # read in one go: the table is redrawn at 10 Hz
        "return Array.from(document.querySelectorAll('#links tr')).map(r => r.innerText)")
    assert any("autopilot" in r and "up" in r for r in rows)
    # accessible: every input has a label
    for inp in browser.find_elements(By.TAG_NAME, "input"):
        assert browser.find_elements(By.CSS_SELECTOR, f"label[for='{inp.get_attribute('id')}']")
    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not severe, severe
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "serve_live_page.png"))


def test_page_shows_the_pilots_view_from_the_json(running, browser):
    """Attitude, top view, STATUSTEXT (an autopilot's text is text, never HTML) and the
    error chart show the snapshot's values; the stop button puts the gimbal to neutral."""
    from pymavlink import mavutil
    from selenium.webdriver.common.by import By

    base, token, ap = running
    ap_conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ap}", source_system=1,
                                         source_component=1, dialect="ardupilotmega")
    evil = '<img src=x onerror="document.title=1">'
    try:
        for sev, text in ((6, "EKF3 IMU0 is using GPS"), (4, "Low battery " + evil),
                          (2, "PreArm: Mount: not healthy")):
            ap_conn.mav.statustext_send(sev, text.encode())
    finally:
        ap_conn.close()
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        st = json.loads(get(base + "/status.json", token)[1])
        if len(st["autopilot_statustext"]) >= 3:
            break
        time.sleep(0.1)
    assert [m["text"] for m in st["autopilot_statustext"][-3:]][1].endswith(evil)
    browser.get(f"{base}/?token={token}")
    end = time.monotonic() + 15
    while time.monotonic() < end and int(browser.find_element(By.TAG_NAME, "body")
                                         .get_attribute("data-updates") or 0) < 3:
        time.sleep(0.1)
    page, st = snapshot_pair(browser, base, token, PILOT_SCRIPT)
    assert st["top_view"]["target_enu_m"] is not None  # the location set above
    check_pilot_view(page, st)
    assert page["injected"] == 0 and browser.title.startswith("steadyaim")
    assert [c[0] for c in page["texts"][:3]] == ["sev-error", "sev-warn", ""]
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "serve_live_page_pilot.png"))
    browser.find_element(By.ID, "btn-neutral").click()
    end = time.monotonic() + 15.0  # a bound, not a figure: the POST's answer under load
    while time.monotonic() < end and "accepted" not in \
            browser.find_element(By.ID, "cmd-result").text:
        time.sleep(0.05)
    assert browser.find_element(By.ID, "cmd-result").text.startswith("accepted")
    # /status.json is the snapshot the service last published (a few per second): the
    # accepted command shows in a later one
    end = time.monotonic() + 5.0
    while time.monotonic() < end and \
            json.loads(get(base + "/status.json", token)[1])["mode"] != "neutral":
        time.sleep(0.05)
    assert json.loads(get(base + "/status.json", token)[1])["mode"] == "neutral"
    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not severe, severe
