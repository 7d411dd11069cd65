"""Where should replay filter: the attitude before aiming, or the turntable angles after?

Accuracy (not speed) of the two placements on the shared real logs, for the paper's
model and the constant-velocity model:

* ``before`` — what ``steadyaim.analysis.replay.replay`` does: the attitude filtered
  (``filter_attitude``, the batch form of the stepper's ``AttitudeFilter``), then aimed;
* ``after`` — what replay did before: aim the raw attitude, then filter the turntable
  (azimuth, pitch) with ``filter_angles`` (the azimuth dropped on singular rows).

References (angles between turntable lines of sight, deg, over the valid rows after the
first 2 s): the unfiltered command (``raw``); the RTS-smoothed (offline, two-sided)
attitude aimed (``rts_att``); the RTS-smoothed turntable angles (``rts_tt``); for the
DJI flight, the log's own recorded gimbal direction (``gimbal``: the command of each
chain turned back into ENU through the logged attitude and compared with the gimbal's
recorded earth-frame line of sight, :func:`steadyaim.analysis.replay.gimbal_error`,
with the targets at the gimbal's own look points). ``lag`` is the time shift (s) of the
filtered line of sight that best matches the raw one; ``jitter`` the RMS second
difference of the line of sight (deg per sample²), raw shown for scale.

Run from the repository root::

    PYTHONPATH=src python benchmarks/replay_filter_placement.py [--json]

It reads ``../shared/data`` (the shared full logs) when present, else ``tests/data``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pymap3d

from steadyaim.analysis.replay import gimbal_error, gimbal_look_points, replay
from steadyaim.estimation.attitude import filter_attitude
from steadyaim.estimation.kalman import filter_angles
from steadyaim.geometry.aiming import aim, los_vector
from steadyaim.io.logs import load_log

ROOT = Path(__file__).resolve().parents[1]
LOGS = ["px4/sample_log_small.ulg", "px4/sample.ulg", "px4/roboto_test.ulg",
        "ardupilot/pilot_0004.bin", "ardupilot/center_0003.bin",
        "ardupilot/uob_2023-07-06_10-12-18.bin", "dji/phantom4pro_flight_part1.csv"]
MODELS = ("paper", "cv")
SKIP_S = 2.0


def _path(name: str) -> Path | None:
    for base in (ROOT / "../shared/data", ROOT / "tests/data"):
        p = base / name
        if p.exists():
            return p
    return None


def _target(log):
    """A fixed ground point 40 m north of the first valid position, 10 m below it."""
    i = int(np.flatnonzero(log.position_valid)[0])
    lat, lon, alt = pymap3d.enu2geodetic(0.0, 40.0, -10.0, log.lat_deg[i], log.lon_deg[i],
                                         log.alt_m[i])
    return float(lat), float(lon), float(alt)


def _after(log, res, model):
    """The old placement: filter the aimed turntable angles (per boot session)."""
    az, el = res.azimuth, res.pitch
    azf, elf = np.full(len(log), np.nan), np.full(len(log), np.nan)
    smooth_az, smooth_el = azf.copy(), elf.copy()
    for s in np.unique(res.session):
        rows = res.session == s
        v = res.valid[rows]
        if not v.any():
            continue
        z = np.c_[np.where(res.singular[rows] | ~v, np.nan, az[rows]), el[rows]]
        if not np.isfinite(z[:, 0]).any():
            z[:, 0] = 0.0
        f = filter_angles(z, model=model, t=log.time[rows], wrap=True)
        sm = filter_angles(z, model=model, t=log.time[rows], wrap=True, smooth=True)
        azf[rows], elf[rows] = np.where(v, f[:, 0], np.nan), np.where(v, f[:, 1], np.nan)
        smooth_az[rows] = np.where(v, sm[:, 0], np.nan)
        smooth_el[rows] = np.where(v, sm[:, 1], np.nan)
    return (azf, elf), (smooth_az, smooth_el)


def _rts_attitude(log, res, model, mount=(0.0, 0.0, 0.0)):
    """The RTS-smoothed attitude, aimed like the raw one (per boot session)."""
    az, el = np.full(len(log), np.nan), np.full(len(log), np.nan)
    for s in np.unique(res.session):
        rows = res.session == s
        v = res.valid[rows]
        if not v.any():
            continue
        att = filter_attitude(np.c_[log.yaw[rows], log.pitch[rows], log.roll[rows]],
                              model=model, t=log.time[rows], smooth=True)
        r = aim(att[v, 0], att[v, 1], att[v, 2], res.target_azimuth[rows][v],
                res.target_pitch[rows][v], mount=mount, sequence=log.euler_sequence)
        idx = np.flatnonzero(rows)[v]
        az[idx], el[idx] = r[0], r[1]
    return az, el


def _sep(a, b, ok):
    """Angle between the turntable lines of sight (azimuth, pitch) a and b on rows ok, deg."""
    va, vb = los_vector(a[0][ok], a[1][ok]), los_vector(b[0][ok], b[1][ok])
    return np.rad2deg(np.arccos(np.clip(np.sum(va * vb, -1), -1, 1)))


def _rms(x):
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def _lag(t, filt, raw, ok):
    """Shift (s) of the filtered line of sight that best matches the raw one."""
    idx = np.flatnonzero(ok)
    v_f, v_r = los_vector(filt[0][idx], filt[1][idx]), los_vector(raw[0][idx], raw[1][idx])
    tt = t[idx]
    best = (np.inf, 0.0)
    for tau in np.arange(0.0, 3.001, 0.02):
        inside = tt + tau <= tt[-1]
        shifted = np.stack([np.interp(tt[inside] + tau, tt, v_f[:, k]) for k in range(3)], -1)
        c = np.sum(shifted * v_r[inside], -1) / np.linalg.norm(shifted, axis=-1)
        e = _rms(np.rad2deg(np.arccos(np.clip(c, -1, 1))))
        best = min(best, (e, float(tau)))
    return best[1]


def _jitter(a, ok):
    idx = np.flatnonzero(ok)
    cont = np.flatnonzero((np.diff(idx) == 1)[1:] & (np.diff(idx) == 1)[:-1])
    v = los_vector(a[0][idx], a[1][idx])
    d2 = v[cont + 2] - 2 * v[cont + 1] + v[cont]
    return _rms(np.rad2deg(np.linalg.norm(d2, axis=-1)))


def measure(log, target, model, *, gimbal_ref: bool = False) -> dict:
    res = replay(log, target, filter=model)
    raw = (res.azimuth, res.pitch)
    before = (res.azimuth_filtered, res.pitch_filtered)
    after, rts_tt = _after(log, res, model)
    rts_att = _rts_attitude(log, res, model)
    ok = res.valid & (log.time >= log.time[res.valid][0] + SKIP_S)
    out: dict = {"rows": int(ok.sum())}
    for name, f in (("before", before), ("after", after)):
        d = {ref: _rms(_sep(f, r, ok)) for ref, r in
             (("raw", raw), ("rts_att", rts_att), ("rts_tt", rts_tt))}
        d["lag_s"] = _lag(log.time, f, raw, ok)
        d["jitter"] = _jitter(f, ok)
        if gimbal_ref:
            fake = dataclasses.replace(res, azimuth=f[0], pitch=f[1])
            d["gimbal"] = _rms(np.rad2deg(gimbal_error(log, fake))[ok])
        out[name] = d
    out["raw_jitter"] = _jitter(raw, ok)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    results = {}
    for name in LOGS:
        p = _path(name)
        if p is None:
            continue
        log = load_log(p)
        if log.position_valid.sum() < 100:
            continue
        cases = [("fixed target", _target(log), False)]
        if log.gimbal is not None and log.gimbal.frame == "earth":
            lat, lon, alt, _ok = gimbal_look_points(log)
            cases.append(("gimbal look points", (lat, lon, alt), True))
        for label, target, gref in cases:
            for model in MODELS:
                key = f"{name} | {label} | {model}"
                results[key] = measure(log, target, model, gimbal_ref=gref)
                if not args.json:
                    r = results[key]
                    print(f"{key}  ({r['rows']} rows; raw jitter {r['raw_jitter']:.4f})")
                    for way in ("before", "after"):
                        d = r[way]
                        extra = f"  gimbal {d['gimbal']:.3f}" if "gimbal" in d else ""
                        print(f"   {way:6s}  vs raw {d['raw']:.3f}  vs rts_att "
                              f"{d['rts_att']:.3f}  vs rts_tt {d['rts_tt']:.3f}  lag "
                              f"{d['lag_s']:.2f} s  jitter {d['jitter']:.4f}{extra}")
    if args.json:
        print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
