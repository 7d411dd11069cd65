"""Bench plant identification on the real gimbal2022 recording (tests/data/gimbal_bench)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from steadyaim.control.identify import (
    BenchPlantModel,
    bench_plant_preset,
    identify_bench_plant,
    simulate_bench_plant,
)
from steadyaim.io.bench import BenchRecording, load_bench_recording
from steadyaim.report.identification import plot_identification

DATA = Path(__file__).parent / "data" / "gimbal_bench" / "closed_loop_step_response.txt"


@pytest.fixture(scope="module")
def rec():
    return load_bench_recording(DATA)


@pytest.fixture(scope="module")
def fit(rec):
    return identify_bench_plant(rec)


@pytest.fixture(scope="module")
def oracle(rec):
    """The same plant without dead time, fitted independently: scipy.signal's exact ZOH
    discretisation (cont2discrete) and simulation (dlsim) of K ωn² / (s² + 2ζωn s + ωn²),
    started like the library from the first measured angle and rate, plus a drift term."""
    from scipy import signal
    from scipy.optimize import least_squares

    dt = float(np.mean(np.diff(rec.t)))
    tt = rec.t - rec.t[0]
    x0 = [rec.angle_deg[0], rec.rate_dps[0]]

    def sim(p):
        K, wn, z, u0, drift = p
        A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * z * wn]])
        B = np.array([[0.0], [K * wn * wn]])
        Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))),
                                                dt, method="zoh")
        _, y, _ = signal.dlsim((Ad, Bd, Cd, Dd, dt), rec.command_deg - u0, x0=x0)
        return y[:, 0] + drift * tt

    sol = least_squares(lambda p: sim(p) - rec.angle_deg, [1.0, 60.0, 0.5, 0.0, 0.0],
                        x_scale="jac")
    names = ("gain", "omega_n", "zeta", "command_offset_deg", "drift")
    return {**dict(zip(names, map(float, sol.x))),
            "rms_error_deg": float(np.sqrt(np.mean(sol.fun**2)))}


def test_recording_format(rec):
    assert rec.t.shape == (1200,)
    assert rec.dt == pytest.approx(0.005, rel=1e-3)
    # six 5-degree steps: the angle spends time near 0 and near 5 degrees only
    hi = rec.angle_deg > 2.5
    assert np.count_nonzero(np.diff(hi.astype(int)) != 0) == 6
    assert np.median(rec.angle_deg[hi]) == pytest.approx(5.0, abs=0.05)


def test_fit_error_guard(fit, oracle):
    # the library's model class contains the oracle's (dead time 0): its least-squares
    # optimum cannot be worse than scipy's fit of the smaller model
    assert fit.rms_error_deg <= oracle["rms_error_deg"] * (1 + 1e-6)
    m = fit.model
    # the dead time is a fraction of a sample, so the two fits must describe the same plant:
    # the well-determined gain and offset within 3 standard errors, ωn and ζ (which trade
    # off against the dead time) within 5 %
    for name in ("gain", "command_offset_deg"):
        assert abs(getattr(m, name) - oracle[name]) < 3 * fit.stderr[name], name
    for name in ("omega_n", "zeta"):
        assert getattr(m, name) == pytest.approx(oracle[name], rel=0.05), name
    # requirement, not measurement: a plant model for loop design must follow the 5° steps
    # to under 1 % RMS (0.05°) and 5 % at worst (0.25°)
    assert fit.rms_error_deg < 0.01 * 5.0
    assert fit.max_error_deg < 0.05 * 5.0
    # physically plausible: gain slightly below 1 (field-angle drive with a load),
    # lightly damped, resonance around 16 Hz, dead time below one sample
    assert 0.9 < m.gain < 1.0
    assert 80 < m.omega_n < 130
    assert 0.05 < m.zeta < 0.3
    assert 0 <= m.delay_s < m.dt
    for name, se in fit.stderr.items():
        assert np.isfinite(se) and se > 0, name
    assert fit.stderr["omega_n"] < 0.05 * m.omega_n


def test_model_beats_static_gain(rec, fit):
    # the dynamics matter: a static map angle = K (u - u0) fits far worse
    K, c = np.polyfit(rec.command_deg, rec.angle_deg, 1)
    static_rms = np.sqrt(np.mean((K * rec.command_deg + c - rec.angle_deg) ** 2))
    assert fit.rms_error_deg < 0.2 * static_rms


def test_shipped_preset_explains_the_recording(rec, oracle):
    # the preset is checked against the recording itself, not against the fitter's output:
    # simulated from the measured command (with the best straight-line gyro drift, a
    # property of that sensor and not of the preset) it follows the measured angle as well
    # as scipy's independent fit does, and the RMS its file states is the one it achieves
    preset, info = bench_plant_preset()
    sim = simulate_bench_plant(preset, rec.command_deg, angle0_deg=rec.angle_deg[0],
                               rate0_dps=rec.rate_dps[0])
    tt = rec.t - rec.t[0]
    r = rec.angle_deg - sim
    drift = float(tt @ r / (tt @ tt))
    rms = float(np.sqrt(np.mean((r - drift * tt) ** 2)))
    assert rms <= oracle["rms_error_deg"] * (1 + 1e-3)
    assert info["rms_error_deg"] == pytest.approx(rms, rel=1e-3)
    assert drift == pytest.approx(oracle["drift"], abs=0.01)


def test_recovers_known_parameters(rec):
    # synthetic data from a known model driven by the real command: the fit returns it
    true = BenchPlantModel(gain=0.9, omega_n=80.0, zeta=0.3, delay_s=0.0021,
                           command_offset_deg=7.0, dt=rec.dt)
    y = simulate_bench_plant(true, rec.command_deg)
    y = y + np.random.default_rng(0).normal(0, 0.01, y.shape)
    rate = np.gradient(y, rec.t)
    rate[0] = 0.0  # the synthetic run starts at rest, as the gyro would say
    syn = BenchRecording(rec.t, y, rate, rec.integrator, rec.command_deg)
    res = identify_bench_plant(syn)
    for name in ("gain", "omega_n", "zeta", "delay_s", "command_offset_deg"):
        est, se = getattr(res.model, name), res.stderr[name]
        assert abs(est - getattr(true, name)) < 5 * se + 1e-9, name
    assert res.rms_error_deg == pytest.approx(0.01, rel=0.15)


def test_bad_inputs(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1,2,3\n")
    with pytest.raises(ValueError, match="5 comma-separated"):
        load_bench_recording(bad)
    with pytest.raises(ValueError, match="omega_n"):
        BenchPlantModel(gain=1.0, omega_n=-1.0, zeta=0.1, delay_s=0.0, command_offset_deg=0.0)
    with pytest.raises(ValueError, match="command_deg"):
        simulate_bench_plant(bench_plant_preset()[0], [0.0, np.nan])


def _check_identification_figure(fig, rec, fit, closed_loop_deg=None):
    ax = fig.axes
    assert len(ax) == 3
    assert [a.get_ylabel() for a in ax] == ["angle [deg]", "error [deg]", "command u [deg]"]
    assert ax[2].get_xlabel() == "time [s]"
    # top: the measured angle and the model simulated from the measured command (+ re-run)
    lines = ax[0].get_lines()
    assert len(lines) == (2 if closed_loop_deg is None else 3)
    for line in lines:
        np.testing.assert_array_equal(line.get_xdata(), rec.t)
    np.testing.assert_array_equal(lines[0].get_ydata(), rec.angle_deg)
    np.testing.assert_array_equal(lines[1].get_ydata(), fit.simulated_deg)
    if closed_loop_deg is not None:
        np.testing.assert_array_equal(lines[2].get_ydata(), closed_loop_deg)
    # the 0 / +5 deg steps are within the visible range
    lo, hi = ax[0].get_ylim()
    assert lo <= rec.angle_deg.min() and hi >= rec.angle_deg.max() and hi - lo < 10
    # middle: the residual, whose RMS is the fit's
    r = ax[1].get_lines()[0].get_ydata()
    assert np.sqrt(np.mean(r**2)) == pytest.approx(fit.rms_error_deg, rel=1e-9)
    # bottom: the command as recorded
    np.testing.assert_array_equal(ax[2].get_lines()[0].get_ydata(), rec.command_deg)


def test_plot(rec, fit, tmp_path):
    out = tmp_path / "ident.png"
    fig = plot_identification(rec, fit, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    _check_identification_figure(fig, rec, fit)


def test_firmware_closed_loop_rerun_on_the_model(rec, fit):
    # independent of the open-loop fit: only the reference schedule and the initial
    # integrator come from the recording; the model must reproduce the closed loop
    from steadyaim.control.identify import bench_reference, simulate_bench_closed_loop

    ref = bench_reference(rec.t)
    assert ref[0] == 5.0 and ref[200] == 0.0 and ref[400] == 5.0
    cl = simulate_bench_closed_loop(fit.model, ref,
                                    integrator0=rec.integrator[0] - (ref[0] - rec.angle_deg[0]),
                                    angle0_deg=rec.angle_deg[0])
    err = cl["angle_deg"] - rec.angle_deg
    # the closed loop re-run adds no fitted parameter, so its error is the open-loop model
    # error passed through the loop: of the same order (below twice) the open-loop RMS
    assert np.sqrt(np.mean(err**2)) < 2 * fit.rms_error_deg
    # and a clearly wrong model does not (the check has teeth)
    slow = BenchPlantModel(fit.model.gain, fit.model.omega_n / 3, fit.model.zeta,
                           fit.model.delay_s, fit.model.command_offset_deg, fit.model.dt)
    bad = simulate_bench_closed_loop(slow, ref, integrator0=rec.integrator[0] - 5.0)
    assert np.sqrt(np.mean((bad["angle_deg"] - rec.angle_deg) ** 2)) > 0.1


def test_bench_report_cli(rec, fit, tmp_path, capsys, saved_figures):
    import json

    from steadyaim.cli import main

    assert main(["bench", str(DATA), "--out", str(tmp_path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    # the command reports the fit of the recording, and the closed-loop re-run's error is
    # of the order of the open-loop one (see test_firmware_closed_loop_rerun_on_the_model)
    assert rep["rms_error_deg"] == pytest.approx(fit.rms_error_deg, rel=1e-9)
    assert rep["closed_loop_rms_error_deg"] < 2 * fit.rms_error_deg
    assert (tmp_path / "bench_identification.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fig = saved_figures["bench_identification.png"]
    cl = fig.axes[0].get_lines()[2].get_ydata()
    err = cl - rec.angle_deg
    assert np.sqrt(np.mean(err**2)) == pytest.approx(rep["closed_loop_rms_error_deg"], rel=1e-9)
    _check_identification_figure(fig, rec, fit, closed_loop_deg=cl)
