"""steadyaim: steady aiming of a two-axis UAV gimbal.

Implements and corrects "Development of Steady Aiming System Based on Kalman
Filter and Coordinate Transformation" (IEEE Access). Conventions are declared in
:mod:`steadyaim.conventions` and ``docs/conventions.md``.

Every public name is imported on its first use (PEP 562), so ``import steadyaim`` (and
the CLI's ``--version`` / ``--help``) loads neither numpy nor numba.
"""

from __future__ import annotations

import importlib

from steadyaim._jitcache import purge_stale_cache

purge_stale_cache()  # before any kernel module is imported

__version__ = "0.1.0"

# name -> the module (or the package around it) that defines it, imported lazily (PEP 562)
_LAZY: dict[str, str] = {
    "aim": "steadyaim.geometry.aiming",
    "AimResult": "steadyaim.geometry.aiming",
    "Aimer": "steadyaim.geometry.aiming",
    "los_vector": "steadyaim.geometry.aiming",
    "turntable_angles": "steadyaim.geometry.aiming",
    "target_direction_geodetic": "steadyaim.geometry.aiming",
    "attitude_matrix": "steadyaim.geometry.rotations",
    "euler_from_matrix": "steadyaim.geometry.rotations",
    "mount_matrix": "steadyaim.geometry.rotations",
    "mounting_matrix": "steadyaim.geometry.rotations",
    "quat_from_matrix": "steadyaim.geometry.rotations",
    "matrix_from_quat": "steadyaim.geometry.rotations",
    "attitude_from_quat": "steadyaim.geometry.rotations",
    "quat_from_attitude": "steadyaim.geometry.rotations",
    "Lx": "steadyaim.geometry.rotations",
    "Ly": "steadyaim.geometry.rotations",
    "Lz": "steadyaim.geometry.rotations",
    "load_mount_file": "steadyaim.io.mountfile",
    "write_mount_file": "steadyaim.io.mountfile",
    "MountSpec": "steadyaim.geometry.mount_spec",
    "Scenario": "steadyaim.sim",
    "load_scenario": "steadyaim.sim",
    "preset_scenario": "steadyaim.sim",
    "simulate_flight": "steadyaim.sim",
    "Flight": "steadyaim.sim",
    "SensorModel": "steadyaim.sim.sensors",
    "sensor_preset": "steadyaim.sim.sensors",
    "predict_attitude": "steadyaim.geometry.latency",
    "pointing_covariance": "steadyaim.geometry.uncertainty",
    "PointingUncertainty": "steadyaim.geometry.uncertainty",
    "error_budget": "steadyaim.analysis.budget",
    "KalmanParams": "steadyaim.estimation.kalman",
    "KalmanState": "steadyaim.estimation.kalman",
    "KalmanFilter": "steadyaim.estimation.kalman",
    "KalmanResult": "steadyaim.estimation.kalman",
    "SteadyState": "steadyaim.estimation.kalman",
    "filter_angles": "steadyaim.estimation.kalman",
    "paper_params": "steadyaim.estimation.kalman",
    "paper_state": "steadyaim.estimation.kalman",
    "cv_params": "steadyaim.estimation.kalman",
    "adaptive_params": "steadyaim.estimation.kalman",
    "rts_smooth": "steadyaim.estimation.kalman",
    "steady_state": "steadyaim.estimation.kalman",
    "calibrate_mount": "steadyaim.estimation.mount",
    "MountCalibration": "steadyaim.estimation.mount",
    "load_log": "steadyaim.io.logs",
    "FlightLog": "steadyaim.io.logs",
    "LogFormatError": "steadyaim.io.logs",
    "detect_format": "steadyaim.io.logs",
    "load_ulog": "steadyaim.io.logs",
    "load_dataflash": "steadyaim.io.logs",
    "load_tlog": "steadyaim.io.logs",
    "load_dji_csv": "steadyaim.io.logs",
    "replay": "steadyaim.analysis.replay",
    "ReplayResult": "steadyaim.analysis.replay",
    "gimbal_look_points": "steadyaim.analysis.replay",
    "recorded_gimbal_error": "steadyaim.analysis.replay",
    "write_replay_csv": "steadyaim.report.replay",
    "plot_replay": "steadyaim.report.replay",
    "StabilizationStepper": "steadyaim.control",
    "StepperState": "steadyaim.control",
    "JointCommand": "steadyaim.control",
    "GimbalParams": "steadyaim.control",
    "JointParams": "steadyaim.control",
    "GimbalPlant": "steadyaim.control",
    "ControllerParams": "steadyaim.control",
    "BenchPlantModel": "steadyaim.control",
    "identify_bench_plant": "steadyaim.control",
    "bench_plant_preset": "steadyaim.control",
    "simulate_closed_loop": "steadyaim.analysis.closed_loop",
    "compare_pipelines": "steadyaim.analysis.closed_loop",
    "GimbalManager": "steadyaim.live",
    "SimGimbalDevice": "steadyaim.live",
}

__all__ = list(_LAZY)


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'steadyaim' has no attribute {name!r}")
    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
