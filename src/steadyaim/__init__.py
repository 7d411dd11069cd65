"""steadyaim: steady aiming of a two-axis UAV gimbal.

Implements and corrects "Development of Steady Aiming System Based on Kalman
Filter and Coordinate Transformation" (IEEE Access). Conventions are declared in
:mod:`steadyaim.conventions` and ``docs/conventions.md``.

The core (rotations and aiming) is imported eagerly; the heavier subsystems are
imported on first use of one of their names.
"""

from __future__ import annotations

import importlib

from ._jitcache import purge_stale_cache

purge_stale_cache()  # before any kernel module is imported

from .aiming import (  # noqa: E402
    Aimer,
    AimResult,
    aim,
    los_vector,
    target_direction_geodetic,
    turntable_angles,
)
from .rotations import (  # noqa: E402
    Lx,
    Ly,
    Lz,
    attitude_matrix,
    euler_from_matrix,
    matrix_to_quaternion,
    mount_matrix,
    mounting_matrix,
    quaternion_to_matrix,
)

__version__ = "0.1.0"

# name -> module, imported lazily (PEP 562)
_LAZY: dict[str, str] = {
    "load_mount_file": "steadyaim.mountfile",
    "write_mount_file": "steadyaim.mountfile",
    "MountSpec": "steadyaim.mountfile",
    "Scenario": "steadyaim.sim",
    "load_scenario": "steadyaim.sim",
    "preset_scenario": "steadyaim.sim",
    "simulate_flight": "steadyaim.sim",
    "Flight": "steadyaim.sim",
    "KalmanParams": "steadyaim.kalman",
    "KalmanState": "steadyaim.kalman",
    "KalmanFilter": "steadyaim.kalman",
    "KalmanResult": "steadyaim.kalman",
    "SteadyState": "steadyaim.kalman",
    "filter_angles": "steadyaim.kalman",
    "paper_params": "steadyaim.kalman",
    "paper_state": "steadyaim.kalman",
    "cv_params": "steadyaim.kalman",
    "adaptive_params": "steadyaim.kalman",
    "rts_smooth": "steadyaim.kalman",
    "steady_state": "steadyaim.kalman",
    "calibrate_mount": "steadyaim.calibration",
    "MountCalibration": "steadyaim.calibration",
    "load_log": "steadyaim.logs",
    "FlightLog": "steadyaim.logs",
    "LogFormatError": "steadyaim.logs",
    "detect_format": "steadyaim.logs",
    "load_ulog": "steadyaim.logs",
    "load_dataflash": "steadyaim.logs",
    "load_tlog": "steadyaim.logs",
    "load_dji_csv": "steadyaim.logs",
    "replay_log": "steadyaim.replay",
    "ReplayResult": "steadyaim.replay",
    "gimbal_look_points": "steadyaim.replay",
    "StabilizationStepper": "steadyaim.servo",
    "StepperState": "steadyaim.servo",
    "JointCommand": "steadyaim.servo",
    "GimbalParams": "steadyaim.servo",
    "JointParams": "steadyaim.servo",
    "GimbalPlant": "steadyaim.servo",
    "ControllerParams": "steadyaim.servo",
    "BenchPlantModel": "steadyaim.servo",
    "identify_bench_plant": "steadyaim.servo",
    "bench_plant_preset": "steadyaim.servo",
    "simulate_closed_loop": "steadyaim.servo",
    "compare_pipelines": "steadyaim.servo",
}

__all__ = [
    "aim",
    "AimResult",
    "Aimer",
    "los_vector",
    "turntable_angles",
    "target_direction_geodetic",
    "attitude_matrix",
    "euler_from_matrix",
    "mount_matrix",
    "mounting_matrix",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "Lx",
    "Ly",
    "Lz",
    *_LAZY,
]


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'steadyaim' has no attribute {name!r}")
    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
