"""Estimation (rank 1): filters and estimators that turn measurements into states.

* :mod:`~steadyaim.estimation.kalman` — the paper's discrete Kalman filter
  (eqs. 20-30, Table 1) and its constant-velocity / adaptive relatives;
* :mod:`~steadyaim.estimation.attitude` — the one place the body attitude is filtered
  before aiming: the stepper's one-sample :class:`~.attitude.AttitudeFilter` (gyro
  propagation, latency prediction) and its batch form :func:`~.attitude.filter_attitude`
  (what the log replay runs);
* :mod:`~steadyaim.estimation.mount` — the mounting-error calibration (L3 measured
  from paired attitudes or landmark sightings);
* :mod:`~steadyaim.estimation.ahrs` — IMU orientation estimation (the gimbal's own
  attitude: MEKF, Madgwick, Mahony) and the BROAD benchmark's scoring.
"""
