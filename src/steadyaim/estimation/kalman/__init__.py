"""Linear discrete Kalman filtering of attitude angles (paper eqs. 20-30, Table 1).

Eqs. 24-30 with the covariance update in Joseph form; frozen parameters
(:mod:`.params`), restorable state (:mod:`.state`), the filter (:mod:`.filter`), the
paper's and other presets (:mod:`.presets`), offline tools (:mod:`.smoothing`), the batch
helper :func:`filter_angles` (:mod:`.api`) and the compiled kernels. Presets work in
radians; NaN is a dropout; innovations of angle states are wrapped into (-π, π]. See
docs/kalman.md.
"""

from __future__ import annotations

from steadyaim.estimation.kalman.api import MODELS, filter_angles
from steadyaim.estimation.kalman.filter import KalmanFilter, KalmanResult, Structure
from steadyaim.estimation.kalman.params import Coefficients, KalmanParams
from steadyaim.estimation.kalman.presets import (
    CV_ACCEL_PSD_DEG,
    CV_P0_RATE_DEG,
    PAPER_TABLE1,
    adaptive_params,
    cv_params,
    paper_params,
    paper_state,
)
from steadyaim.estimation.kalman.smoothing import SteadyState, rts_smooth, steady_state
from steadyaim.estimation.kalman.state import KalmanState
from steadyaim.geometry.rotations import wrap_angle

__all__ = [
    "KalmanParams",
    "KalmanState",
    "KalmanFilter",
    "KalmanResult",
    "SteadyState",
    "Coefficients",
    "Structure",
    "paper_params",
    "paper_state",
    "cv_params",
    "adaptive_params",
    "rts_smooth",
    "steady_state",
    "filter_angles",
    "wrap_angle",
    "PAPER_TABLE1",
    "MODELS",
    "CV_ACCEL_PSD_DEG",
    "CV_P0_RATE_DEG",
]
