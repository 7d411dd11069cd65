"""Closed-loop two-axis stabilisation: gimbal plant, servo controller, real-time stepper.

Modules
-------
identify
    One-axis plant identification from the real bench recording; the shipped preset.
"""

from __future__ import annotations

from .identify import (
    BenchPlantModel,
    BenchRecording,
    IdentificationResult,
    bench_plant_preset,
    identify_bench_plant,
    load_bench_recording,
    simulate_bench_plant,
)

__all__ = [
    "BenchPlantModel",
    "BenchRecording",
    "IdentificationResult",
    "bench_plant_preset",
    "identify_bench_plant",
    "load_bench_recording",
    "simulate_bench_plant",
]
