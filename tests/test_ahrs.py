"""steadyaim.ahrs on synthetic motion with closed-form answers, batch == stepwise,
state restore, dropouts, disturbances and input errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import steadyaim.ahrs as ahrs
from steadyaim.io.imu import load_broad

RATE = 200.0
G = 9.81
# a field like Berlin's: 20 µT horizontal toward North, 45 µT down (ENU)
M_ENU = np.array([0.0, 20.0, -45.0])


def _wxyz(rot: Rotation) -> np.ndarray:
    x = rot.as_quat()
    return np.concatenate([x[..., 3:], x[..., :3]], axis=-1)


def _sensors(rot: Rotation, omega_body: np.ndarray, extra_acc=None, mag_enu=M_ENU):
    """Ideal gyro/acc/mag for the trajectory rot (q_enu_from_sensor per sample)."""
    n = len(rot)
    f_enu = np.tile([0.0, 0.0, G], (n, 1))
    if extra_acc is not None:
        f_enu = f_enu + extra_acc
    acc = rot.inv().apply(f_enu)
    mag = rot.inv().apply(np.tile(mag_enu, (n, 1)))
    return np.ascontiguousarray(omega_body, dtype=float), acc, mag


def _err_deg(q, q_true):
    r = ahrs.error_angles(ahrs.error_quaternion(q, q_true))
    return tuple(np.rad2deg(x) for x in r)


def _static(seconds=40.0, bias=(0.0, 0.0, 0.0)):
    n = int(seconds * RATE)
    rot = Rotation.from_euler("ZXY", [40, 15, -10], degrees=True)
    rots = Rotation.concatenate([rot] * n)
    gyr, acc, mag = _sensors(rots, np.tile(bias, (n, 1)))
    return gyr, acc, mag, _wxyz(rots)


@pytest.mark.parametrize("method", ["mekf", "madgwick", "mahony"])
def test_static_converges_to_the_true_attitude(method):
    gyr, acc, mag, q_true = _static()
    q = ahrs.estimate(gyr, acc, mag, rate_hz=RATE, method=method)
    tot, head, incl = _err_deg(q[-1:], q_true[-1:])
    assert tot[0] < 0.05
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


def test_static_bias_is_estimated_at_rest():
    b = np.deg2rad([0.3, -0.2, 0.4])
    gyr, acc, mag, q_true = _static(60.0, bias=b)
    f = ahrs.AhrsFilter(rate_hz=RATE)
    r = f.run(gyr, acc, mag)
    assert r.rest[-1] and not r.rest[0]
    np.testing.assert_allclose(f.bias, b, atol=np.deg2rad(0.005))
    tot, _, _ = _err_deg(r.q[-1:], q_true[-1:])
    assert tot[0] < 0.2


def _constant_rate(axis, w, seconds):
    """ω constant about a fixed sensor axis from identity: q(t) = exp(ω t / 2) exactly.
    A first sample at rest in the identity attitude starts the filters there."""
    n = int(seconds * RATE)
    t = np.arange(1, n + 1) / RATE
    rots = Rotation.from_rotvec(np.outer(w * t, axis))
    gyr = np.tile(np.multiply(axis, w), (n, 1))
    _, acc, mag = _sensors(rots, gyr)
    gyr = np.vstack([[0, 0, 0], gyr])
    acc = np.vstack([[0, 0, G], acc])
    mag = np.vstack([M_ENU, mag])
    return gyr, acc, mag, np.vstack([[1.0, 0, 0, 0], _wxyz(rots)])


@pytest.mark.parametrize("axis", [(0, 0, 1.0), (1.0, 0, 0)])
def test_constant_rate_rotation_closed_form(axis):
    gyr, acc, mag, q_true = _constant_rate(axis, np.deg2rad(90.0), 20.0)
    for m in (mag, None):
        q = ahrs.estimate(gyr, acc, m, rate_hz=RATE)
        tot, head, incl = _err_deg(q, q_true)
        assert incl.max() < 0.01, axis
        assert tot.max() < 0.05, (axis, m is None)


def _broad_slice(data_dir, n=6000):
    t = load_broad(data_dir / "broad" / "07_undisturbed_fast_rotation_B.hdf5")
    gyr, acc, mag = t.gyr[:n].copy(), t.acc[:n].copy(), t.mag[:n].copy()
    gyr[1000:1010] = np.nan  # dropouts of each kind
    acc[2000:2030] = np.nan
    mag[3000:3300] = np.nan
    return gyr, acc, mag, t.rate_hz


@pytest.mark.parametrize("method", ["mekf", "madgwick", "mahony"])
@pytest.mark.parametrize("with_mag", [True, False])
def test_batch_equals_stepwise_bit_for_bit(data_dir, method, with_mag):
    gyr, acc, mag, rate = _broad_slice(data_dir)
    m = mag if with_mag else None
    qb = ahrs.AhrsFilter(method, rate_hz=rate, use_mag=with_mag).run(gyr, acc, m).q
    f = ahrs.AhrsFilter(method, rate_hz=rate, use_mag=with_mag)
    qs = np.array([f.step(gyr[i], acc[i], None if m is None else m[i])
                   for i in range(len(gyr))])
    assert np.array_equal(qb, qs)
    assert np.all(np.isfinite(qb))
    # the fast path: same kernel, same numbers; it hands back its own read-only buffer
    u = ahrs.AhrsFilter(method, rate_hz=rate, use_mag=with_mag)
    qu = np.empty_like(qb)
    for i in range(len(gyr)):
        out = u.step_unchecked(gyr[i], acc[i], u.no_mag if m is None else m[i])
        qu[i] = out
    assert np.array_equal(qb, qu)
    assert not out.flags.writeable and out is u.step_unchecked(gyr[0], acc[0], u.no_mag)


@pytest.mark.parametrize("method", ["mekf", "madgwick", "mahony"])
def test_step_refuses_bad_samples_before_changing_state(method):
    gyr, acc, mag = np.array([0.1, -0.2, 0.3]), np.array([0.0, 0.0, G]), np.array([0, 20., -40])
    f = ahrs.AhrsFilter(method, rate_hz=RATE)
    f.step(gyr, acc, mag)
    before = f.state
    for bad, msg in ((np.ones(4), "shape"), (np.ones(2), "shape"),
                     (np.ones(6)[::2], "contiguous")):
        for args in ((bad, acc, mag), (gyr, bad, mag), (gyr, acc, bad)):
            with pytest.raises(ValueError, match=msg):
                f.step_unchecked(*args)
    for bad in (np.ones(3, np.float32), [0.1, -0.2, 0.3], None):
        with pytest.raises(TypeError):
            f.step_unchecked(bad, acc, mag)
    assert np.array_equal(f.state.vector, before.vector)
    # the checked step converts what it can (lists, float32, strided) and gives the same
    ref = ahrs.AhrsFilter(method, rate_hz=RATE)
    ref.restore(before)
    q_ref = ref.step(gyr, acc, mag)
    acc_strided = np.repeat(acc, 2)[::2]  # same values, not contiguous
    assert not acc_strided.flags.c_contiguous
    q = f.step(list(gyr), acc_strided, tuple(mag))
    assert np.array_equal(q, q_ref)


@pytest.mark.parametrize("method", ["mekf", "madgwick", "mahony"])
def test_state_restore_continues_identically(data_dir, method):
    gyr, acc, mag, rate = _broad_slice(data_dir)
    f = ahrs.AhrsFilter(method, rate_hz=rate)
    f.run(gyr[:2500], acc[:2500], mag[:2500])
    snap = f.state
    q1 = f.run(gyr[2500:], acc[2500:], mag[2500:]).q
    f.run(gyr[:100], acc[:100], mag[:100])  # move on, then go back
    f.restore(snap)
    q2 = f.run(gyr[2500:], acc[2500:], mag[2500:]).q
    assert np.array_equal(q1, q2)
    g = ahrs.AhrsFilter(method, rate_hz=rate)
    g.restore(snap.copy())
    assert np.array_equal(g.run(gyr[2500:], acc[2500:], mag[2500:]).q, q1)
    other = "mahony" if method != "mahony" else "madgwick"
    with pytest.raises(ValueError, match="AhrsState"):
        ahrs.AhrsFilter(other, rate_hz=rate).restore(snap)


def test_gyro_dropout_in_constant_rotation_holds_the_rate():
    gyr, acc, mag, q_true = _constant_rate((0, 0, 1.0), np.deg2rad(60.0), 10.0)
    gyr[500:520] = np.nan
    q = ahrs.estimate(gyr, acc, mag, rate_hz=RATE)
    assert _err_deg(q, q_true)[0].max() < 0.05
    # Madgwick as published holds the attitude instead: the dropout costs 20 samples
    qm = ahrs.estimate(gyr, acc, mag, rate_hz=RATE, method="madgwick")
    assert _err_deg(qm[520:521], q_true[520:521])[0][0] > 5.0


def test_magnetic_disturbance_is_rejected_and_flagged():
    gyr, acc, mag, q_true = _static(40.0)
    dist = mag.copy()
    sl = slice(int(10 * RATE), int(25 * RATE))
    dist[sl] += np.array([30.0, -10.0, 5.0])  # a magnet next to the sensor
    r = ahrs.run(gyr, acc, dist, rate_hz=RATE)
    assert r.mag_disturbed[sl].mean() > 0.95 and not r.mag_disturbed[: sl.start].any()
    _, head, incl = _err_deg(r.q, q_true)
    assert head.max() < 0.1 and incl.max() < 0.05
    qm = ahrs.estimate(gyr, acc, dist, rate_hz=RATE, method="madgwick", beta=0.1)
    assert _err_deg(qm, q_true)[1][sl].max() > 10.0  # the baseline follows the magnet


def test_long_disturbance_is_adopted_as_the_new_field():
    gyr, acc, mag, q_true = _static(100.0)
    dist = mag.copy()
    dist[int(10 * RATE):] *= 1.5  # norm changes for good
    r = ahrs.run(gyr, acc, dist, rate_hz=RATE)
    assert r.mag_disturbed[int(15 * RATE)] and not r.mag_disturbed[-1]


def test_acceleration_disturbance_taps():
    gyr, acc, mag, q_true = _static(30.0)
    rng = np.random.default_rng(7)
    acc = acc.copy()
    for k in rng.integers(int(5 * RATE), int(25 * RATE), size=30):
        # a knock of ~3 g: the sensor is pushed and springs back (no net velocity)
        a = rng.normal(scale=30.0, size=3)
        acc[k:k + 2] += a
        acc[k + 2:k + 4] -= a
    r = ahrs.run(gyr, acc, mag, rate_hz=RATE)
    _, _, incl = _err_deg(r.q, q_true)
    assert incl.max() < 0.5
    qm = ahrs.estimate(gyr, acc, mag, rate_hz=RATE, method="madgwick", beta=0.1)
    assert _err_deg(qm, q_true)[2].max() > incl.max()


def test_missing_or_saturated_magnetometer_degrades_to_6d():
    gyr, acc, mag, q_true = _static(10.0)
    r = ahrs.run(gyr, acc, np.full_like(mag, np.nan), rate_hz=RATE)
    assert r.heading_free and any("6D" in w for w in r.warnings)
    assert _err_deg(r.q, q_true)[2].max() < 0.05  # the inclination is unaffected
    # a saturated sensor reads its limit on every axis: rejected from then on
    sat = np.where(mag > 0, 1.0, -1.0) * 4900.0
    sat[: int(RATE)] = mag[: int(RATE)]
    r = ahrs.run(gyr, acc, sat, rate_hz=RATE)
    assert r.mag_disturbed[int(2 * RATE):].all()
    assert _err_deg(r.q, q_true)[1].max() < 0.1


def test_input_errors_and_unit_checks():
    gyr, acc, mag, _ = _static(2.0)
    with pytest.raises(ValueError, match=r"acc must have shape \(N, 3\)"):
        ahrs.estimate(gyr, acc[:, :2], rate_hz=RATE)
    with pytest.raises(ValueError, match="mag has 10 samples"):
        ahrs.estimate(gyr, acc, mag[:10], rate_hz=RATE)
    with pytest.raises(ValueError, match="in g"):
        ahrs.estimate(gyr, acc / G, rate_hz=RATE)
    with pytest.raises(ValueError, match="rate_hz"):
        ahrs.estimate(gyr, acc, rate_hz=float("nan"))
    with pytest.raises(ValueError, match="rate_hz"):
        ahrs.estimate(gyr, acc, rate_hz=0)
    bad = gyr.copy()
    bad[3, 0] = np.inf
    with pytest.raises(ValueError, match="inf"):
        ahrs.estimate(bad, acc, rate_hz=RATE)
    with pytest.raises(ValueError, match="method"):
        ahrs.estimate(gyr, acc, rate_hz=RATE, method="kalman")
    with pytest.raises(ValueError, match="unknown parameter"):
        ahrs.estimate(gyr, acc, rate_hz=RATE, betta=0.1, method="madgwick")
    with pytest.raises(ValueError, match=">= 0"):
        ahrs.MekfParams(gyr_noise=-1.0)
    deg = np.tile(np.rad2deg([2.0, 1.0, 0.5]) * 20, (len(gyr), 1))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = ahrs.run(deg, acc, rate_hz=RATE)
    assert any("deg/s" in str(x.message) for x in w) and any("deg/s" in s for s in r.warnings)
    # slow motion in deg/s stays below any rad/s range: caught by gyro vs accelerometer
    gyr_r, acc_r, _, _ = _constant_rate((1.0, 0, 0), np.deg2rad(10.0), 30.0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = ahrs.run(np.rad2deg(gyr_r), acc_r, rate_hz=RATE)
        assert ahrs.run(gyr_r, acc_r, rate_hz=RATE).warnings == []
    assert len(w) == 1 and "deg/s" in str(w[0].message) and len(r.warnings) == 1
    f = ahrs.AhrsFilter(rate_hz=RATE)
    with pytest.raises(ValueError, match=r"gyr must have shape \(3,\)"):
        f.step([1.0, 2.0], [0, 0, G])


def test_agrees_with_vqf_on_other_recordings(data_dir):
    """Two recordings from other IMUs and labs (no reference): VQF 2.1 with its defaults
    is the oracle. Measured: inclination difference median 0.09° / 0.28°, max 0.42° /
    1.14°; heading difference 95th percentile 0.76° / 1.19°."""
    import scipy.io as sio
    import vqf

    d = np.load(data_dir / "imu_misc" / "vqf_imu_data.npz")
    m = sio.loadmat(data_dir / "imu_misc" / "ahrs_ExampleData.mat")
    recs = [
        (d["gyr"], d["acc"], d["mag"], float(d["sampling_rate"])),
        (np.deg2rad(m["Gyroscope"]), m["Accelerometer"] * 9.80665, m["Magnetometer"],
         1.0 / np.median(np.diff(m["time"].ravel()))),
    ]
    for gyr, acc, mag, rate in recs:
        gyr, acc, mag = (np.ascontiguousarray(x, dtype=float) for x in (gyr, acc, mag))
        q = ahrs.estimate(gyr, acc, mag, rate_hz=rate)
        qv = vqf.VQF(1.0 / rate).updateBatch(gyr, acc, mag)["quat9D"]
        _, head, incl = _err_deg(q, qv)
        assert np.median(incl) < 0.5 and incl.max() < 2.0
        assert np.percentile(head, 95) < 2.0


def _truth_from_rates(w, k):
    """(true rotations at the sample rate, the gyro's samples) of body rates ``w`` given at
    ``k`` times the sample rate: q integrated from the first attitude at the fine rate, the
    gyro the mean rate over each sample interval (the first sample: the first rate)."""
    n = len(w) // k
    r = Rotation.from_euler("ZXY", [40, 5, -5], degrees=True)
    rots = [r]
    for i in range(1, n * k):
        r = r * Rotation.from_rotvec(w[i] / (RATE * k))
        rots.append(r)
    rot = Rotation.concatenate(rots[::k])
    gyr = np.vstack([w[0], [w[i - k + 1:i + 1].mean(axis=0) for i in range(k, n * k, k)]])
    return rot, gyr


def _tumbling(seconds, rest_s=5.0, seed=3):
    """A sensor that rests for ``rest_s`` and then turns about all three axes (sums of
    sines, 30-80 °/s), level on average; ideal sensors, truth exact (q(t) integrated
    from the body rate at 8x the sample rate)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    k = 8
    t = np.arange(n * k) / (RATE * k)
    w = np.zeros((n * k, 3))
    ramp = np.clip((t - rest_s) / 2.0, 0.0, 1.0)
    for i in range(3):
        for f, a in zip(rng.uniform(0.05, 0.4, 3), np.deg2rad(rng.uniform(20, 50, 3))):
            w[:, i] += a * np.sin(2 * np.pi * f * (t - rest_s) + rng.uniform(0, 2 * np.pi))
    w *= ramp[:, None]
    rot, gyr = _truth_from_rates(w, k)
    _, acc, mag = _sensors(rot, gyr)
    return gyr, acc, mag, _wxyz(rot)


def test_attached_magnet_heading_stays_bounded_and_offset_is_learned():
    """A magnet fixed to the sensor (a constant offset in sensor coordinates, larger than
    the horizontal Earth field) from 15 s on, while the sensor tumbles. Truth is known:
    the heading error stays bounded while the field is disturbed, the offset estimate
    converges to the true offset (an oracle independent of the filter's heading), and
    without rejection the heading follows the magnet far away. Batch == step() here too
    (the disturbance and offset branches run)."""
    gyr, acc, mag, q_true = _tumbling(90.0)
    off = np.array([25.0, -18.0, 12.0])
    start = int(15 * RATE)
    dist = mag.copy()
    dist[start:] += off
    f = ahrs.AhrsFilter(rate_hz=RATE)
    r = f.run(gyr, acc, dist)
    _, head, incl = _err_deg(r.q, q_true)
    assert head.max() < 2.0 and incl.max() < 0.5, (head.max(), incl.max())
    from steadyaim.estimation.ahrs import _mekf

    b = f.state.vector[_mekf.S_HIB:_mekf.S_HIB + 3]
    np.testing.assert_allclose(b, off, atol=0.5)
    assert r.mag_disturbed[start + int(RATE):start + int(3 * RATE)].mean() > 0.9
    assert r.mag_used[-int(10 * RATE):].mean() > 0.9  # the corrected field is used again
    # without the offset estimate, the gyro keeps the heading: norm and dip reject most
    # samples, the heading test (the smoother's default) the ones that pass by chance
    r0 = ahrs.run(gyr, acc, dist, rate_hz=RATE, mag_offset_tau=0.0,
                  mag_heading_th=np.deg2rad(10.0))
    assert _err_deg(r0.q, q_true)[1].max() < 2.0
    assert r0.mag_disturbed[start + int(RATE):].mean() > 0.9
    # no rejection at all: the magnet drags the heading
    naive = ahrs.run(gyr, acc, dist, rate_hz=RATE, mag_offset_tau=0.0, mag_norm_th=1e3,
                     mag_dip_th=1e3, mag_heading_th=0.0)
    assert _err_deg(naive.q, q_true)[1].max() > 10.0
    g = ahrs.AhrsFilter(rate_hz=RATE)
    qs = np.array([g.step(gyr[i], acc[i], dist[i]) for i in range(len(gyr))])
    assert np.array_equal(qs, r.q)


@pytest.mark.parametrize("turning", [True, False])
def test_new_constant_field_is_accepted_after_mag_new_time_while_turning(turning):
    """The Earth field changes for good at t0 (norm x 1.3, dip 8° steeper: a different,
    homogeneous field). While the sensor turns faster than ``mag_new_min_gyr`` it is
    accepted between ``mag_new_time`` and ``mag_new_time`` + 2 s after t0 (VQF's new
    magnetic field acceptance); at rest it is not a steady new field (the sensor does not
    turn) and waits for ``mag_max_rejection``."""
    new_time, seconds, t0 = 15.0, 60.0, 10.0
    if turning:
        gyr, acc, mag, q_true = _constant_rate((0, 0, 1.0), np.deg2rad(40.0), seconds)
        rot = Rotation.from_quat(np.column_stack([q_true[:, 1:], q_true[:, :1]]))
    else:
        gyr, acc, mag, q_true = _static(seconds)
        rot = Rotation.from_quat(np.column_stack([q_true[:, 1:], q_true[:, :1]]))
    dip = np.arctan2(45.0, 20.0) + np.deg2rad(8.0)
    m2 = 1.3 * np.linalg.norm(M_ENU) * np.array([0.0, np.cos(dip), -np.sin(dip)])
    i0 = int(t0 * RATE)
    mag = mag.copy()
    mag[i0:] = rot[i0:].inv().apply(np.tile(m2, (len(mag) - i0, 1)))
    r = ahrs.run(gyr, acc, mag, rate_hz=RATE, mag_new_time=new_time)
    dist = r.mag_disturbed
    assert dist[i0 + int(RATE):i0 + int((new_time - 0.5) * RATE)].all()
    if turning:
        assert not dist[i0 + int((new_time + 2.0) * RATE):].any()
        assert _err_deg(r.q, q_true)[1][-int(RATE):].max() < 1.0  # same North, same heading
    else:
        assert dist[i0 + int(RATE):].all()  # 50 s, less than mag_max_rejection (60 s)
        assert _err_deg(r.q, q_true)[1].max() < 0.1


def test_heading_disagreement_alone_flags_a_disturbance():
    """A field turned by 25° about the vertical (norm and dip unchanged, so only its
    disagreement with the gyro-propagated heading shows it) is rejected and the heading
    holds with the heading test on (``mag_heading_th`` 10°, the smoother's default); with
    it off (0, the online default) the heading follows the turned field."""
    gyr, acc, mag, q_true = _static(40.0)
    rot = Rotation.from_quat(np.column_stack([q_true[:, 1:], q_true[:, :1]]))
    i0 = int(10 * RATE)
    turned = Rotation.from_euler("z", 25.0, degrees=True).apply(M_ENU)
    mag = mag.copy()
    mag[i0:] = rot[i0:].inv().apply(np.tile(turned, (len(mag) - i0, 1)))
    r = ahrs.run(gyr, acc, mag, rate_hz=RATE, mag_heading_th=np.deg2rad(10.0))
    # until the low-passed disagreement (1 s) passes 10° the heading follows a little
    assert _err_deg(r.q, q_true)[1].max() < 3.0
    assert r.mag_disturbed[i0 + int(2 * RATE):].all()
    off = ahrs.run(gyr, acc, mag, rate_hz=RATE, mag_heading_th=0.0)
    assert _err_deg(off.q, q_true)[1][-int(RATE):].min() > 15.0  # converging to 25°


def _fast_tumbling(seconds, scale=0.01, lag=2, seed=4):
    """A sensor turning fast about all three axes (sums of sines, up to ~800 °/s) with a
    gyro scale-factor error ``scale`` and the magnetometer ``lag`` samples late; no
    magnet. Truth exact as in :func:`_tumbling`."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    k = 8
    t = np.arange(n * k) / (RATE * k)
    w = np.zeros((n * k, 3))
    for i in range(3):
        for f, a in zip(rng.uniform(0.5, 2.0, 3), np.deg2rad(rng.uniform(100, 250, 3))):
            w[:, i] += a * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    rot, gyr = _truth_from_rates(w, k)
    _, acc, mag = _sensors(rot, gyr)
    mag = np.vstack([np.repeat(mag[:1], lag, axis=0), mag[:-lag]])
    return gyr * (1.0 + scale), acc, mag, _wxyz(rot)


def test_no_spurious_magnet_offset_on_fast_rotation():
    """No magnet, but fast rotation with a 1 % gyro scale error and a late magnetometer:
    the offset equations disagree with each other, so the defaults (equations weighted by
    their rotation's scale error, the offset applied only when significant) never apply
    an offset — the result equals the one without any offset estimate, bit for bit. With
    unweighted equations and no significance test an offset is applied (the case is not
    vacuous; BROAD trial 07 is the real-data case, docs/ahrs.md "Fast motion")."""
    gyr, acc, mag, _ = _fast_tumbling(60.0)
    none = ahrs.estimate(gyr, acc, mag, rate_hz=RATE, mag_offset_tau=0.0)
    np.testing.assert_array_equal(ahrs.estimate(gyr, acc, mag, rate_hz=RATE), none)
    old = ahrs.estimate(gyr, acc, mag, rate_hz=RATE, mag_offset_noise=0.0,
                        mag_offset_significance=0.0)
    assert not np.array_equal(old, none)


def test_smoother_learns_the_bias_for_the_start_of_the_recording():
    """An unknown gyro bias (0.3-0.4 °/s) and no rest: the forward filter needs tens of
    seconds to learn it and its inclination is off meanwhile; the smoother's RTS pass
    carries the bias learned later back to the start, so its inclination is close to the
    truth from the first second (truth known; measured 0.03° RMS in the first 20 s against
    the forward filter's 0.63°, and 0.11° with the previous attitude-only fusion)."""
    gyr, acc, mag, q_true = _tumbling(60.0, rest_s=0.5)
    gyr = gyr + np.deg2rad([0.4, -0.3, 0.3])
    acc = acc + np.random.default_rng(1).normal(0.0, 0.05, acc.shape)
    n20 = int(20 * RATE)
    on = _err_deg(ahrs.estimate(gyr, acc, mag, rate_hz=RATE), q_true)[2]
    off = _err_deg(ahrs.estimate(gyr, acc, mag, rate_hz=RATE, method="mekf_offline"), q_true)[2]
    assert np.sqrt(np.mean(on[:n20] ** 2)) > 0.3
    assert np.sqrt(np.mean(off[:n20] ** 2)) < 0.06
    assert np.sqrt(np.mean(off ** 2)) < 0.04
