"""Long time series thinned for display without losing a peak: the min/max envelope.

The one decimation of the HTML reports (``replay --html``, ``fleet --html``): every time-series
trace of a page goes through :func:`minmax_indices`. What it keeps and why that many points:
docs/replay.md (``--html``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["minmax_indices", "DISPLAY_POINTS"]

#: Points a trace keeps at most (about; see :func:`minmax_indices`) before it is decimated.
#: Why 4,000: the series panel is at most ~1,200 px wide, so 2,000 buckets of (min, max) is more
#: than one bucket per pixel column and the envelope drawn at full view is the one the raw
#: samples would draw; and plotly's SVG scatter redraws ~10 such traces (~40,000 vertices)
#: within a frame or two when panning, where the 1,440,000 samples of a 1-hour 400 Hz trace
#: would take seconds per redraw (and ~10 MB per trace in the page).
DISPLAY_POINTS = 4_000


def minmax_indices(y, max_points: int = DISPLAY_POINTS) -> tuple[np.ndarray, int]:
    """Indices of the samples of ``y`` a display keeps: each bucket's min and max.

    The samples are cut into consecutive buckets of ``size`` samples (the last may be shorter),
    ``size = ceil(n / (max_points // 2))``; of each bucket the first sample holding its
    minimum and the first holding its maximum are kept, so every bucket's extremes (every
    spike) survive, each at its own sample's time. A bucket that holds NaN (a gap) also keeps
    its first and last NaN sample, so the drawn line breaks there too and never joins two
    buckets across a gap; an all-NaN bucket keeps only NaN. A series of at most
    ``max_points`` samples is kept whole (``size`` 1).

    Parameters
    ----------
    y : array_like, shape (n,)
        The samples, in time order.
    max_points : int
        At most this many points for a gap-free series (two per bucket); a bucket with a gap
        adds up to two NaN points.

    Returns
    -------
    idx : ndarray of int, shape (m,)
        Increasing indices into ``y`` (``t[idx], y[idx]`` is the decimated trace).
    size : int
        Samples per bucket (1: not decimated).
    """
    y = np.asarray(y, dtype=float)
    n = int(y.shape[0])
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2; got {max_points}")
    if n <= max_points:
        return np.arange(n), 1
    size = math.ceil(n / (max_points // 2))
    nb = math.ceil(n / size)
    pad = nb * size - n
    nan = np.isnan(y)
    lo = np.concatenate([np.where(nan, np.inf, y), np.full(pad, np.inf)]).reshape(nb, size)
    hi = np.concatenate([np.where(nan, -np.inf, y), np.full(pad, -np.inf)]).reshape(nb, size)
    gap = np.concatenate([nan, np.zeros(pad, bool)]).reshape(nb, size)
    base = np.arange(nb) * size
    # argmin/argmax take the first extreme; in an all-NaN bucket that is its first sample
    # (a NaN: +-inf ties with the padding, which comes after every real sample)
    picks = [base + lo.argmin(axis=1), base + hi.argmax(axis=1)]
    has_gap = gap.any(axis=1)
    if has_gap.any():
        first = gap.argmax(axis=1)
        last = size - 1 - gap[:, ::-1].argmax(axis=1)
        picks += [(base + first)[has_gap], (base + last)[has_gap]]
    idx = np.unique(np.concatenate(picks))
    return idx, size
