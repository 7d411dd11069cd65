"""The evolving part of a Kalman filter: :class:`KalmanState` (snapshot / restore)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steadyaim._validate import as_float_array
from steadyaim.estimation.kalman.params import _check_spd, _matrix

__all__ = ["KalmanState"]


@dataclass(eq=False)
class KalmanState:
    """Everything of a Kalman filter that evolves: restore it to resume exactly.

    ``KalmanFilter.state`` returns a snapshot (a copy) and
    ``KalmanFilter.restore(state)`` continues from one: a batch split in two with
    the state restored in between equals one batch, bit for bit.

    Parameters
    ----------
    x : (n,) array
        State estimate.
    P : (n, n) array
        Error covariance of ``x`` (symmetric positive semi-definite).
    window : (M, 2) array, optional
        Adaptive filters only: the last M (NIS, number of components) pairs,
        oldest first; rows with 0 components are empty. ``None`` starts empty.
    """

    x: np.ndarray
    P: np.ndarray
    window: np.ndarray | None = None

    def __post_init__(self):
        x = as_float_array("x", self.x)
        if x.ndim == 0:
            x = x.reshape(1)
        if x.ndim != 1:
            raise ValueError(f"x must have shape (n,); got {x.shape}")
        n = x.shape[0]
        P = _matrix("P", self.P, (n, n))
        _check_spd("P", P, strict=False)
        self.x = np.array(x, dtype=np.float64)
        self.P = np.array(P, dtype=np.float64)
        if self.window is not None:
            w = as_float_array("window", self.window)
            if w.ndim != 2 or w.shape[1] != 2:
                raise ValueError(f"window must have shape (M, 2); got {w.shape}")
            self.window = np.array(w)

    @classmethod
    def _trusted(cls, x: np.ndarray, P: np.ndarray) -> KalmanState:
        """A state from arrays its caller built and checked (float64, ``x`` (n,) finite,
        ``P`` (n, n) diagonal and non-negative), without the checks of the constructor
        (their eigen-decomposition is most of a short ``filter_angles`` call)."""
        st = cls.__new__(cls)
        st.x, st.P, st.window = x, P, None
        return st

    def copy(self) -> KalmanState:
        """A deep copy."""
        return KalmanState(self.x.copy(), self.P.copy(),
                           None if self.window is None else self.window.copy())

    @property
    def std(self) -> np.ndarray:
        """(n,) 1σ of each state, ``sqrt(diag P)``."""
        return np.sqrt(np.clip(np.diag(self.P), 0.0, None))
