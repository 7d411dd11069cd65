"""Error budget (steadyaim budget): switches really switch sources off, independent sources'
variances add up, and the CLI reports them (or a one-line error)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from steadyaim.analysis.budget import CONTRIBUTIONS, error_budget, switch_off
from steadyaim.cli import main
from steadyaim.sim import preset_scenario, simulate_flight
from steadyaim.sim.sensors import SensorModel, sensor_preset

D = np.pi / 180


def test_everything_off_is_a_perfect_sensor_in_calm_air():
    scn, ideal = switch_off(preset_scenario("strong").with_sensors(sensor_preset("consumer_mems")),
                            CONTRIBUTIONS)
    assert ideal
    fl = simulate_flight(scn, seed=0, duration=1.0)
    assert np.array_equal(fl.attitude_ins, fl.attitude_true)
    assert np.array_equal(fl.gyro_body, fl.rates_body_true)
    assert np.array_equal(fl.attitude_time, fl.t) and not np.any(fl.position_error)
    assert np.array_equal(fl.C_turntable_from_body_known, fl.C_turntable_from_body)


def test_independent_sources_add_in_variance():
    # white attitude noise and a constant own-position error are independent and zero-mean:
    # their variance contributions must add up to the total (the interaction averages out)
    m = SensorModel(attitude_white_std=(0.05 * D,) * 3, position_std=(3.0, 3.0, 3.0),
                    position_tau=float("inf"), target_range=500.0)
    scn = preset_scenario("weak").replace(lead_in=5.0).with_sensors(m)
    b = error_budget(scn, seeds=range(16), duration=2.0, pipeline="open_loop")
    v = b["variance_mrad2"]
    tot = b["rms_mrad"] ** 2
    assert v["attitude_noise"] > 0 and v["position"] > 0
    assert v["attitude_noise"] + v["position"] == pytest.approx(tot, rel=0.15)
    for c in ("attitude_bias", "gyro", "mount", "latency"):
        assert v[c] == pytest.approx(0.0, abs=1e-9 * tot)  # absent sources change nothing
    # position alone: RMS of the cross-range part of a 3 m sigma error at 500 m
    assert b["without_mrad"]["attitude_noise"] == pytest.approx(
        np.sqrt(2) * 3.0 / 500.0 * 1e3, rel=0.35)


def test_cli_budget_json_and_errors(capsys, tmp_path, saved_figures):
    rc = main(["budget", "weak", "--pipeline", "open_loop", "--seeds", "1", "--duration", "1",
               "--sensors", "tactical_ins", "--json", "--plot", str(tmp_path / "b.png")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["error_model"] == "tactical_ins" and set(out["variance_mrad2"]) == (
        set(CONTRIBUTIONS) - {"servo"})
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the figure: the positive variance contributions stacked (mrad²), as in the JSON, under
    # the total RMS² and above the all-off floor
    (ax,) = saved_figures["b.png"].axes
    assert ax.get_ylabel() == "pointing-error variance [mrad²]"
    pos = [v for v in out["variance_mrad2"].values() if v > 0]
    bars = [r.get_height() for r in ax.patches]
    assert bars[: len(pos)] == pytest.approx(pos, rel=1e-12)
    total, floor = (ln.get_ydata()[0] for ln in ax.get_lines())
    assert total == pytest.approx(out["rms_mrad"] ** 2, rel=1e-12)
    assert floor == pytest.approx(out["floor_mrad"] ** 2, rel=1e-12)
    # a grey bar holds the interaction and the negative terms when they add up positive
    rest = out["interaction_mrad2"] + sum(v for v in out["variance_mrad2"].values() if v < 0)
    assert len(bars) == len(pos) + (rest > 0)
    assert sum(bars) == pytest.approx(sum(pos) + max(rest, 0.0), rel=1e-9)
    assert main(["budget", "weak", "--sensors", "navy"]) == 2
    assert "--sensors" in capsys.readouterr().err
    assert main(["budget", "weak", "--latency-sweep", "10,x"]) == 2
    assert "--latency-sweep" in capsys.readouterr().err
    assert main(["budget", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_stabilize_and_aim_state_the_error_model_and_uncertainty(capsys):
    rc = main(["stabilize", "--wind", "weak", "--duration", "1", "--sensors", "tactical_ins",
               "--latency", "20", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["error_model"] == "tactical_ins" and out["latency_compensation"] is True
    assert out["sensors"]["attitude_latency_ms"] == pytest.approx(20.0)
    assert main(["stabilize", "--wind", "weak", "--duration", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["error_model"] == "ins_table1_white"
    # aim: a 1 deg yaw sigma at a line of sight 60 deg up moves it by about cos(60 deg) rad/rad
    assert main(["aim", "--attitude", "0,0,0", "--target", "0,60", "--attitude-std", "1,0,0",
                 "--json"]) == 0
    u = json.loads(capsys.readouterr().out)["pointing_uncertainty"]
    assert u["sigma_mrad"] == pytest.approx(np.radians(1.0) * 1e3 * 0.5, rel=1e-6)
    assert main(["aim", "--attitude", "0,0,0", "--target", "0,60", "--attitude-std",
                 "-1,0,0"]) == 2


@pytest.mark.parametrize("argv,words", [
    (["--latency", "nan"], "--latency"),
    (["--seeds", "0"], "--seeds"),
    (["--duration", "-1"], "--duration"),
    (["--plot", ""], "--plot"),
])
def test_cli_budget_bad_options_exit_2_naming_them(capsys, argv, words):
    with pytest.raises(SystemExit) as ei:
        main(["budget", "weak", *argv])
    assert ei.value.code == 2 and words in capsys.readouterr().err


def test_cli_budget_plot_path_checked_before_running(tmp_path, capsys):
    with pytest.raises(SystemExit) as ei:  # the output-path rule, at parse time
        main(["budget", "weak", "--plot", str(tmp_path)])
    assert ei.value.code == 2
    assert "--plot" in (err := capsys.readouterr().err) and "is a directory" in err
