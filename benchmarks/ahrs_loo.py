"""Leave-one-trial-out tuning of the MEKF's data-chosen parameters on the shared BROAD trials
(issue 26).

Every parameter that was chosen by looking at BROAD scores is in ``GRID`` (a few values
each); everything else keeps its a-priori default (docs/ahrs.md). For every grid point the
MEKF (online) and its offline smoother run on every trial once; then, for each trial, the
grid point with the lowest mean total RMSE over the *other* trials is chosen and the left-out
trial is scored with it (the leave-one-out score). The in-sample score uses the grid point
that is best over all trials. VQF 2.1 (defaults, online and offline) runs on the same trials
in the same process as the reference. Per class of motion (the trial names' class) and
overall, in degrees (BROAD's RMSE, ``steadyaim.ahrs.broad_rmse``).

    PYTHONPATH=src python benchmarks/ahrs_loo.py [--data DIR] [--cache FILE] [--out FILE]

``--data`` defaults to ``../shared/data/imu/broad`` (else ``tests/data/broad``); ``--cache``
keeps per-grid-point scores (rerunning only what is missing, keyed by the grid point and the
commit); ``--out`` writes the result record (benchmarks/results/ format). One process, one
core: a few minutes for the 18 shared trials.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import steadyaim.ahrs as sa  # noqa: E402
from steadyaim.io.imu import load_broad  # noqa: E402

D = math.pi / 180.0
#: The data-chosen parameters and their candidate values (the defaults are in the grid).
GRID = {
    "mag_corr_time": [1.5, 3.0],
    "mag_corrects_bias": [0.0, 1.0],
    "mag_offset_tau": [0.0, 20.0],
    "mag_heading_th": [0.0, 10.0 * D],
    "mag_min_undisturbed": [0.0, 0.5],
    "vel_tau": [3.0, 6.0],
    "mag_offset_noise": [0.005, 0.01],
}
#: Classes of motion, by the substring of the trial's name.
CLASSES = ("slow_rotation", "fast_rotation", "slow_translation", "fast_translation",
           "tapping", "stationary_magnet", "attached_magnet")
KEYS = ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg")
METHODS = ("mekf", "mekf_offline")


def trial_class(name: str) -> str:
    for c in CLASSES:
        if c in name:
            return c
    return "other"


def data_dir(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    shared = ROOT / "../shared/data/imu/broad"
    return shared if shared.is_dir() else ROOT / "tests/data/broad"


def grid_points() -> list[dict]:
    return [dict(zip(GRID, v)) for v in itertools.product(*GRID.values())]


def _commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _score(t, method: str, ov: dict) -> dict:
    q = sa.estimate(t.gyr, t.acc, t.mag, rate_hz=t.rate_hz, method=method, **ov)
    return sa.broad_rmse(q, t.opt_quat, t.movement)


def vqf_scores(trials) -> dict:
    import vqf

    out = {}
    for t in trials:
        on = vqf.VQF(1.0 / t.rate_hz).updateBatch(t.gyr, t.acc, t.mag)["quat9D"]
        off = vqf.offlineVQF(t.gyr, t.acc, t.mag, 1.0 / t.rate_hz, None)["quat9D"]
        out[t.name] = {"mekf": sa.broad_rmse(on, t.opt_quat, t.movement),
                       "mekf_offline": sa.broad_rmse(off, t.opt_quat, t.movement)}
    return out


def loo(scores: dict, names: list[str], method: str) -> tuple[dict, dict, dict]:
    """(left-out scores per trial, the chosen grid point per left-out trial, in-sample
    scores with the grid point best over all trials). ``scores[key][method][trial]``."""
    keys = list(scores)
    tot = np.array([[scores[k][method][n]["total_rmse_deg"] for n in names] for k in keys])
    out, chosen = {}, {}
    for j, n in enumerate(names):
        others = np.delete(tot, j, axis=1).mean(axis=1)
        best = keys[int(np.argmin(others))]
        out[n] = scores[best][method][n]
        chosen[n] = json.loads(best)
    best_all = keys[int(np.argmin(tot.mean(axis=1)))]
    return out, chosen, {"grid_point": json.loads(best_all),
                         "scores": {n: scores[best_all][method][n] for n in names}}


def class_means(per_trial: dict, names: list[str]) -> dict:
    out = {}
    groups = {c: [n for n in names if trial_class(n) == c] for c in CLASSES}
    groups = {c: g for c, g in groups.items() if g}
    groups["all"] = names
    for c, g in groups.items():
        out[c] = {k: float(np.mean([per_trial[n][k] for n in g])) for k in KEYS}
        out[c]["trials"] = len(g)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--cache")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    paths = sorted(data_dir(args.data).glob("*.hdf5"))
    trials = [load_broad(p) for p in paths]
    names = [t.name for t in trials]
    commit = _commit()
    cache_path = Path(args.cache) if args.cache else None
    cache = json.loads(cache_path.read_text()) if cache_path and cache_path.exists() else {}
    scores = {}
    for ov in grid_points():
        key = json.dumps(ov, sort_keys=True)
        ck = f"{commit} {key}"
        if ck in cache and set(cache[ck]["mekf"]) >= set(names):
            scores[key] = cache[ck]
            continue
        scores[key] = {m: {t.name: _score(t, m, ov) for t in trials} for m in METHODS}
        cache[ck] = scores[key]
        if cache_path:
            cache_path.write_text(json.dumps(cache))
        a = np.mean([scores[key]["mekf"][n]["total_rmse_deg"] for n in names])
        b = np.mean([scores[key]["mekf_offline"][n]["total_rmse_deg"] for n in names])
        print(f"  {key}  online {a:.3f}  offline {b:.3f}", flush=True)
    ref = vqf_scores(trials)
    record = {"grid": GRID, "trials": names, "methods": {}}
    for m in METHODS:
        left_out, chosen, ins = loo(scores, names, m)
        vq = {n: ref[n][m] for n in names}
        rec = {"loo": class_means(left_out, names), "in_sample": class_means(ins["scores"], names),
               "vqf": class_means(vq, names), "in_sample_grid_point": ins["grid_point"],
               "loo_chosen": chosen, "loo_per_trial": left_out}
        record["methods"][m] = rec
        vname = "VQF online" if m == "mekf" else "VQF offline"
        print(f"\n{m}: mean RMSE (deg) total / inclination; leave-one-out, in-sample, {vname}")
        print(f"  in-sample grid point: {ins['grid_point']}")
        for c in rec["loo"]:
            lo, ii, v = rec["loo"][c], rec["in_sample"][c], rec["vqf"][c]
            print(f"  {c:<18s} ({lo['trials']:2d})  LOO {lo['total_rmse_deg']:5.2f} / "
                  f"{lo['inclination_rmse_deg']:4.2f}   in-sample {ii['total_rmse_deg']:5.2f} / "
                  f"{ii['inclination_rmse_deg']:4.2f}   {vname} {v['total_rmse_deg']:5.2f} / "
                  f"{v['inclination_rmse_deg']:4.2f}   LOO/VQF "
                  f"{lo['total_rmse_deg'] / v['total_rmse_deg']:.3f} / "
                  f"{lo['inclination_rmse_deg'] / v['inclination_rmse_deg']:.3f}")
        picks = {json.dumps(v, sort_keys=True) for v in chosen.values()}
        print(f"  distinct grid points chosen over the {len(names)} folds: {len(picks)}")
    if args.out:
        from run import _loadavg, _machine

        full = {"machine": _machine(), "load_average_after": _loadavg(),
                "command": "PYTHONPATH=src python " + " ".join(["benchmarks/ahrs_loo.py",
                                                                *(argv or sys.argv[1:])]),
                "results": {"ahrs_loo": record}}
        Path(args.out).write_text(json.dumps(full, indent=2) + "\n")
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
