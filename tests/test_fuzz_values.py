"""Fuzz the value rules of issue 28 (docs/errors.md "Value limits"): one seeded generator
per class, each through the CLI *and* the public API, since one validation layer serves
both.

- class 4: a value the rest of the product refuses is refused here too (mount pitch
  beyond ±90° everywhere, exact degree reduction in the matrices, MAVLink ids, speeds,
  rates, t with dt, covariances, empty lists, a camera on its target, a negative range);
- class 5: inputs that would overflow the maths are refused before it runs, with the
  reason (never "non-finite number in the JSON output");
- class 11: the message names the option or the file (never int()'s or an internal
  parameter's name);
- class 12: the steady-state Riccati solution exists for badly scaled models (oracle:
  the Riccati recursion iterated to its fixed point), so ``budget --pipeline open_loop``
  runs on the presets;
- class 13: ``error_budget`` takes a preset name; other types are a TypeError.

Examples per test: STEADYAIM_FUZZ_EXAMPLES (default small); seeded (derandomize).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _fuzz import check_contract, fuzz_settings, run_cli
from hypothesis import given
from hypothesis import strategies as st

import steadyaim as sa
from steadyaim.analysis.budget import CONTRIBUTIONS

DATA = Path(__file__).parent / "data"
DJI = DATA / "dji" / "phantom4pro_flight_part1.csv"
BROAD = DATA / "broad" / "02_undisturbed_slow_rotation_B.hdf5"

#: A pitch beyond ±90° (degrees), as a user types it.
beyond_90 = st.floats(90.0, 1e6, exclude_min=True).map(lambda v: v * (1 if v % 2 < 1 else -1))
small = st.floats(-30.0, 30.0)


def _imu_csv(path: Path, *, gyro=0.01, ref=(1.0, 0.0, 0.0, 0.0), n=60, big_row=None) -> Path:
    """An IMU CSV at 100 Hz at rest (z up), optionally one gyro sample ``gyro``."""
    rows = ["time,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,ref_qw,ref_qx,ref_qy,ref_qz"]
    for i in range(n):
        g = gyro if i == big_row else 0.01
        rows.append(f"{i * 0.01:.2f},{g!r},0,0,0,0,9.81,{','.join(map(repr, ref))}")
    path.write_text("\n".join(rows) + "\n")
    return path


def _short_log(tmp: Path) -> Path:
    log = tmp / "dji.csv"
    if not log.exists():  # the first 120 rows: the same columns, a fast parse
        with open(DJI, encoding="utf-8") as f:
            log.write_text("".join(line for _, line in zip(range(121), f)))
    return log


# ---------------------------------------------------------------- class 4: refused alike


@fuzz_settings(15)
@given(yaw=small, pitch=beyond_90, roll=small, radians=st.booleans())
def test_mount_pitch_beyond_90_is_refused_by_every_entry(yaw, pitch, roll, radians):
    """Oracle: the CLI's ``--mount`` rule. Whatever refuses ``--mount y,p,r`` (exit 2
    naming it), sa.mount_matrix, sa.aim(mount=), sa.Aimer and replay refuse too."""
    r = run_cli(["aim", "--attitude", "0,0,0", "--target", "10,5", "--mount",
                 f"{yaw!r},{pitch!r},{roll!r}"], timeout=20)
    check_contract(r)
    assert r.rc == 2 and "--mount" in r.err
    if radians and abs(pitch) < 90.0 + 1e-9:  # ±π/2 has a 1e-12 rad margin (deg2rad(90))
        return
    m = tuple(math.radians(v) for v in (yaw, pitch, roll)) if radians else (yaw, pitch, roll)
    kw = dict(degrees=not radians)
    calls = [lambda: sa.mount_matrix(m, **kw),
             lambda: sa.aim(0.0, 0.0, 0.0, 0.1, 0.1, mount=m, **kw),
             lambda: sa.aim(np.zeros(2), 0.0, 0.0, 0.1, 0.1, mount=np.array(m), **kw),
             lambda: sa.Aimer(mount=m, **kw)]
    if radians:
        calls.append(lambda: sa.replay(_LOG, _TARGET, mount=m))
    for call in calls:
        with pytest.raises(ValueError, match="pitch"):
            call()


_LOG = None
_TARGET = None


@pytest.fixture(autouse=True, scope="module")
def _replay_log(tmp_path_factory):
    global _LOG, _TARGET
    _LOG = sa.load_log(_short_log(tmp_path_factory.mktemp("log")))
    _TARGET = (float(_LOG.lat_deg[0]), float(_LOG.lon_deg[0]), 0.0)
    yield


@fuzz_settings(5)
@given(pitch=beyond_90)
def test_scenario_and_sim_mount_pitch_beyond_90(pitch, tmp_path_factory):
    d = tmp_path_factory.mktemp("scn")
    from steadyaim.sim.scenario import preset_path

    text = preset_path("weak").read_text()
    p = d / "bad.toml"
    p.write_text(text.replace("angles_deg = [0.5, -0.3, 0.2]",
                              f"angles_deg = [0.5, {pitch!r}, 0.2]"))
    with pytest.raises(ValueError, match=r"mount\.angles_deg"):
        sa.load_scenario(p)
    r = run_cli(["serve", "--autopilot", "udpin:127.0.0.1:47311", "--gimbal", "sim",
                 "--sim-mount", f"0,{pitch!r},0", "--duration",
                 "0.1"], timeout=20)
    check_contract(r)
    assert r.rc == 2 and "--sim-mount" in r.err


@fuzz_settings(40)
@given(yaw=st.floats(-1e300, 1e300), pitch=st.floats(-1e300, 1e300),
       roll=st.floats(-1e300, 1e300))
def test_matrices_reduce_degrees_exactly(yaw, pitch, roll):
    """Oracle: exact integer arithmetic (a float >= 2**53 is an integer), as the CLI."""

    def exact(x):
        return math.fmod(x, 360.0) if abs(x) < 2**53 else float(int(x) % 360)

    ref = sa.attitude_matrix(exact(yaw), exact(pitch), exact(roll), degrees=True)
    np.testing.assert_allclose(sa.attitude_matrix(yaw, pitch, roll, degrees=True), ref,
                               atol=1e-12)
    np.testing.assert_allclose(sa.attitude_matrix(np.array([yaw]), pitch, roll,
                                                  degrees=True)[0], ref, atol=1e-12)
    p90 = math.copysign(min(abs(exact(pitch)), 90.0), exact(pitch))
    np.testing.assert_allclose(sa.mount_matrix((yaw, p90, roll), degrees=True),
                               sa.attitude_matrix(exact(yaw), p90, exact(roll), degrees=True),
                               atol=1e-12)


_BAD_INT = st.one_of(st.sampled_from(["0", "256", "-1", "1000", "65536"]),
                     st.integers(256, 10**6).map(str), st.integers(-10**6, 0).map(str))
_BAD_SPEED = st.sampled_from(["1e308", "1e300", "1e-300", "0", "-1", "1e5"])
_BAD_RATE = st.sampled_from(["1e308", "1e-300", "1e7", "1e-9"])


@fuzz_settings(6)
@given(sysid=_BAD_INT, speed=_BAD_SPEED)
def test_mavlink_ids_and_speeds(sysid, speed, tmp_path_factory):
    """``--sysid`` is 1..255 and ``--speed`` within 1e-3..1e4 for every --mavlink
    command; refused before anything is sent (udpout to the discard port)."""
    log = _short_log(tmp_path_factory.mktemp("mv"))
    url = "udpout:127.0.0.1:9"
    for argv, opt in ((["simulate", "weak", "--duration", "0.1", "--mavlink", url, "--speed",
                        "1000", "--sysid", sysid], "--sysid"),
                      (["replay", log, "--target", "gimbal", "--mavlink", url, "--speed",
                        speed], "--speed")):
        r = run_cli(argv, timeout=20)
        check_contract(r)
        assert r.rc == 2 and opt in r.err, r


@fuzz_settings(4)
@given(rate=_BAD_RATE)
def test_ahrs_rate_out_of_range(rate, tmp_path_factory):
    p = _imu_csv(tmp_path_factory.mktemp("ahrs") / "imu.csv")
    r = run_cli(["ahrs", p, "--rate", rate, "--json"], timeout=30)
    check_contract(r)
    assert r.rc == 2 and "--rate" in r.err


@fuzz_settings(20)
@given(n=st.integers(3, 30), dt=st.floats(1e-3, 1.0),
       model=st.sampled_from(["paper", "cv", "adaptive"]))
def test_filter_angles_t_with_dt_is_refused(n, dt, model):
    z = np.zeros((n, 1))
    t = np.arange(n) * dt
    with pytest.raises(ValueError, match="not both"):
        sa.filter_angles(z, model=model, t=t, dt=dt)


_COV_BAD = st.one_of(
    st.floats(-1e3, -1e-6).map(lambda v: np.diag([v, 1e-6, 1e-6])),
    st.just(np.diag([np.nan, 1e-6, 1e-6])),
    st.just(np.diag([np.inf, 1e-6, 1e-6])),
    st.floats(1e-3, 1.0).map(lambda v: np.array([[1e-6, v, 0], [v, 1e-6, 0], [0, 0, 1e-6]])),
)


@fuzz_settings(30)
@given(which=st.sampled_from(["attitude_cov", "body_cov", "mount_cov", "position_cov",
                              "latency_std", "servo_std", "target_range"]),
       cov=_COV_BAD, scalar=st.sampled_from([-1.0, -1e-9, math.nan, math.inf, -math.inf]))
def test_pointing_covariance_refuses_impossible_errors(which, cov, scalar):
    kw = dict(attitude_cov=np.diag([1e-6] * 3), attitude_rates=[[0.1, 0.0, 0.0]],
              latency_std=0.01, position_cov=np.eye(3), target_range=100.0)
    if which.endswith("_cov"):
        kw[which] = cov
    elif which == "target_range" and scalar == math.inf:
        return  # inf: "very far", the documented default
    else:
        kw[which] = scalar
    with pytest.raises(ValueError, match=which):
        sa.pointing_covariance([0.1, 0.05, 0.0], target=(0.3, 0.1), **kw)


@fuzz_settings(8)
@given(value=st.sampled_from(["", " ", ",", "a,a", "yaw,yaw", "yaw,", ",pitch"]))
def test_empty_and_repeated_names(value, tmp_path_factory):
    d = tmp_path_factory.mktemp("cols")
    p = d / "in.csv"
    p.write_text("time,yaw,pitch\n0,1,2\n0.1,1.1,2.1\n0.2,1.2,2.2\n")
    r = run_cli(["filter", p, "--columns", value, "--json"], timeout=20)
    check_contract(r)
    assert r.rc == 2 and "--columns" in r.err
    q = d / "unnamed.csv"
    q.write_text("time,yaw,\n0,1,2\n0.1,1.1,2.1\n0.2,1.2,2.2\n")
    r = run_cli(["filter", q, "--json"], timeout=20)
    check_contract(r)
    assert r.rc == 2 and "empty header name" in r.err


@pytest.mark.parametrize("value", ["", " "])
@pytest.mark.parametrize("opt", ["--latency-sweep", "--sensors"])
def test_empty_option_values_are_errors_not_off(opt, value):
    r = run_cli(["budget", "weak", "--seeds", "1", "--duration", "0.05", "--pipeline",
                 "open_loop", opt, value, "--json"], timeout=30)
    check_contract(r)
    assert r.rc == 2 and opt in r.err


@fuzz_settings(20)
@given(lat=st.floats(-60, 60), lon=st.floats(-170, 170), alt=st.floats(0, 3000),
       e=st.floats(-50, 50), n=st.floats(-50, 50), u=st.floats(-50, 50),
       eps=st.floats(0.0, 1e-3))
def test_camera_on_its_target_is_refused(lat, lon, alt, e, n, u, eps):
    """The lever arm (level, heading North: body x, y, z = E, N, U) puts the camera within
    1 mm of the target: no direction exists, so the answer is an error, never noise."""
    import pymap3d

    tl = pymap3d.enu2geodetic(e, n, u, lat, lon, alt)
    r = run_cli(["aim", "--attitude", "0,0,0", "--position", f"{lat!r},{lon!r},{alt!r}",
                 "--target-geodetic", ",".join(repr(float(x)) for x in tl), "--lever-arm",
                 f"{e + eps!r},{n!r},{u!r}", "--json"], timeout=20)
    check_contract(r)
    assert r.rc == 2 and "--lever-arm" in r.err and "coincides" in r.err


@fuzz_settings(10)
@given(bad=st.sampled_from([-1.0, 0.0, -1e300, math.nan, -math.inf]))
def test_look_points_range_must_be_positive(bad):
    with pytest.raises(ValueError, match="max_range_m"):
        sa.gimbal_look_points(_LOG, max_range_m=bad)


# ---------------------------------------------------------------- class 5: no overflow


_HUGE = st.one_of(st.floats(1.01e7, 1e308), st.floats(-1e308, -1.01e7),
                  st.sampled_from([1e308, -1e308, 1.7976931348623157e308]))


@fuzz_settings(25)
@given(h=_HUGE, where=st.sampled_from(["target", "position", "arm"]), axis=st.integers(0, 2))
def test_overflowing_geodesy_is_refused_with_the_reason(h, where, axis):
    pos, tgt, arm = ["40", "10", "100"], ["40.001", "10", "0"], ["0", "0", "0"]
    {"target": tgt, "position": pos, "arm": arm}[where][2 if where != "arm" else axis] = repr(h)
    opt = {"target": "--target-geodetic", "position": "--position", "arm": "--lever-arm"}[where]
    r = run_cli(["aim", "--attitude", "0,0,0", "--position", ",".join(pos),
                 "--target-geodetic", ",".join(tgt), "--lever-arm", ",".join(arm), "--json"],
                timeout=20)
    check_contract(r)
    assert r.rc == 2 and opt in r.err and "1e+07" in r.err
    with pytest.raises(ValueError, match="alt|lever_arm"):
        lat = 40.0
        args = [lat, 10.0, 100.0, 40.001, 10.0, 0.0]
        kw = {}
        if where == "arm":
            a = np.zeros(3)
            a[axis] = h
            kw = dict(lever_arm_body=a, C_body_from_geo=np.eye(3))
        else:
            args[2 if where == "position" else 5] = h
        sa.target_direction_geodetic(*args, degrees=True, **kw)


@fuzz_settings(6)
@given(g=st.one_of(st.floats(1.01e5, 1e308), st.floats(-1e308, -1.01e5)),
       zero_ref=st.booleans())
def test_ahrs_overflowing_inputs(g, zero_ref, tmp_path_factory):
    d = tmp_path_factory.mktemp("ahrs5")
    if zero_ref:
        p = _imu_csv(d / "zero_ref.csv", ref=(0.0, 0.0, 0.0, 0.0))
    else:
        p = _imu_csv(d / "gyro.csv", gyro=g, big_row=20)
    r = run_cli(["ahrs", p, "--json"], timeout=60)
    check_contract(r)
    assert r.rc == 2 and p.name in r.err
    assert ("quaternion" in r.err) if zero_ref else ("gyr" in r.err and "limit" in r.err)


@fuzz_settings(10)
@given(t0=st.one_of(st.floats(1.01e10, 1e300), st.floats(-1e300, -1.01e10)),
       step=st.floats(1e-3, 1.0), model=st.sampled_from(["cv", "paper"]))
def test_filter_on_huge_time_stamps(t0, step, model, tmp_path_factory):
    d = tmp_path_factory.mktemp("ft")
    p = d / "t.csv"
    ts = [t0 * (1 + 1e-15 * k) if abs(t0) > 1e15 else t0 + k * step for k in range(5)]
    ts = sorted(set(ts))
    p.write_text("time,yaw\n" + "".join(f"{t!r},{k * 0.1:.2f}\n" for k, t in enumerate(ts)))
    r = run_cli(["filter", p, "--model", model, "--json"], timeout=30)
    check_contract(r)
    assert r.rc == 2 and "t.csv" in r.err and "time" in r.err
    with pytest.raises(ValueError, match="time stamp"):
        sa.filter_angles(np.zeros((len(ts), 1)), model=model, t=np.array(ts))


# ---------------------------------------------------------------- class 11: name the input


@fuzz_settings(4)
@given(seed=st.integers(0, 2**32 - 1))
def test_damaged_hdf5_names_the_file(seed, tmp_path_factory):
    """Byte flips in the data of a BROAD trial: exit 0, or exit 2 naming the file."""
    d = tmp_path_factory.mktemp("h5")
    raw = bytearray(BROAD.read_bytes())
    rnd = np.random.default_rng(seed)
    for i in rnd.integers(4096, len(raw), 300):
        raw[i] ^= 0xFF
    p = d / "damaged.hdf5"
    p.write_bytes(bytes(raw))
    r = run_cli(["ahrs", p, "--json"], timeout=60)
    check_contract(r, names=[str(p), p.name])


@fuzz_settings(8)
@given(port=st.one_of(st.sampled_from(["p", "", "0", "65536", "-1", "8786x", "1e3"]),
                      st.text("abcxyz_-", min_size=1, max_size=5)))
def test_scheduler_port_is_named(port, tmp_path_factory):
    d = tmp_path_factory.mktemp("sch")
    (d / "logs").mkdir(exist_ok=True)
    r = run_cli(["fleet", d / "logs", "--target", "1,2,3", "--out", d / "out", "--scheduler",
                 f"tcp://h:{port}"], timeout=20)
    check_contract(r)
    assert r.rc == 2 and "--scheduler" in r.err and "int()" not in r.err


@fuzz_settings(4)
@given(cmd=st.sampled_from(["filter", "ahrs", "replay"]), limit=st.integers(256, 4096))
def test_full_disk_names_the_output(cmd, limit, tmp_path_factory):
    """A write that fails after its file was opened (the kernel's EFBIG under a file-size
    limit, as ENOSPC on a full disk: an OSError without a file name) names --out."""
    import resource
    import signal

    d = tmp_path_factory.mktemp("full")
    if cmd == "filter":
        p = d / "in.csv"
        p.write_text("time,yaw\n" + "".join(f"{k * 0.1:.1f},{k * 0.01:.3f}\n"
                                             for k in range(2000)))
        argv = ["filter", p]
    elif cmd == "ahrs":
        argv = ["ahrs", _imu_csv(d / "imu.csv", n=300)]
    else:
        argv = ["replay", _short_log(d), "--target", "gimbal"]
    check_contract(run_cli([*argv, "--out", d / "warm.csv"], timeout=60))  # imports, JIT
    old = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a signal
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, old[1]))
    try:
        r = run_cli([*argv, "--out", d / "out.csv"], timeout=30)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, old)
        signal.signal(signal.SIGXFSZ, handler)
    check_contract(r)
    assert r.rc == 2 and "--out" in r.err


@fuzz_settings(10)
@given(progress=st.sampled_from([5, "yes", 1.5, True, [1], object()]))
def test_load_log_progress_is_the_callers(progress):
    with pytest.raises(TypeError, match="progress"):
        sa.load_log(DJI, progress=progress)


@fuzz_settings(10)
@given(which=st.integers(0, 2), bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_attitude_errors_name_the_angle(which, bad):
    """Not the elementary rotations' internal alpha/beta/gamma."""
    args = [0.1, 0.2, 0.3]
    args[which] = bad
    with pytest.raises(ValueError, match=("yaw", "pitch", "roll")[which]):
        sa.attitude_matrix(*args)


# ---------------------------------------------------------------- class 12: the Riccati


def _doubling(Phi, H, Q, R, iters=80):
    """The oracle: the structure-preserving doubling algorithm (E. K.-W. Chu, H.-Y. Fan,
    W.-W. Lin, "A structure-preserving doubling algorithm for continuous-time algebraic
    Riccati equations", LAA 396, 2005; its discrete form), no QZ and no scaling: the
    ``H_k`` of the doubling converge quadratically to the stabilising solution."""
    n = Phi.shape[0]
    A, G, X = Phi.T.copy(), H.T @ np.linalg.solve(R, H), Q.copy()
    for _ in range(iters):
        W = np.eye(n) + G @ X
        WA, WG = np.linalg.solve(W, A), np.linalg.solve(W, G)
        X_new = X + A.T @ X @ WA
        G, A = G + A @ WG @ A.T, A @ WA
        G, X_new = 0.5 * (G + G.T), 0.5 * (X_new + X_new.T)
        if np.abs(X_new - X).max() <= 1e-15 * np.abs(X_new).max():
            return X_new
        X = X_new
    return X


@fuzz_settings(25)
@given(dt=st.floats(1e-3, 0.1), lr=st.floats(-14, -2), lq=st.floats(-8, 2),
       lg=st.floats(-9, -3), gyro=st.booleans())
def test_steady_state_of_badly_scaled_models(dt, lr, lq, lg, gyro):
    """An angle measured almost perfectly (R down to 1e-14 rad²) next to process noise of
    1e2: scipy's QZ used to fail; the scaled solve equals the recursion's fixed point."""
    kw = dict(gyro_r=10.0**lg) if gyro else {}
    p = sa.cv_params(dt, accel_psd=10.0**lq, r=10.0**lr, k=3, **kw)
    ss = sa.steady_state(p)
    Phi, H = np.asarray(p.Phi), np.asarray(p.H)
    P = _doubling(Phi, H, np.asarray(p.Qd), np.asarray(p.R))
    np.testing.assert_allclose(ss.P_prior, P, rtol=0, atol=1e-9 * np.abs(P).max())
    # the stabilising solution: the steady filter's error dynamics contract
    A = (np.eye(p.n) - np.asarray(ss.K) @ H) @ Phi
    assert np.abs(np.linalg.eigvals(A)).max() < 1.0


@fuzz_settings(8)
@given(preset=st.sampled_from(["weak", "strong"]),
       off=st.sets(st.sampled_from(CONTRIBUTIONS), max_size=3))
def test_steady_state_of_every_budget_case(preset, off):
    """The models the budget builds (a preset with sources switched off; with the attitude
    noise off an angle is measured to 1e-6 rad beside rates of 1e-5 (rad/s)²): each
    steady state exists and equals the doubling algorithm's."""
    from steadyaim.analysis.budget import switch_off
    from steadyaim.analysis.closed_loop import default_kalman

    scn, _ = switch_off(sa.preset_scenario(preset), sorted(off) + ["attitude_noise"])
    p = default_kalman(sa.simulate_flight(scn, seed=0, duration=0.05))
    ss = sa.steady_state(p)
    P = _doubling(*(np.asarray(a) for a in (p.Phi, p.H, p.Qd, p.R)))
    np.testing.assert_allclose(ss.P_prior, P, rtol=0, atol=1e-9 * np.abs(P).max())


@pytest.mark.parametrize("preset", ["weak", "strong"])
def test_budget_open_loop_runs_on_the_presets(preset):
    r = run_cli(["budget", preset, "--pipeline", "open_loop", "--seeds", "1", "--duration",
                 "0.2", "--json"], timeout=60)
    check_contract(r)
    assert r.rc == 0, r.err
    b = json.loads(r.out)
    assert b["pipeline"] == "open_loop" and b["rms_mrad"] > 0


# ---------------------------------------------------------------- class 13: preset names


_BUDGETS: dict = {}


@fuzz_settings(10)
@given(scn=st.one_of(st.sampled_from(["weak", "strong"]), st.sampled_from(
    [3, None, 1.5, b"weak", ["weak"], {"name": "weak"}, Path("weak")]),
    st.text(max_size=8).filter(lambda s: s not in ("weak", "strong"))))
def test_error_budget_takes_a_preset_name(scn):
    """A preset name runs; another string is a ValueError listing the presets; any other
    type a TypeError (never an AttributeError from deep inside)."""
    from steadyaim.analysis.budget import latency_table

    kw = dict(seeds=[0], duration=0.05, pipeline="open_loop")
    if scn in ("weak", "strong"):
        if scn not in _BUDGETS:  # each preset runs once (about 1 s)
            _BUDGETS[scn] = sa.error_budget(scn, **kw)
        assert _BUDGETS[scn]["scenario"] == scn
        return
    with pytest.raises(ValueError if isinstance(scn, str) else TypeError, match="preset"):
        sa.error_budget(scn, **kw)
    with pytest.raises(ValueError if isinstance(scn, str) else TypeError, match="preset"):
        latency_table(scn, [0.0], seeds=[0], duration=0.05)
