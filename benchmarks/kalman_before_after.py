"""The Kalman package of an older revision against the current one, in one process.

``python benchmarks/kalman_before_after.py [ROUNDS] [REV]``: extracts the whole
``src/steadyaim/estimation/kalman`` package of git revision REV (default 96100a6,
main before the kernels were generated from one template, issue 21) into a cache
directory outside the package (``$XDG_CACHE_HOME/steadyaim-bench``, so its
compiled kernels are reused by the next run), as the package ``oldkalman_<REV>``
(its imports of itself rewritten; ``steadyaim._validate``, ``steadyaim.geometry``
and the rest come from the current tree). Then, on the same data, it times old and
new in ROUNDS interleaved rounds (default 15; the order alternates per round) and
prints per case the median time of each, the median of the per-round ratios
new/old with its quartiles, and the largest difference of the outputs.
"""
from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time

import numpy as np

import steadyaim.estimation.kalman as N

ROUNDS = int(sys.argv[1]) if len(sys.argv) > 1 else 15
REV = sys.argv[2] if len(sys.argv) > 2 else "96100a6"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = "src/steadyaim/estimation/kalman"


def extract(rev: str) -> str:
    """Write REV's kalman package as ``oldkalman_<rev>`` (unchanged files are not
    rewritten, so numba's cache of them stays valid); returns the module name."""
    name = "oldkalman_" + re.sub(r"\W", "_", rev)
    base = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")),
                        "steadyaim-bench")
    dest = os.path.join(base, name)
    os.makedirs(dest, exist_ok=True)
    files = subprocess.run(["git", "ls-tree", "--name-only", f"{rev}:{PKG}"], cwd=ROOT,
                           check=True, capture_output=True, text=True).stdout.split()
    for f in (f for f in files if f.endswith(".py")):
        text = subprocess.run(["git", "show", f"{rev}:{PKG}/{f}"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
        text = re.sub(r"\bsteadyaim\.estimation\.kalman\b", name, text)
        path = os.path.join(dest, f)
        if not os.path.exists(path) or open(path).read() != text:
            with open(path, "w") as fh:
                fh.write(text)
    sys.path.insert(0, base)
    return name


O = __import__(extract(REV))
DT = 0.01
RAD = math.radians


def data(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    truth = np.radians([120.0, 60.0, 80.0]) + 0.02 * np.sin(2 * np.pi * 0.2 * t)[:, None]
    return truth + rng.normal(0, RAD(0.3), (n, 3))


Z = data(10**5)
ZD = np.degrees(Z)
ZG = np.concatenate([Z, np.random.default_rng(3).normal(0, RAD(0.5), Z.shape)], axis=1)
DTS = np.random.default_rng(4).uniform(0.5, 1.5, len(Z)) * DT
T = np.cumsum(DTS)


def cases(M):
    """name -> (function returning the output to compare, steps per call)."""
    def cv(g=None):
        return M.cv_params(DT, accel_psd=RAD(1.0) ** 2 * 1e3, r=RAD(0.3) ** 2, gyro_r=g)

    s_cv = M.KalmanState(np.concatenate([[a, 0.0] for a in Z[0]]),
                         np.diag([RAD(0.3) ** 2, RAD(30) ** 2] * 3))
    sp = M.paper_state([120.2, 60.1, 80.0], degrees=True)

    def run(p, s, Zc, dec=True, **kw):
        kf = M.KalmanFilter(p, s, decompose=dec)
        return lambda: kf.run(Zc, **kw).x  # the state advances; the work per call is the same

    def steps(p, s, z, n=2000, dec=True):
        def f():
            kf = M.KalmanFilter(p, s, decompose=dec)
            for _ in range(n):
                x = kf.step(z)
            return x
        return f

    cvp, cvg, paper = cv(), cv(RAD(0.5) ** 2), M.paper_params()
    res = M.KalmanFilter(cvp, s_cv).run(Z[:10**4])
    x0 = [120.2, 60.1, 80.0]
    return {
        "filter_angles paper, degrees, 1e5x3": (
            lambda: M.filter_angles(ZD, model="paper", x0=x0, degrees=True), len(Z)),
        "filter_angles cv, t=, degrees, 1e5x3": (
            lambda: M.filter_angles(ZD, model="cv", t=T, degrees=True), len(Z)),
        "filter_angles adaptive, 1e4x3": (
            lambda: M.filter_angles(Z[:10**4], model="adaptive"), 10**4),
        "run paper": (run(paper, sp, Z), len(Z)),
        "run paper + gate": (run(M.paper_params(gate=1e6), sp, Z), len(Z)),
        "run cv": (run(cvp, s_cv, Z), len(Z)),
        "run cv, time-stamped dt=dts": (run(cvp, s_cv, Z, dt=DTS), len(Z)),
        "run cv + gyro": (run(cvg, s_cv, ZG), len(Z)),
        "run general 3x3 (decompose=False), 1e4": (run(paper, sp, Z[:10**4], False), 10**4),
        "run adaptive, 1e4": (run(M.adaptive_params(), sp, Z[:10**4]), 10**4),
        "step paper (2000 calls)": (steps(paper, sp, Z[100]), 2000),
        "step cv (2000 calls)": (steps(cvp, s_cv, Z[100]), 2000),
        "step general 3x3 (2000 calls)": (steps(paper, sp, Z[100], dec=False), 2000),
        "rts_smooth cv, 1e4": (lambda: M.rts_smooth(cvp, res)[0], 10**4),
    }


def main():
    co, cn = cases(O), cases(N)
    print(f"old: {REV} ({O.__file__}), new: {N.__file__}; {ROUNDS} interleaved rounds")
    print(f"{'case':42s} {'old':>10s} {'new':>10s} {'new/old':>8s} {'(quartiles)':>13s}"
          f" {'max|diff|':>9s}   (median per step)")
    rows = {}
    for name in co:
        fo, n = co[name]
        fn, _ = cn[name]
        diff = float(np.max(np.abs(np.asarray(fo()) - np.asarray(fn()))))  # also the warm-up
        to, tn = [], []
        for r in range(ROUNDS):
            for f, acc in ((fo, to), (fn, tn)) if r % 2 == 0 else ((fn, tn), (fo, to)):
                t0 = time.perf_counter()
                f()
                acc.append((time.perf_counter() - t0) / n)
        to, tn = np.array(to), np.array(tn)
        q25, q50, q75 = np.percentile(tn / to, [25, 50, 75])
        mo, mn = np.median(to), np.median(tn)
        unit, s = ("ns", 1e9) if mo < 1e-6 else ("µs", 1e6)
        print(f"{name:42s} {mo * s:7.1f} {unit} {mn * s:7.1f} {unit} {q50:8.3f} "
              f"({q25:.2f}-{q75:.2f}) {diff:9.1e}")
        rows[name] = dict(old_s=mo, new_s=mn, ratio=q50, q25=q25, q75=q75, max_abs_diff=diff)
    return rows


if __name__ == "__main__":
    main()
