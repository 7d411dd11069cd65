"""Tables from files: the calibration CSV formats (and, later, every CSV input).

The estimators take in-memory tables (a mapping of column name to array); reading
and checking the file is done here, so :mod:`steadyaim.estimation.mount` never
touches a file.
"""

from __future__ import annotations

import warnings

import numpy as np

from steadyaim._validate import InputError
from steadyaim.estimation.mount import CalibrationWarning, calibration_columns
from steadyaim.io.files import read_csv

__all__ = ["read_calibration_csv"]


def read_calibration_csv(path, kind: str) -> dict[str, np.ndarray]:
    """Read a calibration CSV into ``{column: float array}`` (values as in the file: degrees).

    Empty cells and ``nan`` become NaN (those rows are skipped and counted by
    :func:`calibrate_mount`); other non-numeric text raises ``ValueError``
    naming the line and column. Extra columns are ignored.

    Parameters
    ----------
    path : str or Path
    kind : {"paired", "landmarks"}
        Selects the required columns (:data:`PAIRED_COLUMNS`, :data:`LANDMARK_COLUMNS`).
    """
    cols = calibration_columns(kind)
    # the shared rules: a regular, bounded UTF-8 file; no duplicate header; short rows
    # padded and warned about; inf and text cells are errors naming line and column
    tab = read_csv(path, "calibration file")
    missing = [c for c in cols if c not in tab.header]
    if missing:
        raise InputError(
            f"{tab.path}: missing column(s) {', '.join(missing)} for --kind {kind} "
            f"(needs: {', '.join(cols)})"
        )
    for w in tab.warnings:
        warnings.warn(w, CalibrationWarning, stacklevel=2)
    arr = tab.numeric([tab.index(c) for c in cols]).reshape(-1, len(cols))
    return {c: arr[:, k] for k, c in enumerate(cols)}
