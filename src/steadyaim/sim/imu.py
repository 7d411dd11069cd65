"""A simulated MEMS IMU on the gimbal base, and the attitude ``steadyaim.ahrs`` makes of it.

The sensor axes are the body axes (x right, y forward, z up), the IMU sampled at the
flight's rate. Per sample, with the true C_body_from_geo (ENU):

* gyro  = ω_body + b(t) + white noise, b a turn-on offset plus a random walk (bias
  instability);
* acc   = C (g e_z) + b_a + white noise + motor vibration (the simulated UAV only
  rotates: no translational acceleration);
* mag   = C m_enu + hard-iron offset + a slowly varying motor field (first-order
  Gauss-Markov, body frame: current changes with throttle) + white noise.

:func:`ahrs_flight` runs :func:`steadyaim.ahrs.run` on those samples and returns a copy
of the :class:`~steadyaim.sim.Flight` whose ``attitude_ins`` is the AHRS estimate (the
attitude-angle error becomes what the estimator leaves) and whose ``gyro_body`` is the
gyro corrected by the estimator's bias, so every pipeline of ``steadyaim stabilize``
runs on what a real sensor allows. Without the magnetometer (6D) the heading is aligned
to the true one once, at the first sample (as a gimbal would take it from the vehicle's
INS at power-up), and then only the gyro keeps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from steadyaim.sim.ins import gauss_markov

__all__ = ["ImuModel", "simulate_imu", "ahrs_flight"]

_DEG = math.pi / 180.0
G0 = 9.80665


@dataclass(frozen=True)
class ImuModel:
    """Errors of a consumer MEMS IMU (ICM-42688 / MPU-6000 class) near gimbal motors, SI."""

    gyr_noise: float = 0.01 * _DEG  #: rad/s/√Hz
    gyr_bias_sigma: float = 0.3 * _DEG  #: turn-on bias std, rad/s (after a power-on calibration)
    gyr_bias_rw: float = 0.01 * _DEG  #: bias random walk, rad/s/√s
    acc_noise: float = 150e-6 * G0  #: m/s²/√Hz
    acc_bias_sigma: float = 0.05  #: m/s² per axis
    acc_vibration: float = 0.3  #: white motor vibration, m/s² RMS per sample and axis
    mag_enu: tuple[float, float, float] = (0.0, 20.0, -44.0)  #: µT, a mid-latitude field
    mag_noise: float = 0.3  #: µT RMS per sample and axis
    mag_hard_iron: float = 2.0  #: residual hard-iron offset std after calibration, µT
    mag_motor: float = 3.0  #: motor field std, µT (body frame) ...
    mag_motor_tau: float = 2.0  #: ... and its correlation time, s

    def __post_init__(self):
        for k, v in self.__dict__.items():
            vals = v if isinstance(v, tuple) else (v,)
            if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
                raise ValueError(f"ImuModel.{k} must be finite; got {v!r}")
            if k != "mag_enu" and v < 0:
                raise ValueError(f"ImuModel.{k} must be >= 0; got {v!r}")


def simulate_imu(C_body_from_geo, rates_body, dt: float, model: ImuModel | None = None,
                 *, rng: np.random.Generator):
    """(gyr, acc, mag, gyro_bias) for the attitude history; shapes (N, 3)."""
    m = model or ImuModel()
    C = np.asarray(C_body_from_geo, dtype=float)
    w = np.asarray(rates_body, dtype=float)
    n = C.shape[0]
    sq = 1.0 / math.sqrt(dt)  # white noise per sample from a density
    bias = (m.gyr_bias_sigma * rng.standard_normal(3)
            + np.cumsum(m.gyr_bias_rw * math.sqrt(dt) * rng.standard_normal((n, 3)), axis=0))
    gyr = w + bias + m.gyr_noise * sq * rng.standard_normal((n, 3))
    f = C @ np.array([0.0, 0.0, G0])
    acc = (f + m.acc_bias_sigma * rng.standard_normal(3)
           + m.acc_noise * sq * rng.standard_normal((n, 3))
           + m.acc_vibration * rng.standard_normal((n, 3)))
    mag = (C @ np.asarray(m.mag_enu, dtype=float) + m.mag_hard_iron * rng.standard_normal(3)
           + gauss_markov(n, dt, m.mag_motor, m.mag_motor_tau, rng)
           + m.mag_noise * rng.standard_normal((n, 3)))
    return gyr, acc, mag, bias


def ahrs_flight(flight, model: ImuModel | None = None, *, method: str = "mekf",
                use_mag: bool = True, seed: int | None = None):
    """A copy of ``flight`` whose INS is a simulated IMU through ``steadyaim.ahrs``.

    Returns ``(flight_ahrs, info)``; ``info`` holds the AHRS attitude error (total,
    heading, inclination RMS over the aiming window, degrees) and the fractions of
    samples flagged magnetically disturbed and at rest.
    """
    from steadyaim.estimation import ahrs
    from steadyaim.geometry.rotations import (
        euler_from_matrix,
        matrix_from_quat,
        quat_from_matrix,
        quat_multiply,
    )

    seq = "zxy"  # Flight.attitude_true's sequence
    rng = np.random.default_rng([int(flight.seed if seed is None else seed), 0x1A4B])
    C = flight.C_body_from_geo_true
    gyr, acc, mag, _ = simulate_imu(C, flight.rates_body_true, flight.dt, model, rng=rng)
    f = ahrs.AhrsFilter(method, rate_hz=1.0 / flight.dt, use_mag=use_mag)
    res = f.run(gyr, acc, mag if use_mag else None)
    q_true = quat_from_matrix(np.swapaxes(C, -1, -2), order="wxyz", check=False)  # q_geo_from_body
    q = res.q
    if not use_mag:
        # 6D: the heading is aligned once, at the first sample, to the true one (as to
        # the vehicle's INS at power-up), then left to the gyro
        e = ahrs.error_quaternion(q_true[:1], q[:1])[0]
        psi = 2.0 * math.atan2(e[3], e[0])
        rot = np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])
        q = quat_multiply(rot, q)
    # wxyz q_enu_from_body -> C_body_from_geo
    C_est = np.swapaxes(matrix_from_quat(q, order="wxyz", check=False), -1, -2)
    yaw, pitch, roll = euler_from_matrix(C_est, sequence=seq)
    att = np.column_stack([yaw, pitch, roll])
    ref = flight.attitude_true
    att = att + 2 * np.pi * np.round((ref - att) / (2 * np.pi))  # within π of the truth
    tot, head, incl = ahrs.error_angles(ahrs.error_quaternion(q, q_true))
    w = flight.window

    def rms(x):
        return float(np.degrees(np.sqrt(np.mean(x[w] ** 2))))

    info = {
        "ins": f"simulated MEMS IMU through steadyaim.ahrs ({method}"
               f"{'' if use_mag else ', 6D'})",
        "attitude_error_total_rms_deg": rms(tot),
        "attitude_error_heading_rms_deg": rms(head),
        "attitude_error_inclination_rms_deg": rms(incl),
        "mag_disturbed_fraction": float(res.mag_disturbed[w].mean()),
        "rest_fraction": float(res.rest[w].mean()),
    }
    new = replace(flight, attitude_ins=att, ins_error=att - flight.attitude_true,
                  gyro_body=gyr - f.bias if method == "mekf" else gyr)
    return new, info
