"""Scenario files: shipped presets hold Table 1; bad files are rejected naming the field."""

from __future__ import annotations

import math
import re

import pytest

from steadyaim.cli import main
from steadyaim.sim import PRESETS, Scenario, load_scenario, preset_scenario
from steadyaim.sim.scenario import preset_path


def test_presets_hold_table1():
    for name, x0 in (("weak", (120.2, 60.1, 80.0)), ("strong", (120.5, 60.4, 80.0))):
        s = preset_scenario(name)
        assert isinstance(s, Scenario) and s.name == name
        assert s.duration == 60.0
        assert tuple(round(math.degrees(a), 9) for a in s.attitude) == (120.0, 60.0, 80.0)
        assert tuple(round(math.degrees(a), 9) for a in s.initial_estimate) == x0
        assert (s.kalman_P0, s.kalman_Q, s.kalman_R) == (1.0, 1e-4, 0.09)
        assert tuple(round(math.degrees(a), 12) for a in s.ins_noise_std) == (0.01,) * 3
        assert math.degrees(s.ins_error_std) == pytest.approx(0.3)
    assert preset_scenario("strong").w20 == pytest.approx(2 * preset_scenario("weak").w20, rel=1e-6)


def test_load_scenario_equals_preset():
    for name in PRESETS:
        assert load_scenario(preset_path(name)) == preset_scenario(name)


def test_unknown_preset():
    with pytest.raises(ValueError, match="name must be one of"):
        preset_scenario("gale")


def _edit(text: str, key: str, value: str | None) -> str:
    """Replace (or with None delete) the line ``key = ...`` in a scenario text."""
    pat = re.compile(rf"^{re.escape(key)}\s*=.*$", re.M)
    assert pat.search(text), key
    return pat.sub("" if value is None else f"{key} = {value}", text, count=1)


BAD = [
    # (key in its table, new value or None = delete, field named in the message, words)
    ("duration_s", None, "simulation.duration_s", "missing"),
    ("rate_hz", "0.5", "simulation.rate_hz", ">= 1"),
    ("duration_s", "-60.0", "simulation.duration_s", "> 0"),
    ("substeps", "2.5", "simulation.substeps", "integer"),
    ("attitude_deg", "[120.0, 60.0]", "uav.attitude_deg", "list of 3"),
    ("attitude_deg", "[120.0, 89.5, 80.0]", "uav.attitude_deg[1]", "±89"),
    ("inertia_kgm2", "[0.9, 0.0, 1.5]", "uav.inertia_kgm2[1]", "> 0"),
    ("airspeed_mps", '"fast"', "uav.airspeed_mps", "number"),
    ("altitude_m", "1000.0", "wind.altitude_m", "<="),
    ("w20_mps", "-1.0", "wind.w20_mps", ">= 0"),
    ("turbulence", "1", "wind.turbulence", "true or false"),
    ("onset_s", None, "wind.gust.onset_s", "missing"),
    ("length_m", "0.0", "wind.gust.length_m", "> 0"),
    ("noise_std_deg", "[0.01, -0.01, 0.01]", "ins.noise_std_deg[1]", ">= 0"),
    ("attitude_error_std_deg", "nan", "ins.attitude_error_std_deg", "finite"),
    ("attitude_error_tau_s", "-1.0", "ins.attitude_error_tau_s", ">= 0"),
    ("sequence", '"xyz"', "mount.sequence", "one of"),
    ("pitch_deg", "95.0", "target.pitch_deg", "<= 90"),
    ("R_deg2", "0.0", "kalman.R_deg2", "> 0"),
    ("P0_deg2", None, "kalman.P0_deg2", "missing"),
]


@pytest.mark.parametrize("key,value,field,words", BAD)
def test_bad_scenario_rejected_naming_the_field(tmp_path, key, value, field, words):
    text = _edit(preset_path("weak").read_text(), key, value)
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert field in msg and words in msg and "bad.toml" in msg, msg


def test_missing_table_and_not_toml(tmp_path):
    text = preset_path("weak").read_text().replace("[autopilot]", "[autopilot_typo]")
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match="autopilot.natural_frequency_radps"):
        load_scenario(p)
    p.write_text("this is = = not toml")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_scenario(p)
    with pytest.raises(ValueError, match="not found"):
        load_scenario(tmp_path / "nope.toml")


def test_inf_tau_accepted(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(_edit(preset_path("weak").read_text(), "attitude_error_tau_s", "inf"))
    assert math.isinf(load_scenario(p).ins_error_tau)


def test_cli_simulate_bad_file_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text(_edit(preset_path("weak").read_text(), "w20_mps", "-3"))
    assert main(["simulate", str(p)]) == 2
    err = capsys.readouterr().err
    assert "wind.w20_mps" in err and err.count("\n") == 1
