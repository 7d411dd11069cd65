"""``steadyaim reproduce``: Table 2 outputs, definitions, pointing errors, CLI."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from steadyaim.analysis.reproduce import (
    COLUMNS,
    PAPER_IDEAL,
    PAPER_TABLE2,
    boresight_geo,
    commanded_angles,
    pointing_errors,
    run_reproduction,
    table2_run,
)
from steadyaim.cli import main
from steadyaim.report.reproduce import write_outputs
from steadyaim.sim import preset_scenario, simulate_flight

KEYS = ("paper", "single_run", "mc_mean", "mc_std", "ideal")
# the paper's Table 1, Table 2 and Sec. IV.A sentences, verbatim (PROVENANCE.md there)
EXCERPT = Path(__file__).parent / "data" / "paper" / "excerpt.txt"


def _section(text: str, head: str) -> str:
    return text.split(f"## {head}")[1].split("\n## ")[0]


def _printed():
    """Parse the printed tables: Table 2 per column, the ideal compensations, Table 1."""
    text = EXCERPT.read_text(encoding="utf-8")
    t2 = _section(text, "Table 2").splitlines()
    header = next(ln for ln in t2 if ln.startswith("Status")).split("\t")[1:]
    cols = [("before" if c.lower().startswith("before") else "after")
            + ("_weak" if "weak" in c.lower() else "_strong") for c in header]
    table2 = {c: {} for c in cols}
    seen = set()
    for ln in t2:
        cells = ln.split("\t")
        if cells[0] not in ("Azimuth", "Pitch"):
            continue
        ang = cells[0].lower()
        # each angle has two rows: the compensation (degrees) first, then its deviation
        key = f"{ang}_dev" if ang in seen else ang
        seen.add(ang)
        for c, v in zip(cols, cells[1:], strict=True):
            table2[c][key] = float(v.rstrip("°"))
    sec = _section(text, "Sec. IV.A").splitlines()[1:]
    triple = r"\((\d+(?:\.\d+)?)°, (\d+(?:\.\d+)?)°, (\d+(?:\.\d+)?)°\)"
    true_, weak_dev = (tuple(map(float, m)) for m in re.findall(triple, sec[0]))
    (strong_dev,) = (tuple(map(float, m)) for m in re.findall(triple, sec[3]))
    (x0_weak,) = (tuple(map(float, m)) for m in re.findall(triple, sec[1]))
    (x0_strong,) = (tuple(map(float, m)) for m in re.findall(triple, sec[4]))
    pair = r"(\d+(?:\.\d+)?)° and (\d+(?:\.\d+)?)°"
    ideal = {
        # the extraction lost the weak-wind "before" numbers ("should be around and,"):
        # they are the attitude deviation the same sentence prints, true minus disturbed
        "before_weak": (abs(true_[0] - weak_dev[0]), abs(true_[1] - weak_dev[1])),
        "after_weak": tuple(map(float, re.findall(pair, sec[2])[0])),
        "before_strong": tuple(map(float, re.findall(pair, sec[3])[0])),
        "after_strong": tuple(map(float, re.findall(pair, sec[5])[0])),
    }
    t1 = dict(ln.split("\t", 1) for ln in _section(text, "Table 1").splitlines() if "\t" in ln)
    return {"table2": table2, "ideal": ideal, "table1": t1, "true": true_,
            "strong_dev": strong_dev, "x0": {"weak": x0_weak, "strong": x0_strong}}


PRINTED = _printed()


@pytest.fixture(scope="module")
def rep():
    return run_reproduction(runs=4, seed=11)


def test_table2_has_every_key(rep):
    assert set(rep.table2) == set(COLUMNS)
    for col in COLUMNS:
        for ang in ("azimuth", "pitch"):
            for key in KEYS:
                assert key in rep.table2[col][ang], (col, ang, key)
                assert math.isfinite(rep.table2[col][ang][key])
            # the "paper" column of the output is the paper's printed Table 2
            assert rep.table2[col][ang]["paper"] == PRINTED["table2"][col][ang]
            assert rep.table2[col][f"{ang}_deviation"]["paper"] == (
                PRINTED["table2"][col][f"{ang}_dev"])
            dev = rep.table2[col][f"{ang}_deviation"]
            assert set(KEYS) <= set(dev)


def test_table2_files(rep, tmp_path):
    written = write_outputs(rep, tmp_path, figures=False)
    data = json.loads((tmp_path / "table2.json").read_text())
    assert data["table2"] == json.loads(json.dumps(rep.table2))
    with open(tmp_path / "table2.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 * 2 * 2  # columns x angles x (compensation, deviation)
    assert set(KEYS) <= set(rows[0])
    comp = [r for r in rows if r["quantity"] == "compensation_deg"]
    assert {(r["column"], r["angle"]) for r in comp} == {
        (c, a) for c in COLUMNS for a in ("azimuth", "pitch")}
    report = (tmp_path / "report.md").read_text()
    for phrase in ("error compensation", "initial estimate minus its final optimal estimate",
                   "near zero", "differ", "Pointing error", "noise floor"):
        assert phrase.lower() in report.lower(), phrase
    assert "report.md" in written["files"]


def test_paper_constants_are_the_printed_tables():
    assert set(PRINTED["table2"]) == set(COLUMNS)
    assert PAPER_TABLE2 == PRINTED["table2"]
    assert {c: tuple(v) for c, v in PAPER_IDEAL.items()} == PRINTED["ideal"]
    # the strong-wind sentence's own deviation agrees with its "4° and 6°"
    dev = PRINTED["strong_dev"]
    assert PRINTED["ideal"]["before_strong"] == (abs(PRINTED["true"][0] - dev[0]),
                                                 abs(PRINTED["true"][1] - dev[1]))


@pytest.mark.parametrize("wind", ["weak", "strong"])
def test_scenario_presets_are_the_papers_table1(wind):
    s = preset_scenario(wind)
    t1 = PRINTED["table1"]
    assert t1["Time"] == "60 s" and s.duration == 60.0
    assert t1["The true value of the turntable coordinates"] == "(120°, 60°, 80°)"
    np.testing.assert_allclose(np.degrees(s.attitude), PRINTED["true"], atol=1e-12)
    np.testing.assert_allclose(np.degrees([s.target_azimuth, s.target_pitch]),
                               PRINTED["true"][:2], atol=1e-12)
    np.testing.assert_allclose(np.degrees(s.initial_estimate), PRINTED["x0"][wind], atol=1e-12)
    if wind == "weak":  # Table 1 prints the weak-wind case
        x0 = tuple(float(v) for v in re.findall(r"[\d.]+", t1[
            "Initial estimate of turntable coordinates"]))
        assert x0 == PRINTED["x0"]["weak"]
    assert t1["Initial value of error covariance"] == "$P = 1$" and s.kalman_P0 == 1.0
    assert t1["The process variance"] == "$Q = 1e - 4$" and s.kalman_Q == 1e-4
    assert t1["Measurement variance"] == "$R = 0.09$" and s.kalman_R == 0.09
    assert t1["Standard deviation of attitude Angle error"] == "0.3°"
    assert math.degrees(s.ins_error_std) == pytest.approx(0.3)
    assert t1["Standard deviation of attitude Angle"] == "(0.01°, 0.01°, 0.01°)"
    np.testing.assert_allclose(np.degrees(s.ins_noise_std), 0.01)


def _scalar_kalman(z, x0, p0, q, r):
    """Eqs. 24-30 for one angle, written out: predict x⁻ = x, P⁻ = P + Q, then update."""
    x, P = float(x0), float(p0)
    for zk in z:
        Pm = P + q
        K = Pm / (Pm + r)
        x, P = x + K * (zk - x), (1.0 - K) * Pm
    return x, P


def test_definitions_on_one_flight():
    """compensation = x0 − x_N of the paper filter; ideal = x0 − target; P_N = final P."""
    f = simulate_flight(preset_scenario("weak"), seed=5)
    tr = table2_run(f)
    z = tr.z["after"]
    Q, R = 1e-4, 0.09
    for kind in ("before", "after"):
        for j in range(2):  # an independent scalar filter per angle (not filter_angles)
            xN, PN = _scalar_kalman(tr.z[kind][:, j], tr.x0[kind][j], 1.0, Q, R)
            assert tr.compensation[kind][j] == pytest.approx(tr.x0[kind][j] - xN, abs=1e-9)
            assert tr.deviation[kind][j] == pytest.approx(PN, rel=1e-12)
    # Sec. IV.A: "the error compensation ... should be 0.2° and 0.1° under ideal conditions"
    np.testing.assert_allclose(tr.ideal["after"], PRINTED["ideal"]["after_weak"], atol=1e-9)
    # the final estimate is off the target by what the steady-state gain leaves of the
    # observation noise: an exponential average of gain K has σ_z·sqrt(K / (2 − K))
    Pss = (-Q + math.sqrt(Q * Q + 4 * Q * R)) / 2
    K = (Pss + Q) / (Pss + Q + R)
    err = tr.est["after"][-1] - np.asarray(tr.target)
    sigma = (z - np.asarray(tr.target)).std(axis=0) * math.sqrt(K / (2 - K))
    assert np.all(np.abs(err) < 4 * sigma), (err, sigma)
    # steady state of Table 1's filter: P = (-Q + sqrt(Q² + 4QR)) / 2
    Q, R = 1e-4, 0.09
    np.testing.assert_allclose(tr.deviation["after"], (-Q + math.sqrt(Q * Q + 4 * Q * R)) / 2,
                               rtol=1e-3)
    # before: the filter starts at the first INS observation; ideal ≈ the wind deviation
    np.testing.assert_allclose(tr.x0["before"], np.degrees(f.attitude_ins[f.window_start, :2]))
    # after the transformation the observed boresight is on the target up to the INS error
    assert np.abs(z.mean(axis=0) - [120.0, 60.0]).max() < 0.05


def test_after_column_converges_and_before_does_not_compensate(rep):
    for w in ("weak", "strong"):
        # Sec. IV.A's printed ideal compensation (0.2°, 0.1° weak; 0.5°, 0.4° strong)
        x0 = PRINTED["ideal"][f"after_{w}"]
        for j, ang in enumerate(("azimuth", "pitch")):
            after = rep.table2[f"after_{w}"][ang]
            assert after["ideal"] == pytest.approx(x0[j])
            # compensation = ideal − final estimation error; that error has σ ≈ 0.039°
            # (σ_z = 0.3° through the steady-state gain, see test_definitions_on_one_flight),
            # so the mean of the 4 runs is within 0.1° of the ideal at > 5σ
            assert abs(after["mc_mean"] - x0[j]) < 0.1
            before = rep.table2[f"before_{w}"][ang]
            # the ideal is the wind deviation (about 2-6°); the filter's is not
            assert abs(before["ideal"]) > 1.0
            assert abs(before["mc_mean"]) < abs(before["ideal"]) / 2


def test_pointing_errors_order_of_pipelines():
    s = preset_scenario("strong")
    f = simulate_flight(s, seed=2, duration=10.0)
    static = simulate_flight(s.replace(turbulence=False, gust_amplitude=(0.0, 0.0, 0.0)), seed=2,
                             duration=10.0)
    pe = pointing_errors(f, static_flight=static)
    rms = {k: float(np.sqrt(np.mean(v**2))) for k, v in pe.items()}
    # eq. 14 taken literally with aerospace angles misses by ~150° at (120°, 60°, 80°)
    assert math.degrees(rms["paper"]) > 100
    assert rms["cv"] < rms["raw"] < rms["body_fixed"]
    assert rms["cv"] < rms["paper_zxy"]
    assert rms["noise_floor"] <= rms["cv"] * 1.05


def test_boresight_of_true_attitude_command_is_the_target():
    f = simulate_flight(preset_scenario("weak"), seed=0, duration=1.0)
    cmd = commanded_angles(f, attitude=f.attitude_true)
    b = boresight_geo(f, cmd)
    from steadyaim.geometry.aiming import los_vector

    np.testing.assert_allclose(b, np.broadcast_to(los_vector(f.target_azimuth, f.target_pitch),
                                                  b.shape), atol=1e-12)


def test_same_seed_same_reproduction():
    a = run_reproduction(runs=2, seed=3, winds=("weak",))
    b = run_reproduction(runs=2, seed=3, winds=("weak",))
    assert a.table2 == b.table2 and a.pointing == b.pointing


def test_bad_arguments():
    with pytest.raises(ValueError, match="runs"):
        run_reproduction(runs=1)
    with pytest.raises(ValueError, match="seed"):
        run_reproduction(runs=2, seed=-1)


def _check_paper_figure(fig, wind, kind, ang, what, t2):
    """One of Figs. 2-17 against the paper's setup and the run's own Table 2 numbers."""
    j = 0 if ang == "azimuth" else 1
    col = f"{kind}_{wind}"
    if what == "estimate":
        (ax,) = fig.axes
        assert ax.get_ylabel() == f"{ang} (deg)"
        assert ax.get_xlabel() == "time in the aiming window (s)"
        obs, est, truth, start = ax.get_lines()
        t = est.get_xdata()
        # Table 1: a 60 s window (100 Hz here), from its start
        assert t[0] == 0.0 and 59.0 < t[-1] <= 60.0
        np.testing.assert_array_equal(obs.get_xdata(), t)
        # the true line of sight of Table 1 as a horizontal line
        np.testing.assert_allclose(truth.get_ydata(), [PRINTED["true"][j]] * 2, atol=1e-12)
        x0 = est.get_ydata()[0] if kind == "before" else PRINTED["x0"][wind][j]
        assert start.get_ydata()[0] == pytest.approx(x0, abs=1e-9)
        # the estimate ends where the reported compensation x̂0 − x̂N says
        assert est.get_ydata()[-1] == pytest.approx(
            start.get_ydata()[0] - t2[col][ang]["single_run"], abs=1e-9)
        lo, hi = ax.get_ylim()
        assert lo <= min(PRINTED["true"][j], x0) and hi >= max(PRINTED["true"][j], x0)
    else:
        ax, ax2 = fig.axes
        assert ax.get_ylabel() == "P (deg²)" and ax.get_yscale() == "log"
        assert ax2.get_ylabel() == "deviation (deg)"
        assert ax2.get_xlabel() == "time in the aiming window (s)"
        P, paper = ax.get_lines()
        # P after the first sample: Table 1's P0 = 1, Q = 1e-4 predicted, then updated with
        # R = 0.09: (P0 + Q) R / (P0 + Q + R); it ends at the reported P_N
        assert P.get_ydata()[0] == pytest.approx((1 + 1e-4) * 0.09 / (1 + 1e-4 + 0.09))
        assert P.get_ydata()[-1] == pytest.approx(t2[col][f"{ang}_deviation"]["single_run"])
        np.testing.assert_allclose(paper.get_ydata(), [PRINTED["table2"][col][f"{ang}_dev"]] * 2)


def test_cli_reproduce_json_and_figures(tmp_path, capsys, saved_figures):
    from steadyaim.report.sim_figures import FIGURES

    out = tmp_path / "rep"
    assert main(["reproduce", "--runs", "2", "--seed", "1", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for col in COLUMNS:
        for key in KEYS:
            assert key in data["table2"][col]["azimuth"]
    for n in range(2, 18):
        (f,) = out.glob(f"fig{n:02d}_*.png")
        wind, kind, ang, what = FIGURES[n]
        assert f.name == f"fig{n:02d}_{wind}_{kind}_{ang}_{what}.png"
        _check_paper_figure(saved_figures[f.name], wind, kind, ang, what, data["table2"])
    assert (out / "pointing_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # pointing figure: bars of the Monte-Carlo statistics (as in the JSON), then per wind
    # the single run's error over time, one log-scale line per pipeline, in mrad
    fig = saved_figures["pointing_error.png"]
    bars, *runs = fig.axes
    assert [w for w in data["pointing"]] == ["weak", "strong"] and len(runs) == 2
    assert bars.get_ylabel() == "pointing error (mrad)" and bars.get_yscale() == "log"
    names = [tk.get_text() for tk in bars.get_xticklabels()]
    assert set(names) <= set(data["pointing"]["weak"]) and "cv" in names
    heights = sorted(round(r.get_height(), 9) for r in bars.patches)
    expect = sorted(round(data["pointing"][w][n][stat]["mean_mrad"], 9)
                    for w in ("weak", "strong") for n in names for stat in ("rms", "p95", "max"))
    assert heights == expect
    for ax, w in zip(runs, ("weak", "strong")):
        assert ax.get_ylabel() == "pointing error (mrad)" and ax.get_xlabel() == "time (s)"
        lines = {ln.get_label(): ln.get_ydata() for ln in ax.get_lines()}
        assert set(lines) == set(names)
        for n, y in lines.items():
            rms = float(np.sqrt(np.mean(np.asarray(y) ** 2)))
            assert rms == pytest.approx(data["pointing"][w][n]["rms"]["single_run_mrad"],
                                        rel=1e-3)
    assert (out / "table2.csv").exists() and (out / "report.md").exists()


def test_cli_reproduce_text_and_bad_runs(tmp_path, capsys):
    assert main(["reproduce", "--runs", "1", "--out", str(tmp_path)]) == 2
    assert "--runs" in capsys.readouterr().err
    assert main(["reproduce", "--runs", "2", "--no-figures", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "Error compensation" in text and "Pointing error" in text
    assert not list(tmp_path.glob("*.png"))


def test_cli_simulate(tmp_path, capsys):
    assert main(["simulate", "weak", "--duration", "2", "--json", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["scenario"] == "weak" and data["samples"] == 1700
    assert set(data["pointing_rms_mrad"]) >= {"raw", "paper", "cv"}
    rows = np.loadtxt(tmp_path / "flight.csv", delimiter=",", skiprows=1)
    assert rows.shape == (1700, 16)
    np.testing.assert_allclose(rows[0, 1:4], [120, 60, 80], atol=1e-6)


def test_figures_on_a_local_cluster_equal_the_serial_ones(rep, tmp_path):
    """write_outputs on a real 2-process LocalCluster (the session `reproduce --scheduler
    local` holds for its simulation) writes byte-identical PNGs, listed in the same order."""
    from steadyaim.analysis._dask import scheduler_session

    serial = write_outputs(rep, tmp_path / "none")
    with scheduler_session("local", 2) as client:
        assert type(client).__name__ == "Client"
        par = write_outputs(rep, tmp_path / "local", scheduler=client)
        # the session's client can run more work after the figures (it is still open)
        assert client.submit(sum, [1, 2]).result() == 3
    assert client.status == "closed"
    assert par["files"] == serial["files"] and len(serial["files"]) == 4 + 19
    for f in serial["files"]:
        assert (tmp_path / "local" / f).read_bytes() == (tmp_path / "none" / f).read_bytes(), f


def test_cli_reproduce_on_a_local_cluster_equals_serial(tmp_path):
    """`steadyaim reproduce --scheduler local` as a user runs it (a fresh process, its own
    LocalCluster for the flights and then the figures) gives the serial run's Table 2,
    pointing statistics and byte-identical PNGs."""
    import subprocess
    import sys

    out = {}
    for sched in ("none", "local"):
        r = subprocess.run([sys.executable, "-m", "steadyaim", "reproduce", "--runs", "2",
                            "--seed", "3", "--out", str(tmp_path / sched), "--scheduler", sched,
                            "--json"], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        out[sched] = json.loads(r.stdout)
    a, b = out["none"], out["local"]
    assert a["table2"] == b["table2"] and a["pointing"] == b["pointing"]
    assert a["files"] == b["files"] and sum(f.endswith(".png") for f in a["files"]) == 19
    for f in a["files"]:
        assert (tmp_path / "none" / f).read_bytes() == (tmp_path / "local" / f).read_bytes(), f
