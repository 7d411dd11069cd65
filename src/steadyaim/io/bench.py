"""Bench gimbal recordings and identified plant presets (:mod:`steadyaim.control.identify`
computes on them).

* :class:`BenchRecording` / :func:`load_bench_recording` — the bench's text dump
  ``time_us, angle, rate, integrator, command`` (``tests/data/gimbal_bench`` of a source
  checkout, mmorub/gimbal2022 @faf7948);
* :func:`write_bench_preset` — an identification result in the TOML format of the
  shipped preset ``steadyaim/data/bench_plant.toml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from steadyaim.io.files import read_text, write_output

__all__ = ["BenchRecording", "load_bench_recording", "write_bench_preset"]


@dataclass(frozen=True)
class BenchRecording:
    """A bench step-response recording.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time in seconds.
    angle_deg, rate_dps, integrator, command_deg : ndarray, shape (N,)
        Payload angle (deg, integrated gyro), rate (deg/s, gyro), the controller's
        integrator state and the motor command (deg of field angle).
    """

    t: np.ndarray
    angle_deg: np.ndarray
    rate_dps: np.ndarray
    integrator: np.ndarray
    command_deg: np.ndarray

    @property
    def dt(self) -> float:
        """Median sample interval in seconds."""
        return float(np.median(np.diff(self.t)))


def load_bench_recording(path) -> BenchRecording:
    """Read the text dump ``time_us, angle, rate, integrator, command`` (one sample a line).

    Raises
    ------
    ValueError
        If a line does not have five numeric fields or time does not increase.
    """
    path = Path(path)
    rows = []
    # the shared rules: a regular, bounded UTF-8 file (no /dev/zero), errors name it
    text = read_text(path, "bench recording")
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        parts = line.split(",")
        if len(parts) != 5:
            raise ValueError(
                f"{path}:{lineno}: expected 5 comma-separated fields, got {len(parts)}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise ValueError(f"{path}:{lineno}: non-numeric field in {line!r}") from None
    if len(rows) < 10:
        raise ValueError(f"{path}: too few samples ({len(rows)})")
    d = np.asarray(rows)
    t = d[:, 0] * 1e-6
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{path}: time does not increase")
    return BenchRecording(t - t[0], d[:, 1], d[:, 2], d[:, 3], d[:, 4])


def write_bench_preset(result, path, *, source: str) -> None:
    """Write an identification result
    (:class:`steadyaim.control.identify.IdentificationResult`) in the format of the
    shipped preset, ``steadyaim/data/bench_plant.toml``."""
    import tomli_w

    s = result.summary()
    doc = {
        "model": {**s["parameters"], "dt": s["dt"]},
        "fit": {
            "source": source,
            "method": "output-error least squares (scipy.optimize.least_squares), "
                      "stderr from the Jacobian",
            "gyro_drift_dps": s["gyro_drift_dps"],
            "rms_error_deg": s["rms_error_deg"],
            "max_error_deg": s["max_error_deg"],
            "n_samples": s["n_samples"],
            "stderr": s["stderr"],
        },
    }
    header = (
        "# One-axis bench gimbal plant identified by steadyaim.control.identify\n"
        "# angle'' + 2 zeta omega_n angle' + omega_n^2 angle = gain omega_n^2 (u(t - delay) - u0)\n"
        "# units: gain deg/deg, omega_n rad/s, delay_s s, command_offset_deg deg, dt s\n"
    )
    write_output(path, header + tomli_w.dumps(doc), "bench file")
