"""The loaders' whole-array shortcuts equal the step-by-step rules they skip.

``flag_gps`` and ``boot_sessions`` walk a log's fixes / time stamps one by one
(accepted-anchor jump test; running top of the boot clock). For a clean log —
every step plausible, the clock never falling back — both now answer from one
array comparison. The oracle here is the step-by-step rule as documented,
written out plainly below, on real fixes and stamps and on seeded random ones
with jumps, reboots and values at the thresholds.
"""

from __future__ import annotations

import numpy as np
import pytest

from steadyaim.geometry.rotations import wrap_angle
from steadyaim.io.logs import GPS_OK, flag_gps, load_log
from steadyaim.io.logs._assemble import boot_sessions
from steadyaim.io.logs._series import GPS_JUMP, GPS_NO_FIX, GPS_RANGE, GPS_ZERO


def _step(la0, lo0, al0, la1, lo1, al1):
    r = 6_371_000.0
    dn = np.deg2rad(la1 - la0) * r
    de = wrap_angle(np.deg2rad(lo1 - lo0)) * r * np.cos(np.deg2rad(0.5 * (la0 + la1)))
    return float(np.hypot(de, dn)), abs(al1 - al0)


def flag_gps_reference(t, la, lo, al, ft, max_speed=150.0, max_climb=60.0, recover=5):
    """flag_gps's documented rule, fix by fix."""
    flag = np.full(t.shape, GPS_OK, dtype=np.int8)
    flag[(ft >= 0) & (ft < 3)] = GPS_NO_FIX
    bad = ~(np.isfinite(la) & np.isfinite(lo) & np.isfinite(al)) | (np.abs(la) > 90)
    bad |= (lo < -180) | (lo >= 360)
    flag[(flag == GPS_OK) & bad] = GPS_RANGE
    flag[(flag == GPS_OK) & (la == 0) & (lo == 0)] = GPS_ZERO
    anchor, pending = -1, []
    for i in np.flatnonzero(flag == GPS_OK):
        if anchor < 0:
            anchor = i
            continue
        dt = max(t[i] - t[anchor], 1e-3)
        h, v = _step(la[anchor], lo[anchor], al[anchor], la[i], lo[i], al[i])
        if h / dt <= max_speed and v / dt <= max_climb:
            anchor, pending = i, []
            continue
        flag[i] = GPS_JUMP
        if pending:
            j = pending[-1]
            hp, vp = _step(la[j], lo[j], al[j], la[i], lo[i], al[i])
            dtp = max(t[i] - t[j], 1e-3)
            if not (hp / dtp <= max_speed and vp / dtp <= max_climb):
                pending = []
        pending.append(i)
        if len(pending) >= recover:
            flag[pending] = GPS_OK
            anchor, pending = i, []
    return flag


def boot_sessions_reference(b, min_drop_s=2.0, restart=None, near_zero_s=120.0):
    """boot_sessions' documented rule, stamp by stamp."""
    out = np.zeros(b.shape[0], dtype=np.int64)
    k, top, last = 0, -np.inf, 0
    fin = [i for i in range(b.shape[0]) if np.isfinite(b[i])]
    for j, i in enumerate(fin):
        t = b[i]
        if t < top - min_drop_s:
            nxt = b[fin[j + 1]] if j + 1 < len(fin) else t
            evidence = t <= near_zero_s if restart is None else restart[i]
            if nxt < top - min_drop_s and evidence:
                k, top = k + 1, t
        elif t > top:
            top = t
        out[i] = k
    for i in range(b.shape[0]):  # untimed: the session of the latest timed stamp before
        if np.isfinite(b[i]):
            last = out[i]
        else:
            out[i] = last if any(np.isfinite(b[:i])) else (out[fin[0]] if fin else 0)
    return out


@pytest.mark.parametrize("rel", ["ardupilot/uob_2023-07-06_10-12-18_first1200k.bin",
                                 "ardupilot/pilot_0004.bin", "px4/sample_log_small.ulg"])
def test_flag_gps_on_real_fixes_and_with_jumps(data_dir, rel):
    g = load_log(data_dir / rel).gps
    args = [np.asarray(x, dtype=float) for x in (g.time, g.lat_deg, g.lon_deg, g.alt_m)]
    ft = np.asarray(g.fix_type)
    ref0 = flag_gps_reference(*args, ft)
    np.testing.assert_array_equal(flag_gps(*args, ft), ref0)
    lat = args[1].copy()
    rng = np.random.default_rng(5)
    for i in rng.choice(np.flatnonzero(ref0 == GPS_OK), 6):
        lat[i:i + int(rng.integers(1, 8))] += rng.choice([0.01, -0.03, 1e-5])
    args[1] = lat
    ref = flag_gps_reference(*args, ft)
    np.testing.assert_array_equal(flag_gps(*args, ft), ref)
    assert (ref == GPS_JUMP).any()


@pytest.mark.parametrize("seed", range(40))
def test_flag_gps_on_random_tracks(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 200))
    t = np.cumsum(rng.uniform(0.05, 1.0, n))
    speed = rng.choice([10.0, 140.0, 149.9999, 150.0, 400.0])  # m/s, at the threshold too
    step = speed * np.diff(t, prepend=t[0]) / 111_195.0
    lat = 47.0 + np.cumsum(step * rng.choice([1, -1], n))
    lon = np.full(n, 8.0) + rng.normal(0, 1e-6, n) * (seed % 2)
    alt = 400.0 + np.cumsum(rng.normal(0, 5.0, n))
    ft = rng.choice([3, 3, 3, 1, -1], n)
    if seed % 5 == 0:
        lat[n // 2] = np.nan
    np.testing.assert_array_equal(flag_gps(t, lat, lon, alt, ft),
                                  flag_gps_reference(t, lat, lon, alt, ft))


@pytest.mark.parametrize("seed", range(40))
def test_boot_sessions_on_random_clocks(seed):
    rng = np.random.default_rng(100 + seed)
    parts = []
    for _ in range(int(rng.integers(1, 4))):  # boots
        m = int(rng.integers(1, 60))
        parts.append(rng.uniform(0, 30) + np.cumsum(rng.uniform(0, 0.3, m)))
    b = np.concatenate(parts)
    if seed % 3 == 0:  # single bad stamps, falls of about min_drop_s
        b[rng.integers(0, b.shape[0], 3)] -= rng.choice([1.9, 2.0, 2.1, 50.0])
    if seed % 4 == 0:
        b[rng.integers(0, b.shape[0], 4)] = np.nan
    if seed % 5 == 0:  # a boot far from zero: no restart without a log header
        b[b.shape[0] // 2:] += 200.0
    np.testing.assert_array_equal(boot_sessions(b), boot_sessions_reference(b))
    restart = rng.random(b.shape[0]) < 0.3
    np.testing.assert_array_equal(boot_sessions(b, restart=restart),
                                  boot_sessions_reference(b, restart=restart))


def test_boot_sessions_on_real_stamps_and_two_logs(data_dir):
    from steadyaim.io.logs.dataflash_fast import read_records

    r = read_records(data_dir / "ardupilot/pilot_0004.bin")
    b = r.messages["ATT"]["TimeUS"] / 1e6
    np.testing.assert_array_equal(boot_sessions(b), np.zeros(b.shape[0], dtype=np.int64))
    two = np.concatenate([b, b[:50]])
    np.testing.assert_array_equal(boot_sessions(two), boot_sessions_reference(two))
    assert boot_sessions(two)[-1] == 1
