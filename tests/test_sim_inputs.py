"""Simulation and reproduction inputs that used to give a traceback, a
MemoryError or silent NaN are rejected with one line naming the field or option."""

from __future__ import annotations

import numpy as np
import pytest

from steadyaim.cli import main
from steadyaim.sim import load_scenario, preset_scenario, simulate_flight
from steadyaim.sim.scenario import preset_path
from steadyaim.sim.uav import MAX_STEP_TIMES_RATE, fastest_mode


def _one_line_error(capsys, words):
    err = capsys.readouterr().err.strip()
    head = err.split(": error:", 1)[0]  # "steadyaim" or argparse's "steadyaim <command>"
    assert head.split(" ")[0] == "steadyaim" and len(head.split()) <= 2, err
    assert ": error:" in err and "\n" not in err, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


# ---------------------------------------------------------------- RK4 step vs the UAV


def test_too_long_integration_step_rejected_instead_of_nan(tmp_path):
    s = preset_scenario("strong")
    slow = s.replace(rate=10.0, substeps=1)  # 0.1 s RK4 step: NaN or ZeroDivisionError
    with pytest.raises(ValueError, match="simulation.substeps"):
        simulate_flight(slow, seed=0, duration=5.0)
    text = preset_path("weak").read_text().replace("rate_hz = 100.0", "rate_hz = 5.0")
    p = tmp_path / "slow.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=r"slow\.toml: simulation\.substeps = 2 .*>= 4"):
        load_scenario(p)
    # the suggested substeps work and integrate finitely
    lam = fastest_mode(s.airframe, s.autopilot)
    need = int(np.ceil(lam / (10.0 * MAX_STEP_TIMES_RATE)))
    f = simulate_flight(s.replace(rate=10.0, substeps=need), seed=0, duration=5.0)
    assert np.all(np.isfinite(f.attitude_true))


def test_fastest_mode_is_the_largest_root():
    s = preset_scenario("weak")
    from steadyaim.sim.uav import damping_coefficients

    b = s.autopilot.kd + damping_coefficients(s.airframe) / np.asarray(s.airframe.inertia)
    roots = [np.roots([1.0, bi, ci]) for bi, ci in zip(b, s.autopilot.kp)]
    assert fastest_mode(s.airframe, s.autopilot) == pytest.approx(
        max(np.abs(r).max() for r in roots), rel=1e-12)
    # the shipped presets are well inside the bound
    assert fastest_mode(s.airframe, s.autopilot) / (s.rate * s.substeps) < 0.2


def test_huge_duration_rejected_before_allocating():
    s = preset_scenario("weak")
    with pytest.raises(ValueError, match="duration must be <= 3600"):
        simulate_flight(s, seed=0, duration=1e9)


def test_cli_huge_duration_one_line(capsys):
    assert main(["simulate", "weak", "--duration", "1e9", "--json"]) == 2
    _one_line_error(capsys, ["duration"])


# ---------------------------------------------------------------- --out is checked first


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "weak", "--duration", "0.5"],
        ["stabilize", "--wind", "weak", "--duration", "0.5"],
        ["reproduce", "--runs", "2", "--no-figures"],
    ],
)
def test_out_is_a_file_one_line_exit_2(tmp_path, capsys, argv):
    def rc(args):  # the output-path rule answers at parse time (argparse's exit 2)
        try:
            return main(args)
        except SystemExit as e:
            return e.code

    f = tmp_path / "a_file"
    f.write_text("x")
    assert rc([*argv, "--out", str(f)]) == 2
    _one_line_error(capsys, ["--out", "not a directory"])
    assert rc([*argv, "--out", str(f / "sub")]) == 2
    _one_line_error(capsys, ["--out", "cannot create"])


# ---------------------------------------------------------------- unknown keys


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("gyro_noise_std_dps = 0.02", "gyro_noise_std_dps = 0.02\ngyro_bias_dps = 0.5",
         "ins.gyro_bias_dps"),
        ("[target]", "[target]\nrange_m = 1500.0", "target.range_m"),
        ("[kalman]", "[filter]\nq = 1.0\n\n[kalman]", "filter.q"),
    ],
)
def test_unknown_field_rejected_naming_it(tmp_path, capsys, old, new, field):
    """A key no field reads (e.g. a model the simulator does not have) used to be ignored."""
    text = preset_path("weak").read_text()
    assert text.count(old) == 1
    p = tmp_path / "extra.toml"
    p.write_text(text.replace(old, new))
    with pytest.raises(ValueError, match=rf"extra\.toml: unknown field '{field}'"):
        load_scenario(p)
    assert main(["simulate", str(p), "--json"]) == 2
    _one_line_error(capsys, [field])


# ---------------------------------------------------------------- report wording


def test_report_states_the_measured_scatter_not_a_fixed_phrase():
    """report.md used to say the before-CT values scatter by "about a degree" whatever the
    numbers (the defaults give 1.4°-4.5°); it now prints the Monte-Carlo std range."""
    import re

    from steadyaim.analysis.reproduce import run_reproduction
    from steadyaim.report.reproduce import render_report

    rep = run_reproduction(runs=3, seed=0)
    txt = render_report(rep, [])
    assert "about a degree" not in txt
    stds = [rep.table2[c][a]["mc_std"] for c in ("before_weak", "before_strong")
            for a in ("azimuth", "pitch")]
    m = re.search(r"Monte-Carlo std shown \((\d+\.\d)°–(\d+\.\d)°\)", txt)
    assert m, txt
    assert float(m.group(1)) == pytest.approx(min(stds), abs=0.051)
    assert float(m.group(2)) == pytest.approx(max(stds), abs=0.051)
    f = rep.flights["strong"]
    sd = np.degrees(f.attitude_true[f.window] - np.asarray(f.scenario.attitude)).std(axis=0)
    assert f"({sd[0]:.1f}°, {sd[1]:.1f}°, {sd[2]:.1f}°) strong" in txt


def test_mil_hdbk_1797_notation_is_the_same_spectrum():
    """docs/simulation.md: 1797's forms with L_v = L_u/2, L_w = h/2 equal dryden_psd's
    8785C forms with L_v = L_u, L_w = h (checks the stated equivalence)."""
    from steadyaim.sim.wind import FT, W20_MODERATE, dryden_low_altitude, dryden_psd

    p = dryden_low_altitude(300 * FT, 25.0, W20_MODERATE)
    V = p.airspeed
    w = np.geomspace(1e-3, 50.0, 200)
    for axis, kind in ((0, "v"), (2, "w")):
        s, L = p.sigma[axis], p.length[axis] / 2.0  # 1797's length
        a = (L * w / V) ** 2
        phi_1797 = s**2 * 2 * L / (np.pi * V) * (1 + 12 * a) / (1 + 4 * a) ** 2
        np.testing.assert_allclose(dryden_psd(w, s, p.length[axis], V, kind=kind), phi_1797,
                                   rtol=1e-12)
