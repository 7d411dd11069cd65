"""Aiming (eqs. 14-19): steadyaim.aim against scipy Rotation and a plain fused numba loop.

Sizes 1, 10^3 and 10^6 so both per-call overhead and throughput show. The
"fused loop" is what a user would write by hand in numba: build L1 from ten
sin/cos calls, multiply by I0 and L3, atan2/asin, in one serial loop.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from _timing import median_time, row
from scipy.spatial.transform import Rotation

import steadyaim as sa

MOUNT = (0.01, -0.02, 0.015)


@numba.njit(cache=True, error_model="numpy")  # as steadyaim's aim kernels: like for like
def fused_reference(yaw, pitch, roll, az0, el0, L3, out_az, out_el):
    for i in range(yaw.shape[0]):
        ca, sa_ = math.cos(yaw[i]), math.sin(yaw[i])
        cb, sb = math.cos(pitch[i]), math.sin(pitch[i])
        cg, sg = math.cos(roll[i]), math.sin(roll[i])
        # L1 = Ly(g) Lx(b) Lz(a)
        l00 = cg * ca + sg * sb * sa_
        l01 = -cg * sa_ + sg * sb * ca
        l02 = -sg * cb
        l10 = cb * sa_
        l11 = cb * ca
        l12 = sb
        l20 = sg * ca - cg * sb * sa_
        l21 = -sg * sa_ - cg * sb * ca
        l22 = cg * cb
        ce = math.cos(el0[i])
        x0, y0, z0 = math.sin(az0[i]) * ce, math.cos(az0[i]) * ce, math.sin(el0[i])
        x1 = l00 * x0 + l01 * y0 + l02 * z0
        y1 = l10 * x0 + l11 * y0 + l12 * z0
        z1 = l20 * x0 + l21 * y0 + l22 * z0
        x2 = L3[0, 0] * x1 + L3[0, 1] * y1 + L3[0, 2] * z1
        y2 = L3[1, 0] * x1 + L3[1, 1] * y1 + L3[1, 2] * z1
        z2 = L3[2, 0] * x1 + L3[2, 1] * y1 + L3[2, 2] * z1
        out_az[i] = math.atan2(x2, y2)
        out_el[i] = math.asin(min(1.0, max(-1.0, z2)))


def scipy_aim(yaw, pitch, roll, az0, el0, mount_rot):
    """The same chain written with scipy: active body->geo rotation, inverted, then the mount."""
    body_to_geo = Rotation.from_euler("ZXY", np.stack([-yaw, pitch, roll], axis=-1))
    I0 = sa.los_vector(az0, el0)
    v = (mount_rot * body_to_geo.inv()).apply(I0)
    return np.arctan2(v[..., 0], v[..., 1]), np.arcsin(np.clip(v[..., 2], -1, 1))


def _sizes(n: int, sub: list, L3: np.ndarray, mount_rot: Rotation, repeat: int) -> list[dict]:
    """scipy, the fused loop and steadyaim (1 thread and all cores) on ``n`` samples."""
    number = 50 if n <= 1000 else 1
    t_sa = median_time(lambda: sa.aim(*sub, mount=MOUNT), repeat=repeat, number=number)
    numba.set_num_threads(1)
    t_sa1 = median_time(lambda: sa.aim(*sub, mount=MOUNT), repeat=repeat, number=number)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    t_sp = median_time(lambda: scipy_aim(*sub, mount_rot), repeat=repeat, number=number)
    oaz, oel = np.empty(n), np.empty(n)
    t_fu = median_time(lambda: fused_reference(*sub, L3, oaz, oel), repeat=repeat, number=number)
    return [
        row(f"scipy Rotation chain, N={n}", t_sp, n=n),
        row(f"fused numba loop (hand-written), N={n}", t_fu, n=n),
        row(
            f"steadyaim.aim 1 thread, N={n}",
            t_sa1,
            n=n,
            x_scipy=t_sp / t_sa1,
            vs_fused=t_sa1 / t_fu,
        ),
        row(
            f"steadyaim.aim all cores, N={n}", t_sa, n=n, x_scipy=t_sp / t_sa, vs_fused=t_sa / t_fu
        ),
    ]


def run(quick: bool) -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    repeat = 3 if quick else 7
    L3 = np.ascontiguousarray(sa.mount_matrix(MOUNT))
    n_big = 10**6
    args = [rng.uniform(-1.5, 1.5, n_big) for _ in range(5)]

    # correctness first: the three implementations agree
    ref_az, ref_el = np.empty(1000), np.empty(1000)
    fused_reference(*(a[:1000] for a in args), L3, ref_az, ref_el)
    mount_rot = Rotation.from_matrix(L3)  # apply() multiplies vectors by L3
    s_az, s_el = scipy_aim(*(a[:1000] for a in args), mount_rot)
    a_az, a_el = sa.aim(*(a[:1000] for a in args), mount=MOUNT)
    assert np.allclose(a_az, ref_az, atol=1e-9) and np.allclose(a_el, ref_el, atol=1e-9)
    assert np.allclose(a_az, s_az, atol=1e-9) and np.allclose(a_el, s_el, atol=1e-9)

    for n in (1000, n_big):
        rows += _sizes(n, [a[:n] for a in args], L3, mount_rot, repeat)

    # single sample
    vals = [float(a[0]) for a in args]
    sa.aim(*vals, mount=MOUNT)
    t1 = median_time(lambda: sa.aim(*vals, mount=MOUNT), repeat=repeat, number=20000)
    one = [np.array([v]) for v in vals]
    t1s = median_time(lambda: scipy_aim(*one, mount_rot), repeat=repeat, number=2000)
    aimer = sa.Aimer(MOUNT)
    t1a = median_time(lambda: aimer.step(*vals), repeat=repeat, number=20000)
    rows.append(row("scipy Rotation chain, one sample", t1s))
    rows.append(row("steadyaim.aim, one sample (scalars)", t1, x_scipy=t1s / t1))
    rows.append(row("steadyaim.Aimer.step, one sample", t1a, x_scipy=t1s / t1a))
    return rows
