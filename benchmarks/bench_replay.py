"""Replay: parse time per shared log, and aim + filter throughput after parsing.

Parse: ``steadyaim.io.logs.load_log`` against reading the same file with the raw
library loop a user would write (``pyulog.ULog`` on all topics; pymavlink
``recv_match`` over every record; ``csv.DictReader`` for the DJI CSV), for every
log in the repository's ``tests/data`` (so a fresh clone runs the same files).

After parsing, per attitude sample: target line of sight from the WGS-84
positions, the Kalman filter over the attitude (yaw, pitch, roll), eqs. 15-19 with a
mount for the raw and the filtered attitude — ``steadyaim.analysis.replay.geodetic_los``
+ ``replay_angles`` — against the same chain written with pymap3d, scipy ``Rotation``
and filterpy's ``KalmanFilter`` (a per-sample Python loop), both at the same N: 10^3
and 10^6 samples (10^3 and 10^4 with ``--quick``), the DJI flight tiled. The
alternative's 10^6 run takes tens of seconds, so it is timed once (``repeats`` in the
row).

Issue 16.6, replay's filter stage (the paper model on the attitude (yaw, pitch, roll)
of 10^5 samples; goal >= 500x FilterPy, <= 1.5x the bare kernel): the stage function
``replay_angles`` calls (``_filter_stage``: the attitude into one (N, 3) array and
``steadyaim.estimation.attitude.filter_attitude`` on it), with ``dt`` and with the time
stamps ``replay`` passes, in rounds interleaved with the bare kernel on the same
attitudes; FilterPy's predict()+update() loop on the same attitudes; and, as a
cross-check, ``replay_angles`` with filter="paper" minus filter="none" (the filter plus
the second aim, of the filtered attitude).
"""

from __future__ import annotations

import csv
import io
import time
from contextlib import redirect_stderr, redirect_stdout
from functools import partial
from pathlib import Path

import numpy as np
from _timing import median_time, row

from steadyaim.analysis.replay import geodetic_los, replay_angles
from steadyaim.geometry.rotations import mount_matrix
from steadyaim.io.logs import detect_format, load_log

ROOT = Path(__file__).resolve().parents[1]
TARGET = (55.5073, 10.7178, 21.17)
MOUNT = (0.01, -0.02, 0.015)


def _logs() -> list[Path]:
    found = sorted((ROOT / "tests/data").glob("*/*"))
    return [p for p in found if p.suffix in (".ulg", ".bin", ".tlog", ".csv", ".log")]


def _raw_read(p: Path) -> None:
    fmt = detect_format(p)
    sink = io.StringIO()
    if fmt == "ulog":
        from pyulog import ULog

        ULog(str(p))
    elif fmt == "dataflash":
        from pymavlink import DFReader

        with redirect_stdout(sink), redirect_stderr(sink):
            # the text form (.log) has its own reader; the binary one reads it as junk
            cls = DFReader.DFReader_text if p.suffix.lower() == ".log" else DFReader.DFReader_binary
            m = cls(str(p))
            while m.recv_match() is not None:
                pass
    elif fmt == "tlog":
        from pymavlink import mavutil

        with redirect_stdout(sink), redirect_stderr(sink):
            m = mavutil.mavmmaplog(str(p))
            while m.recv_match() is not None:
                pass
    else:
        with open(p, newline="") as f:
            for _ in csv.DictReader(f):
                pass


def _filterpy_chain(lat, lon, alt, yaw, pitch, roll, L3, dt):
    """pymap3d LOS + a filterpy CV Kalman filter on the attitude per sample + scipy
    rotations for the raw and the filtered attitude (what replay_angles does)."""
    import pymap3d
    from filterpy.kalman import KalmanFilter
    from scipy.spatial.transform import Rotation

    e, n, u = pymap3d.geodetic2enu(*TARGET, lat, lon, alt)
    az0 = np.arctan2(e, n)
    el0 = np.arctan2(u, np.hypot(e, n))
    I0 = np.stack([np.sin(az0) * np.cos(el0), np.cos(az0) * np.cos(el0), np.sin(el0)], -1)
    kf = KalmanFilter(dim_x=6, dim_z=3)
    f1 = np.array([[1.0, dt], [0.0, 1.0]])
    kf.F = np.kron(np.eye(3), f1)
    kf.H = np.zeros((3, 6))
    kf.H[[0, 1, 2], [0, 2, 4]] = 1.0
    q = np.deg2rad(np.sqrt(1e3)) ** 2
    kf.Q = np.kron(np.eye(3), q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]))
    kf.R = np.eye(3) * np.deg2rad(0.3) ** 2
    z = np.stack([np.unwrap(yaw), pitch, roll], axis=-1)
    kf.x = np.array([z[0, 0], 0.0, z[0, 1], 0.0, z[0, 2], 0.0])
    att = np.empty((z.shape[0], 3))
    for i in range(z.shape[0]):
        kf.predict()
        kf.update(z[i])
        att[i] = kf.x[0], kf.x[2], kf.x[4]
    out = []
    for a in (np.stack([yaw, pitch, roll], -1), att):
        body_to_geo = Rotation.from_euler("ZXY", np.stack([-a[:, 0], a[:, 1], a[:, 2]], -1))
        v = (Rotation.from_matrix(L3) * body_to_geo.inv()).apply(I0)
        out.append((np.arctan2(v[:, 0], v[:, 1]), np.arcsin(np.clip(v[:, 2], -1, 1))))
    return out


def _chain(lat, lon, alt, yaw, pitch, roll, L3, dt, filt):
    """What replay() does after parsing: LOS from positions, the attitude filter, eqs.
    15-19 of the raw and the filtered attitude."""
    taz, tel, _ = geodetic_los(lat, lon, alt, *TARGET)
    return replay_angles(yaw, pitch, roll, taz, tel, mount=L3, filter=filt, dt=dt)


def run(quick: bool) -> list[dict]:
    rows: list[dict] = []
    repeat = 3 if quick else 5
    print("  parse (load_log vs raw library read of every record):")
    for p in _logs():
        t0 = time.perf_counter()
        log = load_log(p)
        first = time.perf_counter() - t0
        t_sa = median_time(partial(load_log, p), repeat=repeat, warmup=0)
        t_raw = median_time(partial(_raw_read, p), repeat=max(1, repeat - 2), warmup=0)
        name = f"parse {p.parent.name}/{p.name} ({len(log)} att. samples)"
        rows.append(
            row(
                name,
                t_sa,
                per="file",
                raw_read_s=t_raw,
                first_call_s=first,
                size_mb=p.stat().st_size / 1e6,
            )
        )

    base = load_log(ROOT / "tests/data/dji/phantom4pro_flight_part1.csv")
    L3 = mount_matrix(MOUNT)
    dt = float(np.median(np.diff(base.time)))
    print("  after parsing: geodetic LOS + aim (eqs. 15-19) + filter, per sample:")
    for n in (10**3, 10**4) if quick else (10**3, 10**6):
        reps = -(-n // len(base))
        cols = [
            np.ascontiguousarray(np.tile(a, reps)[:n])
            for a in (base.lat_deg, base.lon_deg, base.alt_m, base.yaw, base.pitch, base.roll)
        ]
        number = 20 if n == 10**3 else 1
        t_cv = None
        for filt in ("none", "paper", "cv"):
            t = median_time(partial(_chain, *cols, L3, dt, filt), repeat=repeat, number=number)
            t_cv = t if filt == "cv" else t_cv
            rows.append(row(f"aim+filter={filt} n={n}", t, n=n, samples_per_s=n / t))
        # the alternative chain: pymap3d + scipy + filterpy (Python loop), the same n
        alt_repeat = max(1, repeat - 2) if n <= 10**4 else 1
        t_alt = median_time(
            partial(_filterpy_chain, *cols, L3, dt), repeat=alt_repeat, number=1,
            warmup=1 if n <= 10**4 else 0,
        )
        rows.append(
            row(
                f"pymap3d+scipy+filterpy cv n={n}",
                t_alt,
                n=n,
                samples_per_s=n / t_alt,
                ratio_vs=t_alt / t_cv,
                repeats=alt_repeat,
            )
        )
    rows += _filter_stage(base, L3, dt, quick)
    return rows


def _filter_stage(base, L3, dt, quick: bool) -> list[dict]:
    """Issue 16.6 for replay: the filter stage of ``replay_angles`` (its function
    ``_filter_stage``, the exact code replay runs: the attitude filter) against FilterPy and
    the bare kernel on the same (n, 3) attitudes, all at the same n, in interleaved rounds
    (the ratio is the median of the per-round ratios); with ``dt`` and with the time stamps
    ``t`` that ``replay()`` passes. Cross-check: replay_angles with filter="paper" minus
    filter="none" (the filter and the aim of the filtered attitude; a difference of two
    times, so noisier)."""
    from bench_kalman import _bare, _fp_loop, _rounds

    from steadyaim.analysis.replay import _filter_stage as stage_fn
    from steadyaim.estimation.kalman import paper_params, paper_state

    n = 2 * 10**4 if quick else 10**5
    reps = -(-n // len(base))
    cols = [np.ascontiguousarray(np.tile(a, reps)[:n])
            for a in (base.yaw, base.pitch, base.roll)]
    taz = np.full(n, np.radians(30.0))
    tel = np.full(n, np.radians(-20.0))
    ts = np.arange(n) * dt
    repeat = 5 if quick else 31
    z = np.ascontiguousarray(np.stack(cols, axis=1))
    params, state = paper_params(3), paper_state(z[0])  # what filter_angles(model="paper") uses
    t_fp = median_time(partial(_fp_loop, params, state, z), repeat=1, warmup=0)
    r = _rounds({
        "dt": partial(stage_fn, *cols, "paper", dt=dt),
        "t": partial(stage_fn, *cols, "paper", t=ts),
        "bare": _bare(params, state, z),
        "none": partial(replay_angles, *cols, taz, tel, mount=L3, filter="none", t=ts),
        "paper": partial(replay_angles, *cols, taz, tel, mount=L3, filter="paper", t=ts),
    }, repeat)
    t_bare = float(np.median(r["bare"]))
    out = []
    for label in ("dt", "t"):
        stage = float(np.median(r[label]))
        q25, ratio, q75 = (float(q) for q in np.percentile(r[label] / r["bare"], [25, 50, 75]))
        print(f"  replay filter stage (paper attitude, {label}=), n={n}: "
              f"{stage / n * 1e9:.1f} ns/sample, {t_fp / stage:.0f}x FilterPy, {ratio:.2f}x the "
              f"bare kernel (quartiles {q25:.2f}-{q75:.2f}; {t_bare / n * 1e9:.1f} ns/sample in "
              f"the same rounds)")
        out.append(row(f"replay filter stage (paper attitude, {label}=) n={n}", stage, n=n,
                       x_filterpy=t_fp / stage, x_bare_kernel=ratio, x_bare_kernel_q25=q25,
                       x_bare_kernel_q75=q75))
    diff = float(np.median(r["paper"] - r["none"]))
    out.append(row(f"replay_angles paper minus none (t=) n={n}", max(diff, 1e-12), n=n,
                   x_filterpy=t_fp / max(diff, 1e-12),
                   x_bare_kernel=float(np.median((r["paper"] - r["none"]) / r["bare"]))))
    return out + [row(f"bare kernel paper (n, 3) n={n}", t_bare, n=n),
                  row(f"FilterPy predict()+update() paper (n, 3) n={n}", t_fp, n=n)]
