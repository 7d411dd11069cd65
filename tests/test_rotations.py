"""Rotations (eqs. 1-4, 13-14), sequences, quaternions and the mounting matrix (eq. 10)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import steadyaim as sa
from steadyaim.conventions import C_ENU_FROM_NED, C_RFU_FROM_FRD
from steadyaim.geometry.rotations import (
    attitude_from_matrix,
    attitude_from_quat,
    matrix_from_attitude,
    matrix_from_rotation,
    matrix_from_rotvec,
    quat_from_rotvec,
    quat_multiply,
    rotation_from_matrix,
    rotvec_from_matrix,
    rotvec_from_quat,
)

yaw_s = st.floats(-np.pi, np.pi)
pitch_s = st.floats(-1.45, 1.45)  # away from gimbal lock (±83°)
roll_s = st.floats(-np.pi, np.pi)
seq_s = st.sampled_from(["zxy", "paper", "ned-zyx"])


def test_elementary_matrices_as_printed():
    a, b, g = 0.3, -0.7, 1.1
    c, s = np.cos, np.sin
    np.testing.assert_allclose(sa.Lz(a), [[c(a), -s(a), 0], [s(a), c(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(sa.Lx(b), [[1, 0, 0], [0, c(b), s(b)], [0, -s(b), c(b)]])
    np.testing.assert_allclose(sa.Ly(g), [[c(g), 0, -s(g)], [0, 1, 0], [s(g), 0, c(g)]])


def test_eq2_is_the_active_rz_and_eqs3_4_the_transposes():
    # docs/conventions.md: scipy's matrices are active (they move vectors)
    from scipy.spatial.transform import Rotation

    a = 0.3
    np.testing.assert_allclose(sa.Lz(a), Rotation.from_euler("z", a).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(sa.Lx(a), Rotation.from_euler("x", a).as_matrix().T, atol=1e-15)
    np.testing.assert_allclose(sa.Ly(a), Rotation.from_euler("y", a).as_matrix().T, atol=1e-15)
    # ... and eq. 2 is passive for a clockwise heading: a vector fixed in the geographic
    # frame, seen from axes turned clockwise by a (East -> -a about +z), appears turned by +a
    east_geo = np.array([1.0, 0.0, 0.0])
    axes = Rotation.from_euler("z", -a).as_matrix()  # columns: the turned axes in geo
    np.testing.assert_allclose(sa.Lz(a) @ east_geo, axes.T @ east_geo, atol=1e-15)


def test_eq14_expanded_by_hand():
    """Eq. 14 multiplied out symbolically (Lz Lx Ly) against the builder."""
    a, b, g = np.deg2rad([120.0, 60.0, 80.0])
    ca, sa_, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    expected = np.array(
        [
            [ca * cg - sa_ * sb * sg, -sa_ * cb, -ca * sg - sa_ * sb * cg],
            [sa_ * cg + ca * sb * sg, ca * cb, -sa_ * sg + ca * sb * cg],
            [cb * sg, -sb, cb * cg],
        ]
    )
    L1 = sa.attitude_matrix(120, 60, 80, sequence="paper", degrees=True)
    np.testing.assert_allclose(L1, expected, atol=1e-15)


def test_paper_order_is_not_heading_then_pitch():
    """Yaw 90°, pitch 30°: the nose direction must map to body +y."""
    nose_geo = sa.los_vector(90.0, 30.0, degrees=True)
    C_zxy = sa.attitude_matrix(90, 30, 0, sequence="zxy", degrees=True)
    C_paper = sa.attitude_matrix(90, 30, 0, sequence="paper", degrees=True)
    np.testing.assert_allclose(C_zxy @ nose_geo, [0, 1, 0], atol=1e-15)
    assert np.linalg.norm(C_paper @ nose_geo - [0, 1, 0]) > 0.3
    # the paper's matrix sends (cos30, 0, sin30) to (-0.25, 0.866, 0.433)
    np.testing.assert_allclose(
        C_paper @ nose_geo, [-0.25, np.sqrt(3) / 2, np.sqrt(3) / 4], atol=1e-12
    )


def test_orders_agree_to_first_order():
    for eps in (1e-2, 1e-3, 1e-4):
        d = np.linalg.norm(
            sa.attitude_matrix(eps, 2 * eps, -eps, sequence="zxy")
            - sa.attitude_matrix(eps, 2 * eps, -eps, sequence="paper")
        )
        assert d < 10 * eps**2  # second-order difference only


@given(yaw_s, pitch_s, roll_s)
def test_ned_zyx_is_zxy(yaw, pitch, roll):
    """Aerospace ZYX in NED/FRD mapped into ENU/RFU is the very same matrix as zxy."""
    C_frd_from_ned = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix().T
    C_rfu_from_enu = C_RFU_FROM_FRD @ C_frd_from_ned @ C_ENU_FROM_NED.T
    np.testing.assert_allclose(
        sa.attitude_matrix(yaw, pitch, roll, sequence="zxy"), C_rfu_from_enu, atol=1e-13
    )
    np.testing.assert_array_equal(
        sa.attitude_matrix(yaw, pitch, roll, sequence="zxy"),
        sa.attitude_matrix(yaw, pitch, roll, sequence="ned-zyx"),
    )


@given(yaw_s, pitch_s, roll_s)
def test_zxy_matches_scipy_intrinsic(yaw, pitch, roll):
    """zxy is scipy's intrinsic Z(-yaw) X(pitch) Y(roll) active rotation, transposed."""
    r = Rotation.from_euler("ZXY", [-yaw, pitch, roll])  # active body->geo; heading is clockwise
    np.testing.assert_allclose(sa.attitude_matrix(yaw, pitch, roll), r.as_matrix().T, atol=1e-13)


@given(yaw_s, pitch_s, roll_s, seq_s)
def test_orthonormal_and_round_trip(yaw, pitch, roll, seq):
    C = sa.attitude_matrix(yaw, pitch, roll, sequence=seq)
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-14)
    y2, p2, r2 = sa.euler_from_matrix(C, sequence=seq)
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (np.array([y2, p2, r2]) - [yaw, pitch, roll]))), 0, atol=1e-9
    )
    for order in ("wxyz", "xyzw"):
        q = sa.quat_from_matrix(C, order=order)
        np.testing.assert_allclose(sa.matrix_from_quat(q, order=order), C, atol=1e-14)
    np.testing.assert_allclose(matrix_from_rotation(rotation_from_matrix(C)), C, atol=1e-14)


def test_quaternion_orders_differ_by_permutation():
    C = sa.attitude_matrix(0.3, 0.2, 0.1)
    w = sa.quat_from_matrix(C, order="wxyz")
    x = sa.quat_from_matrix(C, order="xyzw")
    np.testing.assert_array_equal(w, x[[3, 0, 1, 2]])
    with pytest.raises(ValueError, match="order"):
        sa.quat_from_matrix(C, order="wxzy")


def test_autopilot_quaternion_to_body_from_geo():
    """PX4-style q_ned_from_frd (wxyz) gives the same C as the Euler angles."""
    yaw, pitch, roll = np.deg2rad([35.0, 10.0, -20.0])
    q_xyzw = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    q_wxyz = q_xyzw[[3, 0, 1, 2]]
    C = attitude_from_quat(q_wxyz, order="wxyz")
    np.testing.assert_allclose(C, sa.attitude_matrix(yaw, pitch, roll), atol=1e-14)
    nose_geo = C.T @ [0, 1, 0]
    np.testing.assert_allclose(nose_geo, sa.los_vector(yaw, pitch), atol=1e-14)


def test_batch_broadcast_equals_loop(rng):
    y = rng.uniform(-3, 3, (4, 5))
    p = rng.uniform(-1.4, 1.4, (4, 5))
    r = rng.uniform(-3, 3, (5,))
    for seq in ("zxy", "paper"):
        C = sa.attitude_matrix(y, p, r, sequence=seq)
        assert C.shape == (4, 5, 3, 3)
        for i in range(4):
            for j in range(5):
                np.testing.assert_array_equal(
                    C[i, j], sa.attitude_matrix(y[i, j], p[i, j], r[j], sequence=seq)
                )


def test_gimbal_lock_round_trip_rebuilds_matrix():
    for seq in ("zxy", "paper"):
        for pitch in (90.0, -90.0):
            C = sa.attitude_matrix(40.0, pitch, 25.0, sequence=seq, degrees=True)
            y, p, r = sa.euler_from_matrix(C, sequence=seq, degrees=True)
            assert p == pytest.approx(pitch)
            assert np.all(np.isfinite([y, r]))
            np.testing.assert_allclose(
                sa.attitude_matrix(y, p, r, sequence=seq, degrees=True), C, atol=1e-7
            )


def test_mounting_matrix_eq10_recovers_known_mount(rng):
    mount = np.deg2rad([1.5, -0.7, 2.2])
    L3 = sa.mount_matrix(mount)
    L1 = sa.attitude_matrix(rng.uniform(-3, 3, 10), rng.uniform(-1, 1, 10), rng.uniform(-3, 3, 10))
    L2 = L3 @ L1  # eq. 11
    est = sa.mounting_matrix(L1, L2)
    np.testing.assert_allclose(est, np.broadcast_to(L3, est.shape), atol=1e-14)
    np.testing.assert_allclose(sa.euler_from_matrix(est[3]), mount, atol=1e-13)


def test_bad_inputs_raise_naming_the_argument():
    with pytest.raises(ValueError, match="sequence"):
        sa.attitude_matrix(0, 0, 0, sequence="xyz")
    with pytest.raises(ValueError, match="yaw"):
        sa.attitude_matrix(np.nan, 0, 0)
    with pytest.raises(ValueError, match="C_turntable_from_geo"):
        sa.mounting_matrix(np.eye(3), 2 * np.eye(3))
    with pytest.raises(ValueError, match="determinant"):
        sa.mounting_matrix(np.eye(3), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3, 3\)"):
        sa.mounting_matrix(np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match="mount"):
        sa.mount_matrix([1.0, 2.0])
    with pytest.raises(ValueError, match="q_a_from_b"):
        sa.matrix_from_quat([0, 0, 0, 0], order="wxyz")


def test_orthonormalize_projects_with_svd(rng):
    C = sa.attitude_matrix(0.4, 0.1, -0.2)
    noisy = C + 1e-3 * rng.standard_normal((3, 3))
    L3 = sa.mounting_matrix(np.eye(3), noisy, orthonormalize=True)
    np.testing.assert_allclose(L3 @ L3.T, np.eye(3), atol=1e-14)
    assert np.linalg.norm(L3 - C) < 5e-3


# --------------------------------------------------------------------------------------
# Every path of the rotation core against scipy Rotation, to 1e-12, on ~10^4 seeded
# random attitudes plus the edges (pitch ±90°, yaw ±180°, roll ±180°). At gimbal lock
# (and near it, where angles are ill-conditioned) matrices are compared, not angles.

TOL = 1e-12
P_ENU_NED = np.asarray(C_ENU_FROM_NED)
P_RFU_FRD = np.asarray(C_RFU_FROM_FRD)


def _angles():
    rng = np.random.default_rng(2026)
    n = 10_000
    y = rng.uniform(-np.pi, np.pi, n)
    p = rng.uniform(-np.pi / 2, np.pi / 2, n)
    r = rng.uniform(-np.pi, np.pi, n)
    edge = np.array([-np.pi, -np.pi / 2, 0.0, np.pi / 2, np.pi])  # yaw and roll
    edge_p = np.array([-np.pi / 2, -np.pi / 4, 0.0, np.pi / 4, np.pi / 2])
    ey, ep, er = (a.ravel() for a in np.meshgrid(edge, edge_p, edge, indexing="ij"))
    return np.concatenate([y, ey]), np.concatenate([p, ep]), np.concatenate([r, er])


YAW, PITCH, ROLL = _angles()
N = YAW.size


def _scipy_zxy(y, p, r):
    """Ly(r) Lx(p) Lz(y) = R_y(-r) R_x(-p) R_z(y) with scipy's active elementary rotations."""
    return Rotation.from_euler("zxy", np.column_stack([y, -p, -r])).as_matrix()


def _scipy_paper(y, p, r):
    """Lz(y) Lx(p) Ly(r) = R_z(y) R_x(-p) R_y(-r)."""
    return Rotation.from_euler("yxz", np.column_stack([-r, -p, y])).as_matrix()


def _scipy_ned(y, p, r):
    """C_body_from_geo of the aerospace ZYX attitude C_ned_from_frd (scipy), via the constants."""
    C_ned_from_frd = Rotation.from_euler("ZYX", np.column_stack([y, p, r])).as_matrix()
    C_frd_from_ned = np.swapaxes(C_ned_from_frd, -1, -2)
    return P_RFU_FRD @ C_frd_from_ned @ P_ENU_NED.T


def _same_quat(a, b):
    """Max |a - b| with the sign ambiguity q ≡ -q removed."""
    d = np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1))
    return float(d.max())


def _random_quats(n, seed):
    rng = np.random.default_rng(seed)
    q = Rotation.random(n, random_state=seed).as_quat()  # xyzw, unit
    q = np.concatenate([q, [[0, 0, 0, 1.0], [1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0],
                            [0.5, 0.5, 0.5, -0.5]]])
    return q * rng.uniform(0.5, 2.0, (len(q), 1))  # not unit: the core normalises


def test_elementary_matrices_match_scipy_batch_and_fast_path():
    for a in (YAW, PITCH):
        z = Rotation.from_euler("z", a[:, None]).as_matrix()  # eq. 2 is the active R_z
        x = np.swapaxes(Rotation.from_euler("x", a[:, None]).as_matrix(), -1, -2)  # eq. 3: R_xᵀ
        yy = np.swapaxes(Rotation.from_euler("y", a[:, None]).as_matrix(), -1, -2)  # eq. 4: R_yᵀ
        for fn, want in ((sa.Lz, z), (sa.Lx, x), (sa.Ly, yy)):
            np.testing.assert_allclose(fn(a), want, atol=TOL, rtol=0)
            np.testing.assert_allclose(fn(a, check=False), want, atol=TOL, rtol=0)
            fast = np.array([fn(float(v), check=False) for v in a[::20]])
            np.testing.assert_allclose(fast, want[::20], atol=TOL, rtol=0)
            deg = fn(np.rad2deg(a[:50]), degrees=True)
            np.testing.assert_allclose(deg, want[:50], atol=TOL, rtol=0)


@pytest.mark.parametrize("seq,oracle", [("zxy", _scipy_zxy), ("ned-zyx", _scipy_ned),
                                        ("zxy", _scipy_ned), ("paper", _scipy_paper)])
def test_euler_to_matrix_matches_scipy(seq, oracle):
    want = oracle(YAW, PITCH, ROLL)
    np.testing.assert_allclose(sa.attitude_matrix(YAW, PITCH, ROLL, sequence=seq), want,
                               atol=TOL, rtol=0)
    np.testing.assert_allclose(
        sa.attitude_matrix(YAW, PITCH, ROLL, sequence=seq, check=False), want, atol=TOL, rtol=0)
    k = slice(None, None, 25)
    fast = np.array([sa.attitude_matrix(float(a), float(b), float(c), sequence=seq, check=False)
                     for a, b, c in zip(YAW[k], PITCH[k], ROLL[k])])
    np.testing.assert_allclose(fast, want[k], atol=TOL, rtol=0)


@pytest.mark.parametrize("seq", ["zxy", "paper"])
def test_matrix_to_euler_round_trip_batch_and_fast_path(seq):
    C = _scipy_zxy(YAW, PITCH, ROLL) if seq == "zxy" else _scipy_paper(YAW, PITCH, ROLL)
    y, p, r = sa.euler_from_matrix(C, sequence=seq)
    # the angles where they are defined and well conditioned (cos pitch > 1e-3) ...
    ok = np.cos(PITCH) > 1e-3
    for got, want in ((y, YAW), (p, PITCH), (r, ROLL)):
        d = np.angle(np.exp(1j * (got - want)))  # yaw -180° comes back as +180°
        assert np.abs(d[ok]).max() < 1e-11  # error ~ eps / cos(pitch)
        assert np.abs(d[np.cos(PITCH) > 0.5]).max() < TOL
    assert np.all((y > -np.pi) & (y <= np.pi) & (r > -np.pi) & (r <= np.pi))
    # ... and everywhere, at gimbal lock too, the matrix they rebuild
    np.testing.assert_allclose(sa.attitude_matrix(y, p, r, sequence=seq), C, atol=1e-9, rtol=0)
    lock = np.abs(np.abs(PITCH) - np.pi / 2) < 1e-15
    assert lock.sum() >= 2 * 25
    # fast path: three floats, the same numbers as the batch path
    for i in list(range(0, N, 25)) + list(np.flatnonzero(lock)):
        f = sa.euler_from_matrix(C[i], sequence=seq, check=False)
        assert all(type(v) is float for v in f)
        np.testing.assert_allclose(f, [y[i], p[i], r[i]], atol=TOL, rtol=0)


def test_euler_angles_match_scipy_as_euler():
    """scipy's aerospace ZYX angles of C_ned_from_frd are the zxy angles of the same attitude."""
    ok = np.cos(PITCH) > 0.5
    C_ned_from_frd = Rotation.from_euler("ZYX", np.column_stack([YAW, PITCH, ROLL])[ok])
    want = C_ned_from_frd.as_euler("ZYX")
    got = np.column_stack(sa.euler_from_matrix(_scipy_ned(YAW[ok], PITCH[ok], ROLL[ok])))
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - want))), 0.0, atol=TOL)


@pytest.mark.parametrize("order", ["wxyz", "xyzw"])
def test_matrix_quaternion_both_ways_match_scipy(order):
    q_xyzw = _random_quats(N, 7)
    R = Rotation.from_quat(q_xyzw)
    want_C = R.as_matrix()
    unit = R.as_quat()
    want_q = unit if order == "xyzw" else unit[:, [3, 0, 1, 2]]
    q = q_xyzw if order == "xyzw" else q_xyzw[:, [3, 0, 1, 2]]
    np.testing.assert_allclose(sa.matrix_from_quat(q, order=order), want_C, atol=TOL, rtol=0)
    np.testing.assert_allclose(sa.matrix_from_quat(q, order=order, check=False), want_C,
                               atol=TOL, rtol=0)
    got_q = sa.quat_from_matrix(want_C, order=order)
    assert _same_quat(got_q, want_q) < TOL
    w = got_q[:, 0] if order == "wxyz" else got_q[:, 3]
    assert np.all(w >= 0)
    k = list(range(0, len(q), 10)) + list(range(len(q) - 5, len(q)))  # + the 180° turns
    for i in k:
        C1 = sa.matrix_from_quat(q[i], order=order, check=False)  # one sample: scalar path
        np.testing.assert_allclose(C1, want_C[i], atol=TOL, rtol=0)
        C1 = sa.matrix_from_quat(tuple(float(v) for v in q[i]), order=order, check=False)
        np.testing.assert_allclose(C1, want_C[i], atol=TOL, rtol=0)
        q1 = sa.quat_from_matrix(want_C[i], order=order, check=False)
        assert _same_quat(q1, want_q[i]) < TOL
        assert (q1[0] if order == "wxyz" else q1[3]) >= 0


def test_ned_frd_to_enu_rfu_matches_scipy_and_the_constants():
    q_xyzw = _random_quats(N, 11)
    C_ned_from_frd = Rotation.from_quat(q_xyzw).as_matrix()
    want = P_RFU_FRD @ np.swapaxes(C_ned_from_frd, -1, -2) @ P_ENU_NED.T  # C_rfu_from_enu
    q_wxyz = q_xyzw[:, [3, 0, 1, 2]]
    np.testing.assert_allclose(sa.attitude_from_quat(q_wxyz), want, atol=TOL, rtol=0)
    np.testing.assert_allclose(sa.attitude_from_quat(q_xyzw, order="xyzw"), want, atol=TOL,
                               rtol=0)
    np.testing.assert_allclose(attitude_from_matrix(C_ned_from_frd), want, atol=TOL, rtol=0)
    np.testing.assert_allclose(matrix_from_attitude(want), C_ned_from_frd, atol=TOL, rtol=0)
    unit = Rotation.from_quat(q_xyzw).as_quat()[:, [3, 0, 1, 2]]
    assert _same_quat(sa.quat_from_attitude(want), unit) < TOL
    for i in list(range(0, N, 10)) + list(range(N - 5, N)):
        np.testing.assert_allclose(sa.attitude_from_quat(q_wxyz[i], check=False), want[i],
                                   atol=TOL, rtol=0)
        assert _same_quat(sa.quat_from_attitude(want[i], check=False), unit[i]) < TOL
    # the live service's reported gimbal pitch/yaw (quaternion -> zxy Euler of the attitude)
    # is scipy's aerospace ZYX of the same quaternion
    ok = np.abs(C_ned_from_frd[:, 2, 0]) < 0.99  # sin(pitch): away from gimbal lock
    ypr = Rotation.from_quat(q_xyzw[ok]).as_euler("ZYX")
    got = np.column_stack(sa.euler_from_matrix(sa.attitude_from_quat(q_wxyz[ok])))
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - ypr))), 0.0, atol=1e-11)


def test_quaternion_algebra_and_rotation_vectors_match_scipy():
    a = _random_quats(N, 3)
    b = _random_quats(N, 5)
    ua, ub = Rotation.from_quat(a), Rotation.from_quat(b)
    want = (ua * ub).as_quat()  # scipy composes like the matrix product
    for order, pa, pb, w in (("xyzw", ua.as_quat(), ub.as_quat(), want),
                             ("wxyz", ua.as_quat()[:, [3, 0, 1, 2]], ub.as_quat()[:, [3, 0, 1, 2]],
                              want[:, [3, 0, 1, 2]])):
        assert _same_quat(quat_multiply(pa, pb, order=order), w) < TOL
    rv = ua.as_rotvec()
    np.testing.assert_allclose(matrix_from_rotvec(rv), ua.as_matrix(), atol=TOL, rtol=0)
    np.testing.assert_allclose(rotvec_from_matrix(ua.as_matrix()), rv, atol=1e-10, rtol=0)
    assert _same_quat(quat_from_rotvec(rv), ua.as_quat()[:, [3, 0, 1, 2]]) < TOL
    assert _same_quat(quat_from_rotvec(rv, order="xyzw"), ua.as_quat()) < TOL
    back = rotvec_from_quat(ua.as_quat()[:, [3, 0, 1, 2]])
    np.testing.assert_allclose(matrix_from_rotvec(back), ua.as_matrix(), atol=TOL, rtol=0)
    tiny = np.array([[1e-13, -2e-13, 3e-14], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(quat_from_rotvec(tiny),
                               Rotation.from_rotvec(tiny).as_quat()[:, [3, 0, 1, 2]], atol=TOL)


def test_compiled_quaternion_kernels_match_scipy():
    from steadyaim.geometry._quat import qexp, qmul, qnormalize, qrot

    a = Rotation.random(2000, random_state=21)
    b = Rotation.random(2000, random_state=22)
    pa, pb = a.as_quat()[:, [3, 0, 1, 2]], b.as_quat()[:, [3, 0, 1, 2]]
    v = np.random.default_rng(23).normal(size=(2000, 3))
    rv = a.as_rotvec()
    want_mul = (a * b).as_quat()[:, [3, 0, 1, 2]]
    want_rot = a.apply(v)
    for i in range(2000):
        assert _same_quat(np.array(qmul(*pa[i], *pb[i])), want_mul[i]) < TOL
        np.testing.assert_allclose(qrot(*pa[i], *v[i]), want_rot[i], atol=TOL * 10, rtol=0)
        assert _same_quat(np.array(qexp(*rv[i])), pa[i]) < TOL
        np.testing.assert_allclose(qnormalize(*(3.0 * pa[i])), pa[i], atol=TOL, rtol=0)
    for r in ([1e-10, -3e-10, 2e-10], [0.0, 0.0, 0.0]):  # the small-angle series
        assert _same_quat(np.array(qexp(*r)), Rotation.from_rotvec(r).as_quat()[[3, 0, 1, 2]]) < TOL


def test_los_vector_matches_scipy_and_turntable_angles_inverts_it():
    """Eq. 15: North (y) turned clockwise by the azimuth about Up, then up by the pitch."""
    az, el = YAW, PITCH
    want = Rotation.from_euler("ZX", np.column_stack([-az, el])).apply([0.0, 1.0, 0.0])
    np.testing.assert_allclose(sa.los_vector(az, el), want, atol=TOL, rtol=0)
    np.testing.assert_allclose(sa.los_vector(az, el, check=False), want, atol=TOL, rtol=0)
    for i in range(0, N, 25):
        np.testing.assert_allclose(sa.los_vector(float(az[i]), float(el[i]), check=False),
                                   want[i], atol=TOL, rtol=0)
    ta = sa.turntable_angles(want)
    ok = np.cos(el) > 1e-3
    np.testing.assert_allclose(np.angle(np.exp(1j * (ta.azimuth - az)))[ok], 0.0, atol=1e-11)
    np.testing.assert_allclose(ta.pitch, el, atol=TOL, rtol=0)
    # the body's nose (y) in geo is the line of sight of (yaw, pitch) for every roll
    C = sa.attitude_matrix(YAW, PITCH, ROLL)
    np.testing.assert_allclose(C[:, 1, :], sa.los_vector(YAW, PITCH), atol=TOL, rtol=0)
