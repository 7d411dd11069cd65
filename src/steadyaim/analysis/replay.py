"""Replay a flight log: the turntable angles that would have kept a ground point in view.

For every attitude sample of a :class:`~steadyaim.io.logs.FlightLog` with a usable
position, the line of sight to the target is formed in the local ENU frame at
the aircraft (WGS-84), turned into azimuth/pitch (eq. 15) and carried through
the body attitude and the mount into turntable azimuth and pitch
(eqs. 16-19, :func:`steadyaim.geometry.aiming.aim`).

Where replay filters: with ``filter=`` the **body attitude** is filtered before aiming
(:func:`steadyaim.estimation.attitude.filter_attitude`, the batch form of the stepper's
:class:`~steadyaim.estimation.attitude.AttitudeFilter`): the Kalman model (eqs. 20-30,
Table 1) is one of the INS angle noise, not of the line of sight's motion. Measured
against filtering the turntable angles on the shared logs: docs/replay.md#where-the-filter-runs.

For logs with a recorded gimbal attitude (ArduPilot ``MNT``, MAVLink
``GIMBAL_DEVICE_ATTITUDE_STATUS`` / ``MOUNT_STATUS``, PX4
``gimbal_device_attitude_status``, DJI ``GIMBAL.*``) that the loader could put in
the geographic frame, :func:`recorded_gimbal_error` is the real pointing error of
the gimbal against the target, reported next to steadyaim's command,
:func:`gimbal_look_points` intersects the recorded line of sight with the ground
plane, and :func:`gimbal_error` compares any replay with the recorded gimbal
direction. A body-frame record is put over the ground at each row's own time and
heading (:func:`_gimbal_on_attitude_times`).

A log with several boot sessions (the autopilot restarted) is replayed session by
session: the filter starts afresh in each, on the log's one timeline. CSV and
figures of a replay are in :mod:`steadyaim.report.replay`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from steadyaim._validate import (
    check_geodetic_arrays,
    check_range_m,
    finite_number,
    geodetic_point,
)
from steadyaim.conventions import DEFAULT_SEQUENCE
from steadyaim.geometry.aiming import aim, aim_pair, geodetic_los, los_vector
from steadyaim.geometry.rotations import angle_between, mount_matrix, wrap_angle
from steadyaim.io.logs import FlightLog
from steadyaim.io.logs._series import sample_interval

__all__ = [
    "FILTERS",
    "ReplayResult",
    "replay",
    "replay_angles",
    "geodetic_los",
    "gimbal_look_points",
    "gimbal_error",
    "recorded_gimbal_error",
    "describe_log",
    "replay_warnings",
]

#: ``filter=`` choices of :func:`replay` (``"none"`` or a :mod:`steadyaim.estimation.kalman` model).
FILTERS = ("none", "paper", "cv", "adaptive")

def _span(a) -> dict:
    """``{"min", "max"}`` of an array (NaN ignored), as floats."""
    return {"min": float(np.nanmin(a)), "max": float(np.nanmax(a))}


def _error_stats(err_rad) -> dict:
    """``samples, rms, p95, max`` (deg) of the finite entries of an angle-error series."""
    e = np.rad2deg(np.asarray(err_rad, dtype=np.float64))
    e = e[np.isfinite(e)]
    if not e.size:
        return {"samples": 0}
    return {
        "samples": int(e.size),
        "rms": float(np.sqrt(np.mean(e**2))),
        "p95": float(np.percentile(e, 95)),
        "max": float(np.max(e)),
    }


def replay_angles(
    yaw,
    pitch,
    roll,
    target_azimuth,
    target_pitch,
    *,
    mount=(0.0, 0.0, 0.0),
    filter: str = "none",
    dt: float | None = None,
    filter_params: dict | None = None,
    sequence: str = DEFAULT_SEQUENCE,
    t=None,
):
    """Turntable angles for a batch of attitudes and target directions, raw and filtered.

    The work of :func:`replay` after parsing (what the benchmark times). The filtered
    angles aim the **filtered attitude** (:func:`_filter_stage`) along the same, unfiltered,
    line of sight as the raw angles (eqs. 15-19), both in one compiled pass
    (:func:`~steadyaim.geometry.aiming.aim_pair`).

    Parameters
    ----------
    yaw, pitch, roll : ndarray, shape (N,)
        Body attitude in ``sequence`` (a ``FlightLog``'s ``euler_sequence``), rad.
        NaN rows are dropouts of the filter (and must not be valid rows).
    target_azimuth, target_pitch : ndarray, shape (N,)
        ENU line of sight to the target, rad. NaN rows are not aimed (invalid); the
        filter still takes their attitude.
    mount : (3,) angles (rad, zxy) or (3, 3) ``C_turntable_from_body``
    filter : {"none", "paper", "cv", "adaptive"}
    dt : float, optional
        Sample time for the ``"cv"`` model, s (uniform sampling).
    t : ndarray, shape (N,), optional
        Sample times, s, strictly increasing: the filter takes time-stamped input
        (the ``"cv"`` model steps by each interval, Φ(dt), Q(dt); ``"paper"`` and
        ``"adaptive"`` are per step by definition, Table 1). Overrides ``dt``.
    filter_params : dict, optional
        The model's parameters in radians (``q``, ``r``, ``p0``, ``gate``,
        ``accel_psd``, ...), of the attitude angles.

    Returns
    -------
    azimuth, pitch_tt, azimuth_filtered, pitch_filtered : ndarray, shape (N,)
        rad; NaN on invalid rows. Azimuth in ``(-π, π]``.
    singular : ndarray, shape (N,), bool
        Line of sight along the turntable z axis (azimuth undefined, reported 0), for
        the raw attitude.
    """
    if filter not in FILTERS:
        raise ValueError(f"filter must be one of {', '.join(FILTERS)}; got {filter!r}")
    ta = np.asarray(target_azimuth, dtype=np.float64)
    tp = np.asarray(target_pitch, dtype=np.float64)
    valid = np.isfinite(ta) & np.isfinite(tp)
    # the valid rows once for both aims: all of them as a slice (no copies), else an index
    rows = slice(None) if valid.all() else np.flatnonzero(valid)
    los = (ta[rows], tp[rows])
    n = ta.shape[0]
    raw = (yaw, pitch, roll)
    if filter == "none" or not valid.any():
        ((az, el, sing),) = _aim_rows((raw,), los, rows, n, mount, sequence)
        return az, el, az.copy(), el.copy(), sing
    try:
        att = _filter_stage(yaw, pitch, roll, filter, dt=dt, t=t, filter_params=filter_params,
                            sequence=sequence)
    except ValueError:
        _aim_rows((raw,), los, rows, n, mount, sequence)  # the raw attitude's error first
        raise
    # both attitudes along the one line of sight in one compiled pass (aim_pair)
    (az, el, sing), (azf, elf, _) = _aim_rows(
        (raw, (att[:, 0], att[:, 1], att[:, 2])), los, rows, n, mount, sequence)
    return az, el, azf, elf, sing


def _aim_rows(attitudes, los, rows, n, mount, sequence):
    """``[(azimuth, pitch, singular)]`` of eqs. 15-19 for each (yaw, pitch, roll) of
    ``attitudes`` (one: :func:`aim`; two: :func:`aim_pair`, one pass) on ``rows`` of the
    (N,) attitudes along ``los`` (the (target azimuth, pitch) of those rows); NaN and False
    elsewhere."""
    def run(atts):
        if len(atts) == 1:
            return (aim(*atts[0], *los, mount=mount, sequence=sequence),)
        return aim_pair(*atts, *los, mount=mount, sequence=sequence)

    if isinstance(rows, slice):
        return [(np.asarray(r[0]), np.asarray(r[1]), np.asarray(r.singular))
                for r in run(attitudes)]
    out = []
    for _ in attitudes:
        out.append((np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool)))
    if rows.size:
        res = run([tuple(np.asarray(a)[rows] for a in att) for att in attitudes])
        for (az, el, sing), r in zip(out, res):
            az[rows], el[rows], sing[rows] = r[0], r[1], r.singular
    return out


#: filter_angles keywords the filter stage sets itself (not for ``filter_params``).
_STAGE_OWN = frozenset({"model", "dt", "t", "x0", "degrees", "return_std", "smooth", "unwrap",
                        "wrap", "out", "rates", "gyro", "gyro_r", "sequence"})


def _filter_stage(yaw, pitch, roll, filter: str, *, dt=None, t=None, filter_params=None,
                  sequence: str = DEFAULT_SEQUENCE) -> np.ndarray:
    """The filter stage of :func:`replay_angles` (separate so that the benchmark times it):
    the (N, 3) attitude filtered in place by
    :func:`~steadyaim.estimation.attitude.filter_attitude`, each angle in (-π, π]."""
    from steadyaim.estimation.attitude import filter_attitude

    own = set(filter_params or {}) & _STAGE_OWN
    if own:
        raise ValueError(f"filter_params: {', '.join(sorted(own))} set by replay itself; only "
                         "the model's parameters (q, r, p0, gate, ...) go there")
    z = np.stack([np.asarray(a, dtype=np.float64) for a in (yaw, pitch, roll)], axis=1)
    kw = dict(model=filter, sequence=sequence, out=z, **(filter_params or {}))
    if t is not None:
        return filter_attitude(z, t=t, **kw)
    return filter_attitude(z, dt=dt, **kw)


@dataclass
class ReplayResult:
    """Turntable angles over a replayed log (all angles rad, NaN where ``valid`` is false).

    Attributes
    ----------
    time : ndarray, shape (N,)
        s, the log's clock.
    lat_deg, lon_deg, alt_m : ndarray, shape (N,)
        Platform position used.
    valid : ndarray, shape (N,), bool
        A usable position (and target) existed; the angle columns are finite.
    azimuth, pitch : ndarray, shape (N,)
        Turntable azimuth (clockwise from the turntable's forward axis) and pitch.
    azimuth_filtered, pitch_filtered : ndarray, shape (N,)
    singular : ndarray, shape (N,), bool
    target_azimuth, target_pitch, range_m : ndarray, shape (N,)
        Line of sight to the target in ENU.
    target_lat_deg, target_lon_deg, target_alt_m : ndarray, shape (N,)
    filter : str
    gimbal_error : ndarray, shape (N,) or None
        Angle between the replayed line of sight and the log's measured gimbal
        direction (earth- or body-frame record), rad.
    recorded_gimbal_error : ndarray, shape (N,) or None
        Angle between the recorded gimbal's line of sight (geographic frame) and
        the line of sight to the target, rad: how far the real gimbal pointed off
        the target while steadyaim's command (``azimuth``, ``pitch``) points at it.
    recorded_gimbal_source : str
    alt_source, session : ndarray, shape (N,)
        Where each position's altitude came from; boot session of each row.
    """

    time: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    valid: np.ndarray
    azimuth: np.ndarray
    pitch: np.ndarray
    azimuth_filtered: np.ndarray
    pitch_filtered: np.ndarray
    singular: np.ndarray
    target_azimuth: np.ndarray
    target_pitch: np.ndarray
    range_m: np.ndarray
    target_lat_deg: np.ndarray
    target_lon_deg: np.ndarray
    target_alt_m: np.ndarray
    body_yaw: np.ndarray
    body_pitch: np.ndarray
    body_roll: np.ndarray
    filter: str = "none"
    gimbal_error: np.ndarray | None = None
    warnings: list = field(default_factory=list)
    recorded_gimbal_error: np.ndarray | None = None
    recorded_gimbal_source: str = ""
    recorded_gimbal_devices: list = field(default_factory=list)
    alt_source: np.ndarray | None = None
    session: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def summary(self) -> dict:
        """Rows, valid rows, time span, angle ranges (deg) and rates (Hz, deg/s)."""
        v = self.valid
        out: dict = {
            "rows": len(self),
            "valid_rows": int(v.sum()),
            "singular_rows": int((self.singular & v).sum()),
            "filter": self.filter,
        }
        if len(self):
            out["time_start_s"] = float(self.time[0])
            out["time_end_s"] = float(self.time[-1])
            out["time_span_s"] = float(self.time[-1] - self.time[0])
        if len(self) > 1:
            out["sample_rate_hz"] = float(1.0 / sample_interval(self.time))
        if v.any():
            rates = {}
            for name in ("azimuth", "pitch", "azimuth_filtered", "pitch_filtered"):
                a = getattr(self, name)
                out[f"{name}_deg"] = _span(np.rad2deg(a[v]))
                r = np.rad2deg(_angle_rates(self.time, a, v, wrap=name.startswith("azimuth")))
                if r.size:
                    rates[name] = {"rms_deg_s": float(np.sqrt(np.mean(r**2))),
                                   "max_abs_deg_s": float(np.max(np.abs(r)))}
            out["range_m"] = _span(self.range_m[v])
            out["angle_rates"] = rates
            if self.filter != "none":
                d_az = np.rad2deg(wrap_angle(self.azimuth_filtered[v] - self.azimuth[v]))
                d_el = np.rad2deg(self.pitch_filtered[v] - self.pitch[v])
                ok = ~self.singular[v]
                out["filter_minus_raw_rms_deg"] = {
                    "azimuth": float(np.sqrt(np.mean(d_az[ok] ** 2))) if ok.any() else None,
                    "pitch": float(np.sqrt(np.mean(d_el**2))),
                }
        if self.gimbal_error is not None:
            g = np.rad2deg(self.gimbal_error[np.isfinite(self.gimbal_error)])
            out["gimbal_error_deg"] = (
                {"samples": int(g.size), "median": float(np.median(g)), "max": float(np.max(g))}
                if g.size
                else {"samples": 0}
            )
        if self.recorded_gimbal_error is not None:
            out["recorded_gimbal_error_deg"] = dict(
                _error_stats(self.recorded_gimbal_error), source=self.recorded_gimbal_source
            )
            if len(self.recorded_gimbal_devices) > 1:
                out["recorded_gimbal_devices"] = self.recorded_gimbal_devices
        if self.alt_source is not None and v.any():
            src, cnt = np.unique(self.alt_source[v], return_counts=True)
            out["alt_source_rows"] = {str(k): int(c) for k, c in zip(src, cnt)}
        if self.session is not None and len(self):
            out["sessions"] = int(np.unique(self.session).size)
        return out


def _angle_rates(t, a, valid, *, wrap: bool) -> np.ndarray:
    idx = np.flatnonzero(valid)
    if idx.size < 2:
        return np.empty(0)
    da = np.diff(a[idx])
    if wrap:
        da = wrap_angle(da)
    dt = np.diff(t[idx])
    contiguous = np.diff(idx) == 1
    ok = contiguous & (dt > 0)
    return da[ok] / dt[ok]


def replay(
    log: FlightLog,
    target,
    *,
    mount=(0.0, 0.0, 0.0),
    filter: str = "none",
    filter_params: dict | None = None,
    position=None,
) -> ReplayResult:
    """Turntable azimuth and pitch that keep ``target`` in view at every attitude sample.

    Parameters
    ----------
    log : FlightLog
    target : (lat_deg, lon_deg, alt_m)
        Target position; each element a scalar or an array of ``len(log)``
        (a moving target, or the look points of :func:`gimbal_look_points`).
        Altitude in the log's datum (MSL, see ``log.meta``).
    mount : (3,) or (3, 3)
        ``C_turntable_from_body`` as zxy angles (rad) or a matrix.
    filter : {"none", "paper", "cv", "adaptive"}
        :func:`steadyaim.estimation.kalman.filter_angles` model of the attitude filter:
        the filtered columns aim the filtered attitude (module docstring).
    filter_params : dict, optional
        The model's parameters (radians: ``q``, ``r``, ``p0``, ``gate``,
        ``accel_psd``, ...) for the attitude angles.
    position : (lat_deg, lon_deg, alt_m), optional
        A fixed platform position instead of the log's (bench logs without GPS).

    Returns
    -------
    ReplayResult

    Examples
    --------
    Without a filter the replay is eqs. 15-19 applied to each logged attitude, aimed
    along the WGS-84 line of sight from the logged position to the target:

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_log(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> target = (55.5073, 10.7178, 21.17)  # lat, lon (deg), alt (m)
    >>> res = sa.replay(log, target)
    >>> los = sa.target_direction_geodetic(log.lat_deg, log.lon_deg, log.alt_m, *target,
    ...                                    degrees=True)
    >>> az, el = sa.aim(log.yaw, log.pitch, log.roll, np.radians(los.azimuth),
    ...                 np.radians(los.pitch))
    >>> ok = res.valid
    >>> bool(np.allclose(np.exp(1j * res.azimuth[ok]), np.exp(1j * az[ok]), atol=1e-8)
    ...      and np.allclose(res.pitch[ok], el[ok], atol=1e-8))
    True

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, eqs. 14-19.
    """
    n = len(log)
    if position is not None:
        if len(position) != 3:
            raise ValueError(f"position must be (lat_deg, lon_deg, alt_m); got {position!r}")
        # the shared input rules: finite, latitude ±90°, longitude -180..360°
        checked = geodetic_point(position[0], position[1], position[2], name="position")
        la, lo, al = (np.full(n, x) for x in checked)
        pv = np.ones(n, dtype=bool)
    else:
        la, lo, al, pv = log.lat_deg, log.lon_deg, log.alt_m, log.position_valid
    if len(target) != 3:
        raise ValueError(f"target must be (lat_deg, lon_deg, alt_m); got {target!r}")
    if all(np.ndim(x) == 0 for x in target):  # one fixed target: NaN is an error, not a flag
        target = geodetic_point(target[0], target[1], target[2], name="target")
    tla, tlo, tal = (np.broadcast_to(np.asarray(x, dtype=np.float64), (n,)) for x in target)
    # per-row targets (look points): NaN marks a row invalid; out of range is an error
    check_geodetic_arrays("target", tla, tlo, tal, finite=False)
    valid = pv & np.isfinite(tla) & np.isfinite(tlo) & np.isfinite(tal)
    taz, tel, rng = (np.full(n, np.nan) for _ in range(3))
    if valid.any():
        a, e, r = geodetic_los(la[valid], lo[valid], al[valid], tla[valid], tlo[valid], tal[valid])
        taz[valid], tel[valid], rng[valid] = a, e, r
    valid &= np.isfinite(taz) & np.isfinite(tel)  # a row is valid only with a direction
    zero = valid & (rng < 1e-6)
    warns = []
    if zero.any():
        warns.append(
            f"{int(zero.sum())} row(s) with the target at the platform position marked invalid"
        )
        valid &= ~zero
        taz[zero] = tel[zero] = np.nan
    seq = getattr(log, "euler_sequence", DEFAULT_SEQUENCE)
    session = log.session if log.session is not None else np.zeros(n, dtype=np.int64)
    az, el, azf, elf = (np.full(n, np.nan) for _ in range(4))
    sing = np.zeros(n, dtype=bool)
    # one filter run per boot session (a restart is not a gap to bridge); sessions are
    # contiguous runs of rows on the timeline
    cuts = np.flatnonzero(np.diff(session) != 0) + 1
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, n]):
        sl = slice(int(a), int(b))
        ts = log.time[sl]
        az[sl], el[sl], azf[sl], elf[sl], sing[sl] = replay_angles(
            log.yaw[sl],
            log.pitch[sl],
            log.roll[sl],
            taz[sl],
            tel[sl],
            mount=mount,
            filter=filter,
            t=ts,  # time-stamped: gaps and irregular sampling are stepped by their length
            filter_params=filter_params,
            sequence=seq,
        )
    res = ReplayResult(
        time=log.time,
        lat_deg=np.where(valid, la, np.nan),
        lon_deg=np.where(valid, lo, np.nan),
        alt_m=np.where(valid, al, np.nan),
        valid=valid,
        azimuth=az,
        pitch=el,
        azimuth_filtered=azf,
        pitch_filtered=elf,
        singular=sing,
        target_azimuth=taz,
        target_pitch=tel,
        range_m=rng,
        target_lat_deg=np.array(tla),
        target_lon_deg=np.array(tlo),
        target_alt_m=np.array(tal),
        body_yaw=log.yaw,
        body_pitch=log.pitch,
        body_roll=log.roll,
        filter=filter,
        warnings=warns,
        alt_source=np.where(
            valid, "given" if position is not None or log.alt_source is None else log.alt_source,
            "none",
        ),
        session=session,
    )
    if _known_gimbal(log) is not None:
        res.gimbal_error = gimbal_error(log, res, mount=mount)
    devices = [g for g in log.gimbals if g.azimuth_geo is not None]
    if devices:
        per = []
        for g in devices:
            err = recorded_gimbal_error(log, res, gimbal=g)
            per.append(dict(_error_stats(err), source=g.source, frame=g.frame, device=g.device))
            if res.recorded_gimbal_error is None:
                res.recorded_gimbal_error = err
                res.recorded_gimbal_source = g.source
        res.recorded_gimbal_devices = per
    return res


def _gimbal_on_attitude_times(log: FlightLog, gimbal=None, *, geo: bool = False):
    """A gimbal's (yaw, pitch) — or its geographic (azimuth, elevation) — on the attitude
    times: linear through the unwrapped angle, NaN outside its samples or across gaps
    longer than max(1 s, 5 median intervals).

    Geographic angles of a ``"body"`` gimbal (yaw relative to the vehicle heading) are
    combined **at each row**: the gimbal's own yaw and pitch are interpolated to the row's
    time and the yaw added to that row's heading (``log.yaw``). Interpolating the
    combination formed at the gimbal's (slower) sample times would carry the heading of
    those times, not the row's (issue 25).
    """
    g = gimbal if gimbal is not None else log.gimbal
    if g is None:
        return None
    body = geo and g.frame == "body"
    y, p = (g.azimuth_geo, g.pitch_geo) if geo and not body else (g.yaw, g.pitch)
    if y is None or p is None or (geo and g.azimuth_geo is None):
        return None
    if g.time.shape == log.time.shape and np.array_equal(g.time, log.time):
        out_y, out_p = np.asarray(y, float), np.asarray(p, float)
    else:
        out_y, out_p = _on_rows(log.time, g.time, y, p)
    if body:
        out_y = wrap_angle(np.asarray(log.yaw, float) + out_y)
    return out_y, out_p


def _on_rows(rows, t, y, p):
    """Angles ``y`` (wrapped) and ``p`` sampled at ``t`` on the times ``rows``: linear
    through the unwrapped angle, NaN outside the samples or across gaps longer than
    max(1 s, 5 median intervals)."""
    ok = np.isfinite(y) & np.isfinite(p)
    t, y, p = t[ok], y[ok], p[ok]
    out_y = np.full(rows.shape[0], np.nan)
    out_p = np.full(rows.shape[0], np.nan)
    if t.shape[0] == 0:
        return out_y, out_p
    med = float(np.median(np.diff(t))) if t.shape[0] > 1 else 1.0
    j = np.searchsorted(t, rows, side="left")
    jr = np.clip(j, 0, t.shape[0] - 1)
    jl = np.clip(j - 1, 0, t.shape[0] - 1)
    inside = (t[jr] == rows) | (
        (j > 0) & (j < t.shape[0]) & ((t[jr] - t[jl]) <= max(1.0, 5 * med))
    )
    out_y[inside] = wrap_angle(np.interp(rows[inside], t, np.unwrap(y)))
    out_p[inside] = np.interp(rows[inside], t, p)
    return out_y, out_p


def _known_gimbal(log: FlightLog):
    """The log's first gimbal whose direction over the ground is known (earth- or
    body-frame), or None."""
    g = log.gimbal
    if g is not None and g.azimuth_geo is not None:
        return g
    return next((x for x in log.gimbals if x.azimuth_geo is not None), None)


def gimbal_look_points(
    log: FlightLog,
    *,
    ground_alt_m: float | None = None,
    min_depression_deg: float = 1.0,
    max_range_m: float = 5000.0,
):
    """Where the measured gimbal line of sight meets the ground.

    Any gimbal record whose direction over the ground is known: an earth-frame one (DJI
    ``GIMBAL.*``, earth-frame ``GIMBAL_DEVICE_ATTITUDE_STATUS``, ``MNT`` earth yaw) or a
    body-frame one (``MOUNT_STATUS``, vehicle-frame device status, ``MNT`` ``YawB``),
    combined with each row's heading (:func:`_gimbal_on_attitude_times`).

    The ground is taken as the horizontal plane (tangent to the WGS-84 ellipsoid
    at the aircraft) at ``ground_alt_m`` — by default the takeoff altitude
    (``log.meta["takeoff_alt_m"]``): flat terrain at the height of the takeoff
    point. A line of sight less than ``min_depression_deg`` below the horizon, or
    meeting the plane further than ``max_range_m``, has no look point.

    Returns
    -------
    lat_deg, lon_deg, alt_m : ndarray, shape (N,)
        NaN where there is no look point.
    valid : ndarray, shape (N,), bool

    Examples
    --------
    Fed back as targets, the points where the recorded DJI gimbal looked reproduce
    its measured direction:

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_log(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> lat, lon, alt, ok = sa.gimbal_look_points(log)
    >>> res = sa.replay(log, (lat, lon, alt))
    >>> bool(np.nanmax(np.degrees(res.gimbal_error)) < 1e-6)
    True
    """
    import pymap3d

    g = _known_gimbal(log)
    if g is None:
        raise ValueError("log has no gimbal attitude in a known frame (earth or vehicle)")
    if ground_alt_m is None:
        ground_alt_m = log.meta.get("takeoff_alt_m")
        if ground_alt_m is None or not np.isfinite(ground_alt_m):
            raise ValueError("ground_alt_m is needed: the log has no (finite) takeoff altitude")
    gy, gp = _gimbal_on_attitude_times(log, g, geo=True)
    n = len(log)
    # a NaN ground gives no look point and no message: refuse it (issue 11)
    ground_alt_m = finite_number(ground_alt_m, "ground_alt_m")
    # -1 m would silently give no look point at all; 90° is straight down (issue 28)
    max_range_m = check_range_m("max_range_m", max_range_m)
    min_depression_deg = finite_number(min_depression_deg, "min_depression_deg", lo=0.0,
                                       hi=90.0)
    height = log.alt_m - ground_alt_m
    ok = (
        log.position_valid & np.isfinite(gp) & (gp < -np.deg2rad(min_depression_deg)) & (height > 0)
    )
    s = np.full(n, np.nan)
    s[ok] = height[ok] / -np.sin(gp[ok])
    ok &= s <= max_range_m
    los = los_vector(np.where(ok, gy, 0.0), np.where(ok, gp, 0.0))
    e, nn, u = (np.where(ok, s * los[:, k], np.nan) for k in range(3))
    lat, lon, alt = pymap3d.enu2geodetic(e, nn, u, log.lat_deg, log.lon_deg, log.alt_m, deg=True)
    nanv = np.where(ok, 1.0, np.nan)
    return np.asarray(lat) * nanv, np.asarray(lon) * nanv, np.asarray(alt) * nanv, ok


def replay_warnings(log: FlightLog, result: ReplayResult, *, position=None) -> list[str]:
    """What to warn about after :func:`replay` of ``log``: the log's warnings that still
    hold, then the replay's own. With a fixed ``position`` (a bench log) the log's "no
    usable position" no longer does.

    Examples
    --------
    >>> from pathlib import Path
    >>> import steadyaim as sa
    >>> from steadyaim.analysis.replay import replay, replay_warnings
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_log(data / "ardupilot" / "fs-batt.tlog")  # a bench log: no GPS fix
    >>> any(w.startswith("no usable position") for w in log.warnings)
    True
    >>> here = (47.0005, 8.0, 450.0)
    >>> res = replay(log, (47.0, 8.0, 400.0), position=here)
    >>> any(w.startswith("no usable position") for w in replay_warnings(log, res, position=here))
    False
    """
    own = [w for w in log.warnings
           if not (position is not None and w.startswith("no usable position"))]
    return own + list(result.warnings)


def gimbal_error(log: FlightLog, result: ReplayResult, *, mount=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Angle between each replayed line of sight and the log's measured gimbal direction.

    The replayed turntable (azimuth, pitch) is turned back into ENU through the
    mount and the body attitude, ``I0 = L1ᵀ L3ᵀ I2`` (eq. 18 inverted), and
    compared with the measured gimbal's direction over the ground (earth- or body-frame
    record, :func:`_gimbal_on_attitude_times`).

    Returns
    -------
    ndarray, shape (N,)
        rad; NaN where the replay is invalid or there is no gimbal sample.
    """
    g = _known_gimbal(log)
    got = _gimbal_on_attitude_times(log, g, geo=True) if g is not None else None
    if got is None:
        raise ValueError("log has no gimbal attitude in a known frame (earth or vehicle)")
    gy, gp = got
    L3 = mount_matrix(mount, sequence=getattr(log, "euler_sequence", DEFAULT_SEQUENCE))
    ok = result.valid & np.isfinite(gy) & np.isfinite(gp)
    out = np.full(len(log), np.nan)
    if not ok.any():
        return out
    I2 = los_vector(result.azimuth[ok], result.pitch[ok])
    I1 = np.einsum("...ji,...j->...i", np.broadcast_to(L3, I2.shape[:-1] + (3, 3)), I2)
    I0 = np.einsum("nji,nj->ni", log.C_body_from_geo[ok], I1)
    out[ok] = angle_between(I0, los_vector(gy[ok], gp[ok]))
    return out


def recorded_gimbal_error(log: FlightLog, result: ReplayResult, *, gimbal=None) -> np.ndarray:
    """The recorded gimbal's real pointing error: angle between its line of sight and the
    line of sight to the target, rad, on the replay's rows.

    The gimbal's geographic line of sight (``GimbalSeries.azimuth_geo``, ``pitch_geo``,
    from the loader) on the attitude times against the target direction of ``result``.

    Returns
    -------
    ndarray, shape (N,)
        rad; NaN where the replay row is invalid or the gimbal has no sample.

    Examples
    --------
    Replaying towards the points the gimbal looked at, the error is zero to rounding:

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_log(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> lat, lon, alt, ok = sa.gimbal_look_points(log)
    >>> err = sa.recorded_gimbal_error(log, sa.replay(log, (lat, lon, alt)))
    >>> bool(np.degrees(err[ok]).max() < 1e-6)
    True
    """
    g = gimbal if gimbal is not None else _known_gimbal(log)
    got = _gimbal_on_attitude_times(log, g, geo=True) if g is not None else None
    if got is None:
        raise ValueError("log has no gimbal attitude in a known frame")
    gaz, gel = got
    out = np.full(len(log), np.nan)
    ok = result.valid & np.isfinite(gaz) & np.isfinite(gel)
    if ok.any():
        out[ok] = angle_between(
            los_vector(gaz[ok], gel[ok]),
            los_vector(result.target_azimuth[ok], result.target_pitch[ok]),
        )
    return out


def describe_log(log: FlightLog) -> dict:
    """Everything ``steadyaim info`` prints: format, duration, streams, gaps, GPS, gimbal."""
    from steadyaim.io.logs import GPS_FLAG_NAMES

    out: dict = {
        "path": log.path,
        "format": log.format,
        "dialect": log.meta.get("dialect"),  # DJI CSV: dji-flightrecord, airdata or litchi
        "duration_s": log.duration,
        "attitude_samples": len(log),
        "attitude_source": log.attitude_source,
        "streams": {k: s.as_dict() for k, s in log.streams.items()},
        "dropouts": {
            "count": len(log.dropouts),
            "total_s": float(sum(d for _, d in log.dropouts)),
            "max_s": float(max((d for _, d in log.dropouts), default=0.0)),
        },
        "position_valid_rows": int(log.position_valid.sum()),
    }
    g = log.gps
    if g is not None:
        flags = {name: int((g.flag == v).sum()) for v, name in GPS_FLAG_NAMES.items()}
        ft = {str(int(k)): int(c) for k, c in zip(*np.unique(g.fix_type, return_counts=True))}
        sats = g.n_sats[g.n_sats >= 0]
        gd: dict = {
            "source": g.source,
            "fixes": int(g.time.shape[0]),
            "usable": int(g.usable.sum()),
            "flags": flags,
            "fix_type_counts": ft,
        }
        if sats.size:
            gd["satellites"] = {
                "min": int(sats.min()),
                "median": float(np.median(sats)),
                "max": int(sats.max()),
            }
        if g.usable.any():
            u = g.usable
            gd["first_usable_s"] = float(g.time[u][0])
            for key in ("alt_m", "lat_deg", "lon_deg"):
                gd[key] = _span(getattr(g, key)[u])
        out["gps"] = gd
    else:
        out["gps"] = None
    def gimbal_dict(gb) -> dict:
        return {
            "source": gb.source,
            "frame": gb.frame,
            "device": gb.device,
            "samples": int(gb.time.shape[0]),
            "geographic": gb.azimuth_geo is not None,
            "pitch_deg": _span(np.rad2deg(gb.pitch)),
            "yaw_deg": _span(np.rad2deg(gb.yaw)),
        }

    out["gimbal"] = gimbal_dict(log.gimbal) if log.gimbal is not None else None
    out["gimbals"] = [gimbal_dict(g) for g in log.gimbals]
    out["sessions"] = [
        {k: d[k] for k in ("index", "attitude_samples", "start_s", "end_s", "boot_start_s",
                           "boot_end_s", "shift_s", "placed_by") if k in d}
        for d in log.sessions
    ]
    from steadyaim.io.logs._assemble import ALT_SOURCES, FUSED_ALT_TOLERANCE_M

    src = log.alt_source if log.alt_source is not None else np.full(len(log), "none")
    names, counts = np.unique(src, return_counts=True)
    out["altitude"] = {
        "rule": "GPS fix (MSL) where usable fixes bracket the sample; else the fused estimate "
        f"if its altitude is within {FUSED_ALT_TOLERANCE_M:g} m (median) of GPS where both "
        "exist; DJI: takeoff altitude + barometric height",
        "rows": {str(k): int(c) for k, c in zip(names, counts)},
        "sources": {str(k): ALT_SOURCES.get(str(k), "") for k in names},
    }
    if "fused_position" in log.meta:
        out["altitude"]["fused"] = log.meta["fused_position"]
    out["gyro"] = (
        None
        if log.gyro is None
        else {"source": log.gyro.source, "samples": int(log.gyro.time.shape[0])}
    )
    meta = {k: v for k, v in log.meta.items() if isinstance(v, (str, int, float, bool, dict))}
    out["meta"] = meta
    out["warnings"] = list(log.warnings)
    return out
