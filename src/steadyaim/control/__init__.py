"""Control (rank 2): the gimbal plant, the servo controller, the real-time stepper, identification.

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
identify
    One-axis plant identification from the real bench recording (read by
    :mod:`steadyaim.io.bench`); the shipped preset.

The closed-loop simulation on a flight lives in :mod:`steadyaim.analysis.closed_loop`.
See ``docs/stabilization.md``.
"""

from __future__ import annotations

from steadyaim.control.controller import MODES, ControllerParams
from steadyaim.control.identify import (
    BenchPlantModel,
    IdentificationResult,
    bench_plant_preset,
    identify_bench_plant,
    simulate_bench_plant,
)
from steadyaim.control.plant import (
    GimbalParams,
    GimbalPlant,
    JointParams,
    PlantState,
)
from steadyaim.control.stepper import (
    OUT_FIELDS,
    JointCommand,
    StabilizationStepper,
    StepperState,
    euler_rates_zxy,
)

__all__ = [
    "MODES",
    "ControllerParams",
    "BenchPlantModel",
    "IdentificationResult",
    "bench_plant_preset",
    "identify_bench_plant",
    "simulate_bench_plant",
    "GimbalParams",
    "GimbalPlant",
    "JointParams",
    "PlantState",
    "OUT_FIELDS",
    "JointCommand",
    "StabilizationStepper",
    "StepperState",
    "euler_rates_zxy",
]
