"""BROAD scoring (steadyaim.ahrs.broad) against BROAD's own published results, and the
filters' BROAD scores as regression bounds beside VQF measured in the same run."""

from __future__ import annotations

import json

import numpy as np
import pytest

import steadyaim.ahrs as ahrs
from steadyaim.io.imu import load_broad

TRIALS = (
    "02_undisturbed_slow_rotation_B",
    "07_undisturbed_fast_rotation_B",
    "16_undisturbed_fast_translation_B",
    "25_disturbed_tapping_B",
)
METRICS = ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg")


@pytest.fixture(scope="module")
def trials(request):
    from conftest import DATA

    return {n: load_broad(DATA / "broad" / f"{n}.hdf5") for n in TRIALS}


@pytest.fixture(scope="module")
def published():
    from conftest import DATA

    return json.loads((DATA / "broad" / "published_results.json").read_text())


def test_error_angles_closed_form():
    # an error of 10° about global z is pure heading; 10° about x pure inclination
    a = np.deg2rad(10.0)
    qz = np.array([[np.cos(a / 2), 0, 0, np.sin(a / 2)]])
    qx = np.array([[np.cos(a / 2), np.sin(a / 2), 0, 0]])
    one = np.array([[1.0, 0, 0, 0]])
    for q, head, incl in ((qz, 10.0, 0.0), (qx, 0.0, 10.0)):
        t, h, i = ahrs.error_angles(ahrs.error_quaternion(q, one))
        assert np.rad2deg(t[0]) == pytest.approx(10.0)
        assert np.rad2deg(h[0]) == pytest.approx(head, abs=1e-9)
        assert np.rad2deg(i[0]) == pytest.approx(incl, abs=1e-9)
    # the error is taken in the global frame: q_est = q_err ⊗ q_ref for any q_ref
    rng = np.random.default_rng(3)
    q_ref = rng.normal(size=(50, 4))
    q_ref /= np.linalg.norm(q_ref, axis=1, keepdims=True)
    from steadyaim.geometry.rotations import quat_multiply as _qmul

    q_est = _qmul(np.broadcast_to(qz[0], q_ref.shape), q_ref)
    r = ahrs.broad_rmse(q_est, q_ref, np.ones(50, bool))
    assert r["heading_rmse_deg"] == pytest.approx(10.0)
    assert r["inclination_rmse_deg"] == pytest.approx(0.0, abs=1e-6)


def test_rmse_skips_nan_reference_and_unscored_samples():
    q = np.tile([1.0, 0, 0, 0], (4, 1))
    ref = q.copy()
    ref[1] = np.nan
    a = np.deg2rad(4.0)
    ref[2] = [np.cos(a / 2), np.sin(a / 2), 0, 0]
    ref[3] = [0.0, 1.0, 0, 0]  # 180°, but not scored
    r = ahrs.broad_rmse(q, ref, np.array([True, True, True, False]))
    assert r["total_rmse_deg"] == pytest.approx(np.sqrt((0 + 16.0) / 2))
    with pytest.raises(ValueError, match="boolean"):
        ahrs.broad_rmse(q, ref, np.ones(4))


@pytest.mark.parametrize("method", ["madgwick", "mahony"])
def test_reproduces_broads_published_results(trials, published, method):
    """BROAD's own runs (float32 C++ code, their TAGP gains, started from their
    ``quatFromAccMag`` of the first sample) against ours (float64, same equations,
    same start through ``broad_start_quaternion``, same ENU rotation). Measured
    agreement over the 4 trials x 3 metrics: Madgwick within 1.5e-4 deg (largest:
    trial 16 heading), Mahony within 0.9e-4 deg (trial 25 heading); the rest is
    float32 vs float64. Tolerance 3e-4 deg, twice the largest."""
    pub = published[method]
    for name, t in trials.items():
        q0 = ahrs.broad_start_quaternion(t.acc[0], t.mag[0])
        q = ahrs.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, method=method, q0=q0,
                          **pub["params"])
        got = ahrs.broad_rmse(q, t.opt_quat, t.movement)
        for m in METRICS:
            assert got[m] == pytest.approx(pub["trials"][name][m], abs=3e-4), (name, m)


def test_mahony_needs_broads_start(trials, published):
    """Why the start matters: from the first sample's true orientation (our default)
    Mahony's integral term carries the different start for minutes, and the totals
    differ from BROAD's published ones by 0.9-3.6 % (measured), far beyond the
    tolerance above; Madgwick forgets it before the scored movement begins."""
    pub = published["mahony"]
    rel = []
    for name, t in trials.items():
        q = ahrs.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, method="mahony",
                          **pub["params"])
        want = pub["trials"][name]["total_rmse_deg"]
        rel.append(abs(ahrs.broad_rmse(q, t.opt_quat, t.movement)["total_rmse_deg"] - want)
                   / want)
    assert max(rel) > 0.01, rel


def test_broad_start_quaternion_closed_form():
    """A level sensor at heading psi (North-West-Up, the filters' frame): BROAD's start is
    the heading 180 deg - psi (ENU: the sensor's orientation is +90 deg + psi about z, the
    start 270 deg - psi); the two agree at psi = +-90 deg only."""
    from steadyaim.geometry.rotations import quat_multiply as _qmul

    def rz(deg):
        a = np.deg2rad(deg) / 2
        return np.array([np.cos(a), 0.0, 0.0, np.sin(a)])

    field_enu = np.array([0.0, 20.0, -40.0])  # North and down, µT
    for psi in (-170.0, -90.0, -30.0, 0.0, 45.0, 90.0, 135.0):
        q = rz(90.0 + psi)  # q_enu_from_sensor
        qc = q * np.array([1, -1, -1, -1])

        def to_sensor(v, q=q, qc=qc):
            return _qmul(_qmul(qc[None], np.r_[0.0, v][None]), q[None])[0, 1:]

        acc, mag = to_sensor(np.array([0, 0, 9.81])), to_sensor(field_enu)
        assert abs(ahrs.quat_from_acc_mag(acc, mag) @ q) == pytest.approx(1.0, abs=1e-12)
        start = ahrs.broad_start_quaternion(acc, mag)
        assert abs(start @ rz(270.0 - psi)) == pytest.approx(1.0, abs=1e-12), psi
    with pytest.raises(ValueError, match="shape"):
        ahrs.broad_start_quaternion(np.ones(4), np.ones(3))


def test_load_broad_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_broad(tmp_path / "nope.hdf5")
    p = tmp_path / "x.hdf5"
    p.write_bytes(b"not hdf5")
    with pytest.raises(ValueError, match="x.hdf5"):
        load_broad(p)
    import h5py

    with h5py.File(tmp_path / "y.hdf5", "w") as f:
        f["imu_gyr"] = np.zeros((3, 3))
    with pytest.raises(ValueError, match="missing imu_acc"):
        load_broad(tmp_path / "y.hdf5")


def _scores(trials, fn):
    out = []
    for t in trials.values():
        r = ahrs.broad_rmse(fn(t), t.opt_quat, t.movement)
        out.append([r["total_rmse_deg"], r["inclination_rmse_deg"]])
    return np.array(out)


def test_mekf_against_vqf_on_broad(trials):
    """9D, default parameters for every trial. VQF (defaults, online) is run here as
    the oracle. Measured (issue 26's defaults, on these four trials): MEKF mean total
    1.333°, inclination 0.574°; VQF 1.374° and 0.593°. Bounds: inclination at or below VQF's;
    total at most 1 % above VQF's (ours is 1.7 % below)."""
    import vqf  # the `test` extra

    ours = _scores(trials, lambda t: ahrs.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz))
    theirs = _scores(
        trials, lambda t: vqf.VQF(1.0 / t.rate_hz).updateBatch(t.gyr, t.acc, t.mag)["quat9D"])
    mo, mt = ours.mean(axis=0), theirs.mean(axis=0)
    assert mo[1] <= mt[1], (mo, mt)
    assert mo[0] <= 1.01 * mt[0], (mo, mt)
    # per trial: never far from VQF (regression bound: 30 % above VQF on any trial)
    assert np.all(ours[:, 0] <= 1.3 * theirs[:, 0]), (ours, theirs)
    # and far better than the published baselines' best common gains on these trials
    assert mo[0] < 0.5 * np.mean([1.497, 4.996, 4.825, 3.916])  # Madgwick, BROAD's TAGP


def test_mekf_offline_and_6d_on_broad(trials):
    """Regression bounds (measured before issue 26: offline mean total 1.011°, below VQF
    offline's 1.136°, now 0.880°; 6D inclination 0.580°, now about 0.574°,
    same as 9D because the magnetometer never touches the inclination). Margin 5 %;
    and the offline total at or below VQF's offline variant, run here."""
    off = _scores(trials, lambda t: ahrs.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz,
                                                  method="mekf_offline"))
    assert off[:, 0].mean() <= 1.05 * 1.011
    import vqf

    voff = _scores(trials, lambda t: vqf.offlineVQF(t.gyr, t.acc, t.mag, 1.0 / t.rate_hz,
                                                    None)["quat9D"])
    assert off[:, 0].mean() <= voff[:, 0].mean()
    six = []
    nine = []
    for t in trials.values():
        r6 = ahrs.run(t.gyr, t.acc, None, rate_hz=t.rate_hz)
        assert r6.heading_free
        six.append(ahrs.broad_rmse(r6.q, t.opt_quat, t.movement,
                                   heading_free=True)["inclination_rmse_deg"])
        q9 = ahrs.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz)
        nine.append(ahrs.broad_rmse(q9, t.opt_quat, t.movement)["inclination_rmse_deg"])
    assert np.mean(six) <= 1.05 * 0.580
    assert np.mean(six) == pytest.approx(np.mean(nine), rel=0.05)


def test_load_broad_mat_matches_hdf5(trials, tmp_path):
    """BROAD ships each trial as .mat too (data_mat/): the same fields, read by scipy."""
    import scipy.io as spio

    t = trials["25_disturbed_tapping_B"]
    spio.savemat(tmp_path / "25.mat", {
        "imu_gyr": t.gyr, "imu_acc": t.acc, "imu_mag": t.mag, "opt_quat": t.opt_quat,
        "movement": t.movement.reshape(-1, 1), "sampling_rate": t.rate_hz})
    m = load_broad(tmp_path / "25.mat")
    assert m.rate_hz == t.rate_hz and np.array_equal(m.movement, t.movement)
    for k in ("gyr", "acc", "mag"):
        assert np.array_equal(getattr(m, k), getattr(t, k))
    assert np.array_equal(m.opt_quat, t.opt_quat, equal_nan=True)
