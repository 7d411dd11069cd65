"""A replay (:class:`steadyaim.analysis.replay.ReplayResult`) as CSV and as a figure."""

from __future__ import annotations

import numpy as np

from steadyaim.io.files import open_output

__all__ = ["CSV_COLUMNS", "UNCERTAINTY_COLUMNS", "write_replay_csv", "plot_replay"]

#: CSV columns always written, in this order (the first 19 as in earlier versions); after
#: ``target_alt`` comes ``gimbal_error_deg`` when the log has a gimbal in a known frame (as
#: before), then ``alt_source``, ``session`` and, when the log has a gimbal attitude in a
#: known frame, ``recorded_gimbal_error_deg``.
CSV_COLUMNS = (
    "time", "lat", "lon", "alt", "azimuth_deg", "pitch_deg", "azimuth_filtered_deg",
    "pitch_filtered_deg", "valid", "singular", "target_azimuth_deg", "target_pitch_deg",
    "range_m", "body_yaw_deg", "body_pitch_deg", "body_roll_deg", "target_lat", "target_lon",
    "target_alt",
)

#: Columns ``steadyaim replay --attitude-std`` appends (last): the 1σ pointing error of the
#: unfiltered command (√tr Σ), per sky axis (azimuth axis = azimuth error × cos pitch,
#: pitch), the 1σ ellipse's semi-axes (mrad) and its major axis from azimuth towards pitch.
UNCERTAINTY_COLUMNS = (
    "sigma_mrad", "sigma_az_mrad", "sigma_el_mrad", "ellipse_major_mrad", "ellipse_minor_mrad",
    "ellipse_orientation_deg",
)


def write_replay_csv(result, path, *, uncertainty=None) -> None:
    """Write the replay as CSV: one row per attitude sample, angles in degrees.

    Columns :data:`CSV_COLUMNS` and the optional ones its comment names (docs/replay.md,
    "CSV columns"); angle fields are empty on invalid rows. ``uncertainty`` (a
    :class:`~steadyaim.geometry.uncertainty.PointingUncertainty` from
    :func:`steadyaim.analysis.uncertainty.replay_uncertainty`) appends
    :data:`UNCERTAINTY_COLUMNS` last.

    Examples
    --------
    One row per attitude sample; the angles are the result's, in degrees:

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_log(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> res = sa.replay(log, (55.5073, 10.7178, 21.17))
    >>> import csv
    >>> with tempfile.TemporaryDirectory() as d:
    ...     sa.write_replay_csv(res, Path(d) / "replay.csv")
    ...     with open(Path(d) / "replay.csv", newline="") as f:
    ...         rows = list(csv.DictReader(f))
    >>> len(rows) == len(log), bool(np.isclose(float(rows[0]["pitch_deg"]),
    ...                                        np.degrees(res.pitch[0]), atol=1e-6))
    (True, True)
    """
    r = result
    d = np.rad2deg
    n = len(r)
    alt_src = r.alt_source if r.alt_source is not None else np.full(n, "")
    session = r.session if r.session is not None else np.zeros(n, dtype=int)

    def num(a, f):
        return ["" if not np.isfinite(x) else f % x for x in np.asarray(a, float).tolist()]

    def flag(a):
        return ["true" if x else "false" for x in a.tolist()]

    cols = [
        ("time", num(r.time, "%.6f")), ("lat", num(r.lat_deg, "%.8f")),
        ("lon", num(r.lon_deg, "%.8f")), ("alt", num(r.alt_m, "%.3f")),
        ("azimuth_deg", num(d(r.azimuth), "%.6f")), ("pitch_deg", num(d(r.pitch), "%.6f")),
        ("azimuth_filtered_deg", num(d(r.azimuth_filtered), "%.6f")),
        ("pitch_filtered_deg", num(d(r.pitch_filtered), "%.6f")),
        ("valid", flag(r.valid)), ("singular", flag(r.singular & r.valid)),
        ("target_azimuth_deg", num(d(r.target_azimuth), "%.6f")),
        ("target_pitch_deg", num(d(r.target_pitch), "%.6f")), ("range_m", num(r.range_m, "%.6f")),
        ("body_yaw_deg", num(d(r.body_yaw), "%.4f")),
        ("body_pitch_deg", num(d(r.body_pitch), "%.4f")),
        ("body_roll_deg", num(d(r.body_roll), "%.4f")),
        ("target_lat", num(r.target_lat_deg, "%.8f")),
        ("target_lon", num(r.target_lon_deg, "%.8f")), ("target_alt", num(r.target_alt_m, "%.3f")),
    ]
    if r.gimbal_error is not None:
        cols.append(("gimbal_error_deg", num(d(r.gimbal_error), "%.6f")))
    cols += [("alt_source", [str(s) if v else "none" for s, v in zip(alt_src.tolist(),
                                                                   r.valid.tolist())]),
             ("session", [str(int(s)) for s in session.tolist()])]
    if r.recorded_gimbal_error is not None:
        cols.append(("recorded_gimbal_error_deg", num(d(r.recorded_gimbal_error), "%.6f")))
    if uncertainty is not None:
        u = uncertainty
        cols += [(name, num(a * 1e3, "%.6f")) for name, a in zip(UNCERTAINTY_COLUMNS[:5], (
            u.sigma, u.sigma_az, u.sigma_el, u.major, u.minor))]
        cols.append(("ellipse_orientation_deg", num(d(u.orientation), "%.3f")))
    with open_output(path, "w", "CSV file", newline="") as fh:
        fh.write(",".join(name for name, _ in cols) + "\n")
        fh.writelines(",".join(row) + "\n" for row in zip(*(c for _, c in cols)))


def plot_replay(result, path, *, title: str = ""):
    """PNG: turntable angles over time (deg), the flight track around the target (m) and,
    for a log with a recorded gimbal attitude, the recorded gimbal's pointing error.

    Returns the matplotlib figure (closed; its axes can still be inspected).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> log = sa.load_log(data / "dji" / "phantom4pro_flight_part1.csv")
    >>> res = sa.replay(log, (55.5073, 10.7178, 21.17))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     fig = sa.plot_replay(res, Path(d) / "replay.png")
    >>> fig.axes[0].get_ylabel(), fig.axes[0].get_xlabel()
    ('turntable angle (deg)', 'time (s)')
    """
    from steadyaim.report._figures import pyplot, save_figure

    plt = pyplot()

    r = result
    has_g = r.gimbal_error is not None and np.isfinite(r.gimbal_error).any()
    has_rg = r.recorded_gimbal_error is not None and np.isfinite(r.recorded_gimbal_error).any()
    nrow = 3 if (has_g or has_rg) else 2
    fig, axes = plt.subplots(
        nrow,
        1,
        figsize=(9, 3.2 * nrow + 1.5),
        gridspec_kw={"height_ratios": [1, 1.6] + ([0.8] if nrow == 3 else [])},
    )
    ax = axes[0]
    d = np.rad2deg

    def broken(a):  # no vertical line where the azimuth wraps through ±180°
        a = d(a).copy()
        a[1:][np.abs(np.diff(a)) > 180.0] = np.nan
        return a

    ax.plot(r.time, broken(r.azimuth), lw=0.6, color="C0", alpha=0.5, label="azimuth")
    ax.plot(r.time, d(r.pitch), lw=0.6, color="C1", alpha=0.5, label="pitch")
    if r.filter != "none":
        ax.plot(r.time, broken(r.azimuth_filtered), lw=1.2, color="C0",
                label=f"azimuth, {r.filter} filter")
        ax.plot(r.time, d(r.pitch_filtered), lw=1.2, color="C1",
                label=f"pitch, {r.filter} filter")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("turntable angle (deg)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "steadyaim replay")
    ax = axes[1]
    v = r.valid
    if v.any():
        import pymap3d

        ref = [float(np.median(a[v])) for a in (r.target_lat_deg, r.target_lon_deg, r.target_alt_m)]
        e, nn, _ = pymap3d.geodetic2enu(r.lat_deg[v], r.lon_deg[v], r.alt_m[v], *ref)
        sc = ax.scatter(e, nn, c=r.time[v], s=4, cmap="viridis", label="track", zorder=3)
        fig.colorbar(sc, ax=ax, label="time (s)")
        te, tn, _ = pymap3d.geodetic2enu(
            r.target_lat_deg[v], r.target_lon_deg[v], r.target_alt_m[v], *ref
        )
        if np.ptp(te) + np.ptp(tn) > 0.01:
            ax.scatter(te, tn, s=3, color="C3", alpha=0.4, label="target (per sample)", zorder=2)
        else:
            ax.plot([te[0]], [tn[0]], marker="*", ms=14, color="C3", ls="", label="target")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=8, loc="best")
    else:
        ax.text(0.5, 0.5, "no usable position", ha="center", va="center", transform=ax.transAxes)
    moving = bool(v.any()) and float(np.ptp(r.target_lat_deg[v])) > 0
    ref_name = "the median target" if moving else "the target"
    ax.set_xlabel(f"east of {ref_name} (m)")
    ax.set_ylabel(f"north of {ref_name} (m)")
    ax.grid(True, alpha=0.3)
    if nrow == 3:
        ax = axes[2]
        if has_g:
            ax.plot(r.time, d(r.gimbal_error), lw=0.8, color="C2",
                    label="replayed command vs recorded gimbal")
        if has_rg:
            ax.plot(r.time, d(r.recorded_gimbal_error), lw=0.8, color="C3",
                    label="recorded gimbal vs target")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("angle (deg)")
        ax.legend(fontsize=8, loc="best")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, 110)
    return fig
