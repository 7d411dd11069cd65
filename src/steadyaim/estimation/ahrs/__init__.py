"""IMU orientation estimation (AHRS): the gimbal's own attitude from gyro, accelerometer
and magnetometer.

Quaternions are **wxyz**, ``q_geo_from_sensor`` with geo = **ENU**:
``v_enu = q ⊗ v_sensor ⊗ q⁻¹``. See ``docs/ahrs.md``.
"""

from .api import estimate, run
from .broad import (
    BroadTrial,
    broad_rmse,
    broad_start_quaternion,
    error_angles,
    error_quaternion,
    load_broad,
    quat_from_acc_mag,
)
from .filters import (
    METHODS,
    AhrsFilter,
    AhrsResult,
    AhrsState,
    MadgwickParams,
    MahonyParams,
    MekfParams,
    check_inputs,
)
from .offline import smooth

__all__ = [
    "METHODS",
    "AhrsFilter",
    "AhrsResult",
    "AhrsState",
    "MadgwickParams",
    "MahonyParams",
    "MekfParams",
    "BroadTrial",
    "broad_rmse",
    "check_inputs",
    "error_angles",
    "error_quaternion",
    "estimate",
    "load_broad",
    "quat_from_acc_mag",
    "broad_start_quaternion",
    "run",
    "smooth",
]
