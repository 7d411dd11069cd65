"""Control (rank 2): the gimbal plant, the servo controller, the real-time stepper, identification.

The modules (plant, controller, stepper, identify) and the closed-loop simulation on a
flight (:mod:`steadyaim.analysis.closed_loop`): docs/stabilization.md, "The pieces".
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
