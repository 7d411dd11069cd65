"""Aiming chain (eqs. 15-19): quadrants, wrap, singular cases, mounts, geodetic targets."""

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import steadyaim as sa
from steadyaim.geometry.aiming import SINGULAR_AZIMUTH, target_direction_geodetic

ang = st.floats(-math.pi, math.pi)
el_s = st.floats(-1.5, 1.5)
small = st.floats(-0.06, 0.06)


def test_los_vector_eq15():
    a, b = np.deg2rad([30.0, 20.0])
    np.testing.assert_allclose(
        sa.los_vector(a, b), [np.sin(a) * np.cos(b), np.cos(a) * np.cos(b), np.sin(b)], atol=1e-16
    )
    np.testing.assert_allclose(sa.los_vector(0.0, 0.0), [0, 1, 0])  # North
    np.testing.assert_allclose(
        sa.los_vector(90.0, 0.0, degrees=True), [1, 0, 0], atol=1e-16
    )  # East


@given(ang, el_s)
def test_level_attitude_identity_mount_returns_target(az, el):
    r_az, r_el = sa.aim(0.0, 0.0, 0.0, az, el)
    assert r_el == pytest.approx(el, abs=1e-12)
    assert math.remainder(r_az - az, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "x, y, expected_deg",
    [(1, 1, 45.0), (1, -1, 135.0), (-1, -1, -135.0), (-1, 1, -45.0)],
)
def test_all_four_quadrants_of_eq19(x, y, expected_deg):
    v = np.array([x, y, 0.5]) / np.linalg.norm([x, y, 0.5])
    az, el, sing = sa.turntable_angles(v, degrees=True)
    assert az == pytest.approx(expected_deg)
    assert el == pytest.approx(np.degrees(np.arcsin(v[2])))
    assert not sing
    paper = np.degrees(np.arctan(x / y))  # eq. 19 as printed
    assert (paper == pytest.approx(expected_deg)) == (y > 0)  # wrong in the two rear quadrants


# target pitch within ±90° (beyond it aim() raises, see tests/test_inputs.py)
@given(ang, el_s, ang, st.floats(-1.3, 1.3), el_s, st.sampled_from(["zxy", "paper"]))
def test_aim_matches_scipy_rotation(yaw, pitch, roll, taz, tel, seq):
    C = sa.attitude_matrix(yaw, pitch, roll, sequence=seq)
    if seq == "zxy":  # independent construction with scipy's intrinsic ZXY
        C = Rotation.from_euler("ZXY", [-yaw, pitch, roll]).as_matrix().T
    v = C @ sa.los_vector(taz, tel)
    az, el = sa.aim(yaw, pitch, roll, taz, tel, sequence=seq)
    assert el == pytest.approx(np.arcsin(v[2]), abs=1e-9)
    if np.hypot(v[0], v[1]) > 1e-6:
        assert math.remainder(az - np.arctan2(v[0], v[1]), 2 * math.pi) == pytest.approx(
            0, abs=1e-9
        )


@given(small, small, small, ang, st.floats(-1.2, 1.2), ang, st.floats(-1.2, 1.2))
def test_known_mount_recovers(my, mp, mr, yaw, pitch, taz, tel):
    """With L2 = L3 L1 known, aiming through the mount equals aiming in the turntable frame."""
    L3 = sa.mount_matrix([my, mp, mr])
    L1 = sa.attitude_matrix(yaw, pitch, 0.3)
    L2 = L3 @ L1
    expected = sa.turntable_angles(L2 @ sa.los_vector(taz, tel))
    az, el = sa.aim(yaw, pitch, 0.3, taz, tel, mount=(my, mp, mr))
    az_m, el_m = sa.aim(yaw, pitch, 0.3, taz, tel, mount=L3)
    assert el == pytest.approx(float(expected.pitch), abs=1e-12)
    assert math.remainder(az - float(expected.azimuth), 2 * math.pi) == pytest.approx(0, abs=1e-9)
    assert (az, el) == pytest.approx((az_m, el_m), abs=1e-15)


def test_mount_boresight_points_at_turntable_zero():
    """Target along the misaligned turntable's +y axis -> turntable angles (0, 0)."""
    mount = np.deg2rad([2.0, -1.0, 3.0])
    L3 = sa.mount_matrix(mount)
    boresight_geo = L3.T @ [0.0, 1.0, 0.0]  # level body: geo == body
    taz = np.arctan2(boresight_geo[0], boresight_geo[1])
    tel = np.arcsin(boresight_geo[2])
    az, el = sa.aim(0.0, 0.0, 0.0, taz, tel, mount=tuple(mount))
    assert az == pytest.approx(0.0, abs=1e-14)
    assert el == pytest.approx(0.0, abs=1e-14)


def test_batch_equals_loop_of_single_calls(rng):
    n = 300
    args = [
        rng.uniform(-3.2, 3.2, n),
        rng.uniform(-1.5, 1.5, n),
        rng.uniform(-3.2, 3.2, n),
        rng.uniform(-7, 7, n),
        rng.uniform(-1.5, 1.5, n),
    ]
    mount = (0.01, -0.02, 0.03)
    for seq in ("zxy", "paper"):
        az, el = sa.aim(*args, mount=mount, sequence=seq)
        for i in range(n):
            a1, e1 = sa.aim(*(float(a[i]) for a in args), mount=mount, sequence=seq)
            assert (a1, e1) == (az[i], el[i])  # same kernel, bit for bit
    # also through the multi-threaded path and per-sample mounts
    big = [np.resize(a, 50_000) for a in args]
    az, el = sa.aim(*big, mount=mount)
    np.testing.assert_array_equal(az[:n], sa.aim(*args, mount=mount)[0])
    mounts = sa.mount_matrix(np.stack([rng.uniform(-0.05, 0.05, n)] * 3, -1))
    az_m, el_m = sa.aim(*args, mount=mounts)
    for i in range(0, n, 37):
        a1, e1 = sa.aim(*(float(a[i]) for a in args), mount=mounts[i])
        assert (a1, e1) == pytest.approx((az_m[i], el_m[i]), abs=0)


def test_broadcasting_shapes():
    yaw = np.linspace(-1, 1, 4)[:, None]
    taz = np.linspace(-3, 3, 5)[None, :]
    az, el = sa.aim(yaw, 0.1, 0.2, taz, 0.3)
    assert az.shape == el.shape == (4, 5)
    assert sa.aim(yaw, 0.1, 0.2, taz, 0.3).singular.shape == (4, 5)


def test_azimuth_wrap_at_180():
    for taz in (180.0, -180.0, 540.0):
        az, el = sa.aim(0.0, 0.0, 0.0, taz, 10.0, degrees=True)
        assert az == pytest.approx(180.0)  # (-180, 180]: never -180
        assert el == pytest.approx(10.0)
    # just either side of the seam
    a1, _ = sa.aim(0.0, 0.0, 0.0, 179.999, 0.0, degrees=True)
    a2, _ = sa.aim(0.0, 0.0, 0.0, -179.999, 0.0, degrees=True)
    assert a1 == pytest.approx(179.999) and a2 == pytest.approx(-179.999)
    # 0-360 input equals -180..180 input
    az360 = sa.aim(0.0, 0.0, 0.0, np.array([10.0, 190.0, 350.0]), 0.0, degrees=True)[0]
    np.testing.assert_allclose(az360, [10.0, -170.0, -10.0], atol=1e-12)
    # heading across north
    a3, _ = sa.aim(359.0, 0.0, 0.0, 1.0, 0.0, degrees=True)
    assert a3 == pytest.approx(2.0)


@pytest.mark.parametrize("tel", [90.0, -90.0])
def test_zenith_and_nadir_never_nan(tel):
    res = sa.aim(np.array([0.0, 30.0]), 0.0, 0.0, np.array([10.0, 50.0]), tel, degrees=True)
    az, el = res
    assert np.all(np.isfinite(az)) and np.all(np.isfinite(el))
    np.testing.assert_allclose(el, tel)
    assert res.singular.all()
    np.testing.assert_array_equal(az, SINGULAR_AZIMUTH)
    single = sa.aim(5.0, 0.0, 0.0, 10.0, tel, degrees=True)
    assert single.singular and math.isfinite(single[0])


def test_stepper_holds_azimuth_through_nadir():
    aimer = sa.Aimer(degrees=True)
    azs = []
    for tel in (-80.0, -89.0, -90.0, -89.0):
        az, el, sing = aimer.step(0.0, 0.0, 0.0, 45.0, tel)
        azs.append(az)
    assert azs[2] == pytest.approx(45.0)  # held, not 0 and not NaN
    assert all(a == pytest.approx(45.0) for a in azs)


def test_stepper_matches_batch(rng):
    aimer = sa.Aimer(mount=(0.01, 0.02, -0.01), sequence="paper")
    args = [rng.uniform(-1, 1, 50) for _ in range(5)]
    az, el = sa.aim(*args, mount=(0.01, 0.02, -0.01), sequence="paper")
    for i in range(50):
        a, e, _ = aimer.step(*(a[i] for a in args))
        assert (a, e) == (az[i], el[i])


def test_pitch_90_body_attitude_no_nan():
    """Airframe at pitch ±90° (gimbal lock of the attitude) still aims."""
    for p in (90.0, -90.0):
        az, el = sa.aim(np.array([0.0, 45.0]), p, 10.0, 30.0, 5.0, degrees=True)
        assert np.all(np.isfinite(az)) and np.all(np.isfinite(el))


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="target_pitch"):
        sa.aim(0.0, 0.0, 0.0, 0.0, float("inf"))
    with pytest.raises(ValueError, match="yaw"):
        sa.aim(np.array([0.0, np.nan]), 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="mount"):
        sa.aim(0.0, 0.0, 0.0, 0.0, 0.0, mount=(0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="mount"):
        sa.aim(0.0, 0.0, 0.0, 0.0, 0.0, mount=np.eye(3) * 1.1)
    with pytest.raises(ValueError, match="sequence"):
        sa.aim(0.0, 0.0, 0.0, 0.0, 0.0, sequence="zyx")
    with pytest.raises(ValueError):
        sa.aim(np.zeros(3), 0.0, 0.0, np.zeros(4), 0.0)  # shapes do not broadcast
    with pytest.raises(ValueError, match="v"):
        sa.turntable_angles([1.0, 2.0])
    # orthonormalize rescues a slightly-off matrix
    az, _ = sa.aim(0.0, 0.0, 0.0, 0.2, 0.0, mount=np.eye(3) * 1.001, orthonormalize=True)
    assert az == pytest.approx(0.2)


def test_geodetic_target_matches_pymap3d():
    lat, lon, alt = 47.39, 8.54, 500.0
    tlat, tlon, talt = 47.40, 8.55, 420.0
    td = target_direction_geodetic(lat, lon, alt, tlat, tlon, talt, degrees=True)
    az, el, rng = pymap3d.geodetic2aer(tlat, tlon, talt, lat, lon, alt, deg=True)
    assert float(td.azimuth) % 360 == pytest.approx(az, abs=1e-9)
    assert float(td.pitch) == pytest.approx(el, abs=1e-9)
    assert float(td.range) == pytest.approx(rng, rel=1e-9)


def test_geodetic_lever_arm_shifts_origin():
    # camera 1 m forward of the reference point on a North-facing level body; target 10 m North
    lat, lon, alt = 10.0, 20.0, 100.0
    e, n, u = 0.0, 10.0, 0.0
    tlat, tlon, talt = pymap3d.enu2geodetic(e, n, u, lat, lon, alt, deg=True)
    C = sa.attitude_matrix(0.0, 0.0, 0.0)
    td = target_direction_geodetic(
        lat,
        lon,
        alt,
        tlat,
        tlon,
        talt,
        degrees=True,
        lever_arm_body=[0.0, 1.0, 0.0],
        C_body_from_geo=C,
    )
    assert float(td.range) == pytest.approx(9.0, abs=1e-6)
    with pytest.raises(ValueError, match="C_body_from_geo"):
        target_direction_geodetic(
            lat, lon, alt, tlat, tlon, talt, degrees=True, lever_arm_body=[0, 1, 0]
        )
    with pytest.raises(ValueError, match="lat"):
        target_direction_geodetic(95.0, lon, alt, tlat, tlon, talt, degrees=True)


@given(st.lists(st.tuples(ang, el_s, ang, el_s, ang, ang, st.floats(-0.2, 0.2)), min_size=1,
                max_size=6),
       st.tuples(small, small, small), ang, el_s)
def test_los_error_is_the_angle_to_the_rotated_boresight(samples, mnt, taz, tel):
    """The compiled pointing error against scipy: the boresight of joint angles carried to
    ENU through the mount (L3ᵀ) and the attitude (Cᵀ), then the angle to the line of sight
    from arccos of the dot product (or a per-sample line of sight)."""
    from steadyaim.geometry.aiming import los_error

    s = np.array(samples)
    az, el = s[:, 0], s[:, 1]
    C = np.stack([Rotation.from_euler("ZXY", [-y, p, r]).as_matrix().T
                  for y, p, r in s[:, 2:5]])
    L3 = Rotation.from_euler("ZXY", [-mnt[0], mnt[1], mnt[2]]).as_matrix().T
    b_tt = np.stack([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)], -1)
    b_geo = np.einsum("nji,nj->ni", C, b_tt @ L3)
    for los in (sa.los_vector(taz, tel),
                sa.los_vector(taz + s[:, 5], np.clip(tel + s[:, 6], -1.5, 1.5))):
        expect = np.arccos(np.clip(np.sum(b_geo * los, -1), -1, 1))
        got = los_error(az, el, L3, C, los)
        assert got.shape == az.shape and np.all((got >= 0) & (got <= math.pi))
        np.testing.assert_allclose(got, expect, atol=2e-7)  # arccos loses digits near 0, π


def test_los_error_bad_shapes():
    from steadyaim.geometry.aiming import los_error

    C = np.broadcast_to(np.eye(3), (2, 3, 3))
    with pytest.raises(ValueError, match="azimuth and pitch"):
        los_error(np.zeros(2), np.zeros(3), np.eye(3), C, (0, 1, 0))
    with pytest.raises(ValueError, match="C_body_from_geo"):
        los_error(np.zeros(2), np.zeros(2), np.eye(3), C[:1], (0, 1, 0))
    with pytest.raises(ValueError, match="los must be"):
        los_error(np.zeros(2), np.zeros(2), np.eye(3), C, np.zeros((3, 3)))


def _scipy_body_from_geo(yaw, pitch, roll, code):
    """L1 from scipy's intrinsic rotations: zxy is Z(-yaw) X(pitch) Y(roll) transposed; the
    paper's Lz(yaw) Lx(pitch) Ly(roll) is Z(yaw) X(-pitch) Y(-roll) as it stands."""
    if code == 0:
        return Rotation.from_euler("ZXY", [-yaw, pitch, roll]).as_matrix().T
    return Rotation.from_euler("ZXY", [yaw, -pitch, -roll]).as_matrix()


def test_scalar_twin_equals_the_batch_kernel_and_scipy():
    """The plain-Python aiming chain (one answer without numba) against the compiled batch
    kernel to 1e-12 rad, and both against scipy: the turntable line of sight rebuilt from
    the angles is ``L3 L1 I0``. Random attitudes, targets and mounts, with pitch and target
    pitch at exactly ±90° and yaw and azimuth at exactly ±180° among them."""
    from steadyaim.geometry import _kernels, _scalar

    rng = np.random.default_rng(27)
    n = 4000
    half = math.pi / 2
    yaw, az0 = rng.uniform(-math.pi, math.pi, (2, n))
    pitch, el0 = rng.uniform(-half, half, (2, n))
    roll = rng.uniform(-math.pi, math.pi, n)
    edges = rng.random((4, n)) < 0.1  # the edges, exactly
    pitch[edges[0]] = rng.choice([-half, half], edges[0].sum())
    el0[edges[1]] = rng.choice([-half, half], edges[1].sum())
    yaw[edges[2]] = rng.choice([-math.pi, math.pi], edges[2].sum())
    az0[edges[3]] = rng.choice([-math.pi, math.pi], edges[3].sum())
    mounts = Rotation.random(8, random_state=5).as_matrix()
    for code in (0, 1):
        for L3 in mounts:
            L3 = np.ascontiguousarray(L3)
            b_az, b_el, b_sing, bad = _kernels.aim_batch(yaw, pitch, roll, az0, el0, L3, code)
            assert bad == 0
            rows = L3.tolist()
            s = np.array([_scalar.aim_one(*args, rows, code)
                          for args in zip(yaw, pitch, roll, az0, el0)])
            np.testing.assert_array_equal(s[:, 2].astype(bool), b_sing)
            np.testing.assert_allclose(s[:, 1], b_el, rtol=0, atol=1e-12)
            d_az = np.remainder(s[:, 0] - b_az + math.pi, 2 * math.pi) - math.pi
            np.testing.assert_allclose(d_az, 0.0, atol=1e-12)
            assert np.all((s[:, 0] > -math.pi) & (s[:, 0] <= math.pi))
            C = np.stack([_scipy_body_from_geo(*a, code) for a in zip(yaw, pitch, roll)])
            I2 = np.einsum("ij,njk,nk->ni", L3, C, sa.los_vector(az0, el0))
            for a, e in ((s[:, 0], s[:, 1]), (b_az, b_el)):
                np.testing.assert_allclose(sa.los_vector(a, e), I2, rtol=0, atol=1e-12)


@pytest.mark.parametrize("sequence", ["zxy", "paper"])
def test_aim_of_one_sample_is_the_same_with_or_without_the_kernels_loaded(sequence,
                                                                         monkeypatch):
    """aim() on scalars answers with the plain-Python twin until the compiled kernels are
    loaded (what `steadyaim aim` gets) and with the kernel after: the same answers."""
    import sys

    from steadyaim.geometry import _kernels

    rng = np.random.default_rng(3)
    cases = [(*rng.uniform(-180, 180, 1), *rng.uniform(-90, 90, 1), *rng.uniform(-180, 180, 2),
              *rng.uniform(-90, 90, 1)) for _ in range(200)]
    cases += [(180.0, 90.0, -180.0, -180.0, -90.0), (-180.0, -90.0, 0.0, 180.0, 90.0),
              (1e20, 45.0, -1e19, 3e18, 10.0)]
    mount = (1.5, -0.7, 2.0)
    compiled = [sa.aim(*c, mount=mount, sequence=sequence, degrees=True) for c in cases]
    radians = [sa.aim(*np.radians(c[:5]).tolist(), sequence=sequence) for c in cases[:50]]
    monkeypatch.delitem(sys.modules, _kernels.__name__)
    twin = [sa.aim(*c, mount=mount, sequence=sequence, degrees=True) for c in cases]
    twin_rad = [sa.aim(*np.radians(c[:5]).tolist(), sequence=sequence) for c in cases[:50]]
    assert _kernels.__name__ not in sys.modules  # the twin answered: nothing imported it
    for k, t in zip(compiled + radians, twin + twin_rad):
        assert type(t[0]) is float and t.singular == k.singular
        assert t[1] == pytest.approx(k[1], abs=1e-10)  # degrees: 1e-12 rad
        assert math.remainder(t[0] - k[0], 360.0) == pytest.approx(0.0, abs=1e-10)
