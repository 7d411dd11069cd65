"""IMU orientation (issues 12, 26): steadyaim.ahrs against VQF, x-io Fusion and the ahrs package.

Accuracy: every BROAD trial in ``../shared/data/imu/broad`` (18 trials; else the four in
tests/data/broad), 9D, every method with the same parameters for every trial (defaults;
Madgwick/Mahony at BROAD's best common gains), scored exactly as BROAD scores
(steadyaim.ahrs.broad_rmse), per trial, mean per class of motion and overall. The MEKF's
data-chosen defaults come from leave-one-trial-out tuning on these same trials
(benchmarks/ahrs_loo.py, docs/ahrs.md "Honest tuning"): these are in-sample scores.
Speed: per-sample time of a batch run over one trial and of one-sample update calls,
median of repeats, in the same run. VQF's batch and offline are C++ behind one call;
Fusion has no batch call (a Python loop over its C update); the ahrs package is pure
Python/numpy.

Goals (issue 26): per class, mean total and inclination RMSE at or below VQF's (online vs
online, offline vs offline); overall total >= 5 % below VQF's; batch per sample at or
below VQF's C++ batch; step() at or below VQF's update() + getQuat9D().
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from _timing import median_time, row

import steadyaim.ahrs as sa
from steadyaim.io.imu import load_broad

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared" / "data" / "imu" / "broad"
DATA = SHARED if SHARED.is_dir() else ROOT / "tests" / "data" / "broad"
SPEED_TRIAL = "07_undisturbed_fast_rotation_B.hdf5"
H = np.sqrt(0.5)


def _nwu_to_enu(q):
    return np.column_stack([H * (q[:, 0] - q[:, 3]), H * (q[:, 1] - q[:, 2]),
                            H * (q[:, 2] + q[:, 1]), H * (q[:, 3] + q[:, 0])])


def _fusion(t):
    import imufusion

    a = imufusion.Ahrs()
    s = imufusion.AhrsSettings()
    s.convention = imufusion.CONVENTION_ENU
    s.sample_rate = t.rate_hz
    s.gain = 0.5  # the settings of Fusion's own Python example
    s.gyroscope_range = 2000.0
    s.acceleration_rejection = 10.0
    s.magnetic_rejection = 10.0
    s.rejection_timeout = int(5 * t.rate_hz)
    a.set_settings(s)
    g, acc, m = np.rad2deg(t.gyr), t.acc / 9.80665, t.mag
    q = np.empty((t.n, 4))
    for i in range(t.n):
        a.update(g[i], acc[i], m[i])
        q[i] = a.get_quaternion()
    return q


def _ahrs_pkg(t, which, n=None):
    from ahrs.filters import Madgwick, Mahony

    n = t.n if n is None else n
    q0 = sa.quat_from_acc_mag(t.acc[0], t.mag[0])
    w, x, y, z = q0  # start where the others start (ENU -> the filters' NWU frame)
    q0 = np.array([H * (w + z), H * (x + y), H * (y - x), H * (z - w)])
    if which == "madgwick":
        f = Madgwick(gyr=t.gyr[:n], acc=t.acc[:n], mag=t.mag[:n], frequency=t.rate_hz,
                     gain=0.12, q0=q0)
    else:
        f = Mahony(gyr=t.gyr[:n], acc=t.acc[:n], mag=t.mag[:n], frequency=t.rate_hz,
                   k_P=2 * 0.74, k_I=2 * 0.0012, q0=q0)
    return _nwu_to_enu(f.Q)


def trial_class(name: str) -> str:
    """The class of motion of a BROAD trial, from its name (as benchmarks/ahrs_loo.py)."""
    from ahrs_loo import trial_class as tc

    return tc(name)


def run(quick: bool) -> list[dict]:
    import vqf

    trials = [load_broad(p) for p in sorted(DATA.glob("*.hdf5"))]
    methods = {
        "steadyaim mekf (default)": lambda t: sa.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz),
        "steadyaim mekf_offline": lambda t: sa.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz,
                                                        method="mekf_offline"),
        "VQF (defaults, online)": lambda t: vqf.VQF(1 / t.rate_hz).updateBatch(
            t.gyr, t.acc, t.mag)["quat9D"],
        "VQF offline": lambda t: vqf.offlineVQF(t.gyr, t.acc, t.mag, 1 / t.rate_hz,
                                                None)["quat9D"],
        "Fusion (imufusion, example settings)": _fusion,
        "steadyaim madgwick (beta 0.12)": lambda t: sa.estimate(
            t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, method="madgwick", beta=0.12),
        "steadyaim mahony (kp 0.74, ki 0.0012)": lambda t: sa.estimate(
            t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, method="mahony", kp=0.74, ki=0.0012),
        "steadyaim mahony, BROAD's start (their published runs)": lambda t: sa.estimate(
            t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, method="mahony", kp=0.74, ki=0.0012,
            q0=sa.broad_start_quaternion(t.acc[0], t.mag[0])),
        "ahrs package Madgwick (gain 0.12)": lambda t: _ahrs_pkg(t, "madgwick"),
    }
    out = []
    print(f"  accuracy: {len(trials)} BROAD trials in {DATA.name}/ (9D, RMSE in degrees: "
          "total / heading / inclination), mean per class of motion")
    per = {}
    for name, fn in methods.items():
        per[name] = {t.name: sa.broad_rmse(fn(t), t.opt_quat, t.movement) for t in trials}
    classes = {}
    for t in trials:
        classes.setdefault(trial_class(t.name), []).append(t.name)
    classes["all"] = [t.name for t in trials]
    keys = ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg")
    for c, names in classes.items():
        print(f"  -- {c} ({len(names)} trials)")
        for name in methods:
            m = [float(np.mean([per[name][n][k] for n in names])) for k in keys]
            print(f"     {name:<50s} {m[0]:6.3f} {m[1]:6.3f} {m[2]:6.3f}")
            out.append({"name": f"accuracy {name} [{c}]", "class": c, "trials": names,
                        **dict(zip(keys, m))})
    for name in methods:
        out.append({"name": f"accuracy {name} per trial", "per_trial": per[name]})
    for ours, theirs in (("steadyaim mekf (default)", "VQF (defaults, online)"),
                         ("steadyaim mekf_offline", "VQF offline")):
        for c, names in classes.items():
            a = [np.mean([per[ours][n][k] for n in names]) for k in keys]
            b = [np.mean([per[theirs][n][k] for n in names]) for k in keys]
            print(f"  {ours} / {theirs} [{c}]: total {a[0] / b[0]:.3f}, inclination "
                  f"{a[2] / b[2]:.3f} (goal <= 1; overall total <= 0.95)")

    t = next((x for x in trials if x.name + ".hdf5" == SPEED_TRIAL), trials[0])
    n = t.n
    rep = 3 if quick else 7
    print(f"  speed: trial {t.name} ({n} samples)")
    ts = {}
    ts["mekf"] = median_time(lambda: sa.AhrsFilter(rate_hz=t.rate_hz).run(t.gyr, t.acc, t.mag),
                             repeat=rep)
    ts["vqf"] = median_time(lambda: vqf.VQF(1 / t.rate_hz).updateBatch(t.gyr, t.acc, t.mag),
                            repeat=rep)
    ts["vqf_off"] = median_time(lambda: vqf.offlineVQF(t.gyr, t.acc, t.mag, 1 / t.rate_hz,
                                                       None), repeat=rep)
    ts["mekf_off"] = median_time(lambda: sa.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz,
                                                     method="mekf_offline"), repeat=rep)
    ts["madgwick"] = median_time(lambda: sa.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz,
                                                     method="madgwick"), repeat=rep)
    ts["mahony"] = median_time(lambda: sa.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz,
                                                   method="mahony"), repeat=rep)
    ts["fusion"] = median_time(lambda: _fusion(t), repeat=max(1, rep // 2))
    m = 5000
    ts["ahrs_madgwick"] = median_time(lambda: _ahrs_pkg(t, "madgwick", m), repeat=1) / m * n
    out.append(row("batch steadyaim mekf", ts["mekf"], per="trial", n=n,
                   ratio_vs_vqf=ts["mekf"] / ts["vqf"]))
    out.append(row("batch VQF (C++ updateBatch)", ts["vqf"], per="trial", n=n))
    out.append(row("batch steadyaim mekf_offline", ts["mekf_off"], per="trial", n=n,
                   ratio_vs_vqf_offline=ts["mekf_off"] / ts["vqf_off"]))
    out.append(row("batch VQF offline (C++)", ts["vqf_off"], per="trial", n=n))
    out.append(row("batch steadyaim madgwick", ts["madgwick"], per="trial", n=n))
    out.append(row("batch steadyaim mahony", ts["mahony"], per="trial", n=n))
    out.append(row("Fusion (Python loop over imufusion.update)", ts["fusion"], per="trial", n=n))
    out.append(row("ahrs package Madgwick (numpy)", ts["ahrs_madgwick"], per="trial", n=n))

    k = 20000 if not quick else 5000
    calls = _step_calls(t, k)
    tt = {name: median_time(fn, repeat=rep) / k for name, fn in calls.items()}
    vt = tt["vqf"]
    out.append(row("step() steadyaim mekf (one sample, Python call)", tt["step"],
                   per="call", ratio_vs_vqf=tt["step"] / vt))
    out.append(row("step_unchecked() steadyaim mekf (fast path)", tt["unchecked"],
                   per="call", ratio_vs_vqf=tt["unchecked"] / vt))
    out.append(row("step() steadyaim madgwick", tt["madgwick"], per="call",
                   ratio_vs_vqf=tt["madgwick"] / vt))
    out.append(row("VQF.update() + getQuat9D() (one sample)", vt, per="call"))
    return out


def _step_calls(t, k):
    """k one-sample calls each of steadyaim's step(), step_unchecked(), Madgwick's step()
    and VQF's update() + getQuat9D(), over the same rows (views made beforehand, so
    the loops time the calls, not the indexing)."""
    import vqf

    rows = list(zip(t.gyr[:k], t.acc[:k], t.mag[:k]))
    f = sa.AhrsFilter(rate_hz=t.rate_hz)
    fu = sa.AhrsFilter(rate_hz=t.rate_hz)
    fm = sa.AhrsFilter("madgwick", rate_hz=t.rate_hz, beta=0.12)
    v = vqf.VQF(1 / t.rate_hz)
    for x in (f, fu, fm):  # the first sample initialises Madgwick: time the steady state
        x.step(*rows[0])

    def step():
        st = f.step
        for g, a, m in rows:
            st(g, a, m)

    def unchecked():
        st = fu.step_unchecked
        for g, a, m in rows:
            st(g, a, m)

    def madgwick():
        st = fm.step
        for g, a, m in rows:
            st(g, a, m)

    def vqf_():
        up, get = v.update, v.getQuat9D
        for g, a, m in rows:
            up(g, a, m)
            get()

    return {"step": step, "unchecked": unchecked, "madgwick": madgwick, "vqf": vqf_}


def count_instructions(k: int = 20000, names=("step", "unchecked", "madgwick", "vqf")) -> dict:
    """Instructions per call, counted by valgrind's callgrind: independent of the load
    of a shared machine. Each variant runs in its own process (import, warm-up of every
    variant, then k calls); a process doing only the import and warm-up is the baseline,
    so the difference divided by k is the cost of one call, loop included."""
    import os
    import re
    import subprocess
    import sys
    import tempfile

    # valgrind emulates a CPU without AVX-512: numba must target the generic x86-64 (as
    # VQF's prebuilt wheel does), compiled natively first so valgrind loads it from
    # numba's cache instead of compiling under emulation
    env = {**os.environ, "NUMBA_CPU_NAME": "generic", "PYTHONHASHSEED": "0"}
    subprocess.run([sys.executable, __file__, "--count-child", "baseline", "1"], env=env,
                   check=True)
    counts = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("baseline", *names):
            cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/{name}.out",
                   sys.executable, __file__, "--count-child", name, str(k)]
            r = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
            counts[name] = int(re.search(r"Collected : (\d+)", r.stderr).group(1))
            print(f"  {name:<10s} {counts[name]:>14,d} instructions in all", flush=True)
    per = {n: (c - counts["baseline"]) / k for n, c in counts.items() if n != "baseline"}
    for n, c in per.items():
        vs = f"   ({c / per['vqf']:.2f} x VQF)" if "vqf" in per else ""
        print(f"  {n:<10s} {c:8.0f} instructions / call{vs}")
    return per


def _count_child(name: str, k: int) -> None:
    t = load_broad(DATA / SPEED_TRIAL)
    warm = _step_calls(t, 200)
    for fn in warm.values():
        fn()
    if name != "baseline":
        _step_calls(t, k)[name]()


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] == ["--count-child"]:
        _count_child(sys.argv[2], int(sys.argv[3]))
    elif sys.argv[1:2] == ["--steps"]:  # the one-sample calls only (seconds, not minutes)
        trial = load_broad(DATA / SPEED_TRIAL)
        tt = {n: median_time(fn, repeat=9) / 20000
              for n, fn in _step_calls(trial, 20000).items()}
        for n, x in tt.items():
            row(f"{n} (one sample)", x, per="call", ratio_vs_vqf=x / tt["vqf"])
    elif sys.argv[1:2] == ["--callgrind"]:
        count_instructions(int(sys.argv[2]) if len(sys.argv) > 2 else 20000,
                           *([tuple(sys.argv[3:])] if len(sys.argv) > 3 else []))
    else:
        raise SystemExit("usage: python benchmarks/bench_ahrs.py --steps | --callgrind "
                         "[K [NAME ...]]  (the timed benchmark: python benchmarks/run.py ahrs)")
