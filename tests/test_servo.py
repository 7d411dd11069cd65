"""Gimbal plant and servo controller: kinematic coupling, friction, limits, feed-forward."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm, logm

from steadyaim.analysis.closed_loop import body_rates_zxy
from steadyaim.control.controller import ControllerParams, feedforward_rates, select_reference
from steadyaim.control.plant import (
    GimbalParams,
    GimbalPlant,
    JointParams,
    PlantState,
)
from steadyaim.control.stepper import euler_rates_zxy
from steadyaim.geometry.aiming import aim
from steadyaim.geometry.rotations import Lx, Lz, attitude_matrix, euler_from_matrix


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def frictionless(**kw):
    j = dict(viscous=0.0, coulomb=0.0, torque_max=1.0, rate_max=100.0, encoder_bits=0)
    return GimbalParams(JointParams(inertia=0.02, **j),
                        JointParams(inertia=0.01, angle_min=-3.0, angle_max=3.0, **j), **kw)


def base_rate(t):
    return np.array([0.3 * math.sin(3 * t), 0.5 * math.cos(2 * t), 0.4])


def test_free_stage_is_inertially_still_about_its_axes():
    # no torque, no friction: each stage keeps zero inertial rate about its own axis
    # (azimuth stage about z_A, pitch stage about x_E), however the base turns
    dt = 1e-4
    L3 = attitude_matrix(0.05, -0.02, 0.03)
    C = attitude_matrix(0.2, 0.1, -0.1)
    pl = GimbalPlant(frictionless(integration_step=1e-5), q0=(0.3, 0.5))
    pl.set_base_rate(L3 @ base_rate(0.0))
    s = pl.state
    pl.restore(PlantState(s.q, s.v, np.zeros(2), s.omega_T))  # start inertially at rest

    def C_E(q, C):
        return Lx(q[1]) @ Lz(q[0]) @ L3 @ C

    def C_A(q, C):
        return Lz(q[0]) @ L3 @ C

    worst = 0.0
    moved = 0.0
    for k in range(2000):
        t = k * dt
        E0, A0, q0 = C_E(pl.q, C), C_A(pl.q, C), pl.q
        C = expm(-skew(base_rate(t + dt / 2)) * dt) @ C
        pl.advance((0.0, 0.0), L3 @ base_rate(t + dt), dt)
        if k % 400 == 0:
            wE = vee(-logm(C_E(pl.q, C) @ E0.T).real) / dt
            wA = vee(-logm(C_A(pl.q, C) @ A0.T).real) / dt
            worst = max(worst, abs(wE[0]), abs(wA[2]))
            moved = max(moved, np.max(np.abs(pl.q - q0)) / dt)
    assert moved > 0.1  # the joints did move (the base rotated under them) ...
    assert worst < 1e-4  # ... while the stages stayed inertially still about their axes


def test_coulomb_friction_sticks_and_drags_the_stage():
    # strong static friction: the joint does not slip, the stage turns with the base
    j = JointParams(inertia=0.02, viscous=0.0, coulomb=10.0, torque_max=1.0, rate_max=10.0)
    pl = GimbalPlant(GimbalParams(j, j), q0=(0.1, 0.2))
    pl.set_base_rate([0.0, 0.0, 0.0])
    for k in range(200):
        pl.advance((0.5, -0.5), [0.2 * math.sin(k / 10), 0.1, 0.3], 1e-3)
    assert np.array_equal(pl.q, [0.1, 0.2])
    assert np.array_equal(pl.state.v, [0.0, 0.0])


def test_torque_speed_and_joint_limits():
    j = JointParams(inertia=0.01, viscous=0.001, coulomb=0.01, torque_max=0.5, rate_max=2.0,
                    angle_min=-0.4, angle_max=0.3)
    pl = GimbalPlant(GimbalParams(JointParams(0.02, 0.001, 0.01, 0.5, 2.0), j))
    pl.set_base_rate([0.0, 0.0, 0.0])
    vmax = 0.0
    for _ in range(3000):
        applied = pl.advance((5.0, 5.0), [0.0, 0.0, 0.0], 1e-3)  # far over the limit
        assert np.all(np.abs(applied) <= 0.5 + 1e-12)
        vmax = max(vmax, abs(pl.state.v[0]))
        assert -0.4 <= pl.q[1] <= 0.3
    assert vmax <= 2.0 + 1e-9
    assert vmax > 1.5  # the azimuth did reach close to its no-load speed
    assert pl.q[1] == 0.3  # pitch sits on its stop
    for _ in range(2000):
        pl.advance((-5.0, -5.0), [0.0, 0.0, 0.0], 1e-3)
    assert pl.q[1] == -0.4


def test_encoder_quantisation():
    j = JointParams(inertia=0.02, viscous=0.01, coulomb=0.0, torque_max=1.0, rate_max=10.0,
                    encoder_bits=12)
    pl = GimbalPlant(GimbalParams(j, j), q0=(0.123456, -0.0654321))
    res = 2 * math.pi / 4096
    enc = pl.encoders()
    assert np.allclose(enc / res, np.round(enc / res), atol=1e-9)
    assert np.all(np.abs(enc - pl.q) <= res / 2 + 1e-15)
    assert not np.array_equal(enc, pl.q)


def test_invalid_params_name_the_field():
    with pytest.raises(ValueError, match="inertia"):
        JointParams(inertia=0.0, viscous=0.0, coulomb=0.0, torque_max=1.0, rate_max=1.0)
    with pytest.raises(ValueError, match="angle_min"):
        JointParams(1.0, 0.0, 0.0, 1.0, 1.0, angle_min=1.0, angle_max=0.0)
    with pytest.raises(ValueError, match="encoder_bits"):
        JointParams(1.0, 0.0, 0.0, 1.0, 1.0, encoder_bits=40)
    with pytest.raises(ValueError, match="q0"):
        GimbalPlant(q0=(0.0, 3.0))
    with pytest.raises(ValueError, match="mode"):
        ControllerParams(mode="hover")
    with pytest.raises(ValueError, match="rate_bandwidth_hz"):
        ControllerParams(rate_bandwidth_hz=200.0).coefficients(GimbalParams(), 1e-2)


@settings(derandomize=True, max_examples=40, deadline=None)
@given(
    att=st.tuples(st.floats(-3.0, 3.0), st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)),
    w=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    tgt=st.tuples(st.floats(-3.0, 3.0), st.floats(-1.2, 1.2)),
    mount=st.tuples(*[st.floats(-0.05, 0.05)] * 3),
)
def test_feedforward_equals_rate_of_the_aim_solution(att, w, tgt, mount):
    # the feed-forward joint rates are d/dt of eqs. 14-19 for a fixed geographic target
    # while the base turns at w (body axes): finite differences of aim() over a rotation
    L3 = attitude_matrix(*mount)
    w = np.array(w)
    C0 = attitude_matrix(*att)
    h = 1e-6
    sols = []
    for s in (-h, h):
        C = expm(-skew(w) * s) @ C0
        y, p, r = euler_from_matrix(C)
        sols.append(aim(float(y), float(p), float(r), *tgt, mount=L3))
    a0, e0 = aim(*att, *tgt, mount=L3)
    if abs(math.cos(e0)) < 0.05:
        return  # near the turntable's zenith/nadir the azimuth rate is unbounded
    da = (sols[1][0] - sols[0][0] + math.pi) % (2 * math.pi) - math.pi
    fd = np.array([da, sols[1][1] - sols[0][1]]) / (2 * h)
    ff = np.array(feedforward_rates(a0, e0, *(L3 @ w)))
    assert np.allclose(ff, fd, atol=1e-5 * (1 + np.abs(fd).max()))


@settings(derandomize=True, max_examples=40, deadline=None)
@given(att=st.tuples(st.floats(-3.0, 3.0), st.floats(-1.4, 1.4), st.floats(-3.0, 3.0)),
       w=st.tuples(*[st.floats(-2.0, 2.0)] * 3))
def test_euler_rates_match_matrix_kinematics(att, w):
    # dC/dt = -[w x] C  <=>  Euler-angle rates; and body_rates_zxy inverts euler_rates_zxy
    w = np.array(w)
    h = 1e-6
    C0 = attitude_matrix(*att)
    angs = [np.array(euler_from_matrix(expm(-skew(w) * s) @ C0)) for s in (-h, h)]
    d = angs[1] - angs[0]
    d[0] = (d[0] + math.pi) % (2 * math.pi) - math.pi
    d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
    rates = euler_rates_zxy(att, w)
    assert np.allclose(rates, d / (2 * h), atol=1e-5 * (1 + np.abs(rates).max()))
    assert np.allclose(body_rates_zxy(att, rates), w, atol=1e-9)


def test_reference_continuity_through_nadir_and_azimuth_turns():
    coef = ControllerParams().coefficients(GimbalParams(), 1e-3)
    # the aim solution flips by 180 deg at the nadir: the reference takes the pitch past -90
    ra, re = select_reference(coef, math.pi - 0.01, -math.radians(89.0), False, 0.0,
                              -math.radians(89.5))
    assert abs(ra - (-0.01)) < 1e-12
    assert re == pytest.approx(-math.pi + math.radians(89.0))
    # exactly singular: hold the azimuth
    ra, re = select_reference(coef, 0.0, -math.pi / 2, True, 1.234, -1.5)
    assert ra == 1.234 and re == -math.pi / 2
    # a continuous azimuth joint does not wrap at ±180 deg
    ra, _ = select_reference(coef, -math.pi + 0.01, 0.2, False, math.pi - 0.01 + 4 * math.pi, 0.2)
    assert ra == pytest.approx(math.pi + 0.01 + 4 * math.pi)
    # far from the nadir the unflipped solution is the nearer one
    ra, re = select_reference(coef, 0.5, 0.3, False, 0.0, 0.0)
    assert (ra, re) == (0.5, 0.3)


def test_boresight_of_the_joints_is_eq15():
    """The camera boresight (the y axis of C_E_from_T = Lx(el) Lz(az)) in turntable axes is
    eq. 15 of the joint angles; oracle: scipy turning the y axis clockwise by az about z,
    then up by el about the new x (intrinsic)."""
    from scipy.spatial.transform import Rotation

    from steadyaim.geometry.aiming import los_vector

    rng = np.random.default_rng(3)
    a = np.concatenate([rng.uniform(-np.pi, np.pi, 200), [np.pi, -np.pi, 0.0]])
    e = np.concatenate([rng.uniform(-np.pi / 2, np.pi / 2, 200), [np.pi / 2, -np.pi / 2, 0.0]])
    want = Rotation.from_euler("ZX", np.column_stack([-a, e])).apply([0.0, 1.0, 0.0])
    np.testing.assert_allclose(los_vector(a, e), want, atol=1e-12)
    C_E_from_T = Lx(e) @ Lz(a)
    np.testing.assert_allclose(np.swapaxes(C_E_from_T, -1, -2)[..., 1], want, atol=1e-12)


@settings(derandomize=True, max_examples=30, deadline=None)
@given(v0=st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0)),
       c=st.floats(0.0, 0.1), F=st.floats(0.0, 0.2))
def test_friction_only_dissipates(v0, c, F):
    # base at rest, no torque: the kinetic energy of each stage never grows
    j = dict(viscous=c, coulomb=F, torque_max=1.0, rate_max=10.0, encoder_bits=0)
    g = GimbalParams(JointParams(inertia=0.02, **j), JointParams(inertia=0.01, **j))
    pl = GimbalPlant(g)
    pl.restore(PlantState(np.zeros(2), np.array(v0), np.array(v0), np.zeros(3)))
    J = np.array([0.02, 0.01])
    e_prev = 0.5 * J * np.array(v0) ** 2
    # Coulomb friction alone stops a stage within |v0| J / F
    t_stop = np.max(np.abs(v0) * J) / F if F > 0 else 1.0
    n = int(min(t_stop, 1.0) / 5e-3) + 2
    for _ in range(n):
        pl.advance((0.0, 0.0), [0.0, 0.0, 0.0], 5e-3)
        e = 0.5 * J * pl.state.v**2
        assert np.all(e <= e_prev + 1e-15)
        e_prev = e
    if F > 0 and t_stop <= 1.0:
        assert np.all(pl.state.v == 0.0)  # at rest in finite time, and stuck there
