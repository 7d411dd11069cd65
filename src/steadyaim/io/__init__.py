"""Input and output of data (rank 2): nothing here computes a result.

The one layer below ``report`` that opens files (``tests/test_architecture.py`` checks
it): the analyses, the simulation and the estimators get records and return data.

* :mod:`~steadyaim.io.files` — the bounded reader every input file goes through (text,
  CSV and TOML; errors name the file, the line and the column);
* :mod:`~steadyaim.io.logs` — flight-log readers (PX4 ULog, ArduPilot DataFlash and
  .tlog, DJI CSV) assembling one :class:`~steadyaim.io.logs.FlightLog`;
* :mod:`~steadyaim.io.mountfile` — MOUNT.toml, the calibrated mount;
* :mod:`~steadyaim.io.tables` — the calibration CSV tables;
* :mod:`~steadyaim.io.imu` — raw IMU recordings (BROAD trials, CSV, ULog, DataFlash);
* :mod:`~steadyaim.io.bench` — the bench gimbal recording and identified plant presets;
* :mod:`~steadyaim.io.targets` — a fleet's per-log targets CSV;
* :mod:`~steadyaim.io.results` — the files the studies keep (a sweep's directory with
  its resume, a fleet's ``fleet.parquet``);
* :mod:`~steadyaim.io.mavlink` — MAVLink 2 links, routing table and signing keys of
  ``steadyaim serve``.
"""
