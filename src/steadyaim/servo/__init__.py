"""Closed-loop two-axis stabilisation: gimbal plant, servo controller, real-time stepper.

Modules
-------
plant
    Two-joint gimbal (azimuth, then pitch) on a moving base: inertia, viscous and
    Coulomb friction, motor torque and speed limits, joint stops, encoder
    quantisation, base-rate coupling through the kinematics.
controller
    Cascaded angle -> rate PI controller with anti-windup, gyro feed-forward,
    lock/follow modes and nadir-safe reference selection (compiled).
stepper
    :class:`StabilizationStepper`: the I/O-free real-time class (filter + aim + control).
stabilize
    Closed-loop simulation on a flight and the pipeline comparison of ``steadyaim stabilize``.
identify
    One-axis plant identification from the real bench recording; the shipped preset.

See ``docs/stabilization.md``.
"""

from __future__ import annotations

from .controller import MODES, ControllerParams
from .identify import (
    BenchPlantModel,
    BenchRecording,
    IdentificationResult,
    bench_plant_preset,
    identify_bench_plant,
    load_bench_recording,
    plot_identification,
    simulate_bench_plant,
)
from .plant import GimbalParams, GimbalPlant, JointParams, PlantState, boresight_turntable
from .stabilize import (
    PIPELINES,
    BaseMotion,
    PipelineResult,
    base_motion,
    compare_pipelines,
    los_error,
    no_stabilization,
    paper_open_loop,
    plot_pipelines,
    sensor_floor,
    simulate_closed_loop,
)
from .stepper import OUT_FIELDS, JointCommand, StabilizationStepper, StepperState, euler_rates_zxy

__all__ = [
    "MODES",
    "ControllerParams",
    "BenchPlantModel",
    "BenchRecording",
    "IdentificationResult",
    "bench_plant_preset",
    "identify_bench_plant",
    "load_bench_recording",
    "plot_identification",
    "simulate_bench_plant",
    "GimbalParams",
    "GimbalPlant",
    "JointParams",
    "PlantState",
    "boresight_turntable",
    "PIPELINES",
    "BaseMotion",
    "PipelineResult",
    "base_motion",
    "compare_pipelines",
    "los_error",
    "no_stabilization",
    "paper_open_loop",
    "plot_pipelines",
    "sensor_floor",
    "simulate_closed_loop",
    "OUT_FIELDS",
    "JointCommand",
    "StabilizationStepper",
    "StepperState",
    "euler_rates_zxy",
]
