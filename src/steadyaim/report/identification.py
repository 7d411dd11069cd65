"""Figure of the bench-plant identification (:mod:`steadyaim.control.identify`)."""

from __future__ import annotations

from steadyaim.control.identify import IdentificationResult
from steadyaim.io.bench import BenchRecording
from steadyaim.report._figures import save_figure

__all__ = ["plot_identification"]


def plot_identification(rec: BenchRecording, result: IdentificationResult, path, *,
                        closed_loop_deg=None):
    """PNG: measured vs simulated angle, the residual, and the command; returns the Figure.

    ``closed_loop_deg`` (N,), optional: the firmware loop re-simulated on the
    model (:func:`simulate_bench_closed_loop`), drawn as well.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True,
                           gridspec_kw={"height_ratios": [3, 1.3, 1.3]})
    ax[0].plot(rec.t, rec.angle_deg, ".", ms=2.5, label="measured (gyro-integrated)")
    ax[0].plot(rec.t, result.simulated_deg, "-", lw=1.0,
               label="identified model, simulated from the measured command")
    if closed_loop_deg is not None:
        ax[0].plot(rec.t, closed_loop_deg, "--", lw=0.9,
                   label="firmware loop re-simulated on the model (reference only)")
    ax[0].set_ylabel("angle [deg]")
    m = result.model
    ax[0].set_title(
        f"bench gimbal: K={m.gain:.3f}, ωn={m.omega_n:.1f} rad/s, ζ={m.zeta:.3f}, "
        f"τ={m.delay_s * 1e3:.2f} ms; RMS error {result.rms_error_deg:.3f}°", fontsize=9)
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(rec.t, rec.angle_deg - result.simulated_deg, lw=0.8, label="open-loop fit")
    if closed_loop_deg is not None:
        ax[1].plot(rec.t, rec.angle_deg - closed_loop_deg, lw=0.8, label="closed-loop re-run")
        ax[1].legend(loc="upper right", fontsize=8)
    ax[1].set_ylabel("error [deg]")
    ax[2].plot(rec.t, rec.command_deg, lw=0.8)
    ax[2].set_ylabel("command u [deg]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, 120)
    return fig
