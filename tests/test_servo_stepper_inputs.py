"""Stepper inputs: bad inputs to the real-time stepper are rejected before they touch
its state (a NaN encoder reading used to poison the controller's integrators for good)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from steadyaim.control.stepper import StabilizationStepper

TARGET = (0.5, 0.1)


def _started():
    st = StabilizationStepper()
    st.step(0.0, 0.1, 0.2, 0.3, gyro=(0.01, 0.0, 0.0), target=TARGET, encoders=(0.0, 0.0))
    return st


def _assert_same_state(a, b):
    assert a.started == b.started
    np.testing.assert_array_equal(a.t_last, b.t_last)  # NaN == NaN here
    np.testing.assert_array_equal(a.attitude, b.attitude)
    np.testing.assert_array_equal(a.controller, b.controller)


@pytest.mark.parametrize(
    "kwargs,words",
    [
        ({"encoders": (math.nan, 0.0)}, "encoders"),
        ({"encoders": (0.0, math.inf)}, "encoders"),
        ({"target": (0.5, 2.0)}, "target"),
        ({"target": (math.nan, 0.1)}, "target"),
        ({"gyro": (math.nan, 0.0, 0.0)}, "gyro"),
        ({"att": (0.1, math.nan, 0.3)}, "yaw, pitch and roll"),
    ],
)
def test_rejected_call_leaves_the_stepper_unchanged(kwargs, words):
    st = _started()
    before = st.state
    kw = {"gyro": (0.01, 0.0, 0.0), "target": TARGET, "encoders": (0.001, 0.0)}
    att = kwargs.pop("att", (0.15, 0.25, 0.3))  # differs: an early state change shows
    kw.update(kwargs)
    with pytest.raises(ValueError, match=words):
        st.step(0.001, *att, **kw)
    _assert_same_state(st.state, before)
    # and the next good call gives finite commands, as if the bad one never happened
    out = st.step(0.001, 0.1, 0.2, 0.3, gyro=(0.01, 0.0, 0.0), target=TARGET,
                  encoders=(0.001, 0.0))
    assert np.all(np.isfinite(out))
    ref = _started()
    np.testing.assert_array_equal(
        out, ref.step(0.001, 0.1, 0.2, 0.3, gyro=(0.01, 0.0, 0.0), target=TARGET,
                      encoders=(0.001, 0.0)))


def test_non_finite_time_rejected():
    st = StabilizationStepper()
    with pytest.raises(ValueError, match="t must be finite"):
        st.step(math.nan, 0.1, 0.2, 0.3, target=TARGET)
    assert not st.state.started
    st.step(0.0, 0.1, 0.2, 0.3, target=TARGET)  # still usable
    with pytest.raises(ValueError, match="t must be finite"):
        st.step(math.inf, 0.1, 0.2, 0.3, target=TARGET)



# ---------------------------------------------------------------- bench identification CLI


@pytest.mark.parametrize("kind", ["missing", "directory", "empty", "out_is_file"])
def test_bench_cli_bad_input_one_line_exit_2(tmp_path, capsys, kind):
    """``steadyaim bench`` (once ``python -m steadyaim.control``) used to end in a traceback
    on a bad path."""
    from steadyaim.cli import main

    f = tmp_path / "empty.txt"
    f.write_text("")
    argv = {
        "missing": [str(tmp_path / "nope.txt")],
        "directory": [str(tmp_path)],
        "empty": [str(f)],
        "out_is_file": ["--out", str(f)],
    }[kind]
    try:
        rc = main(["bench", *argv])
    except SystemExit as e:  # the output-path rule answers at parse time (argparse's exit 2)
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(("steadyaim: error:", "steadyaim bench: error:")) and "\n" not in err, err
    assert {"missing": "nope.txt", "directory": "directory", "empty": "too few samples",
            "out_is_file": "--out"}[kind] in err


# ---------------------------------------------------------------- stabilize --control-rate


def test_stabilize_slow_control_rate_names_the_option(capsys):
    """A control rate too slow for the rate loop used to report rate_bandwidth_hz, which
    the CLI has no option for; it now names --control-rate and the rate that works."""
    from steadyaim.cli import main

    assert main(["stabilize", "--wind", "weak", "--duration", "0.5", "--control-rate", "100",
                 "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("steadyaim: error: --control-rate 100 Hz") and "\n" not in err
    assert "use --control-rate >= 300" in err
    # the rate it names works (and is what the closed loop then runs at)
    assert main(["stabilize", "--wind", "weak", "--duration", "0.5", "--control-rate", "300",
                 "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["pipelines"]["closed_loop"]["control_rate_hz"] == pytest.approx(300.0)



# ---------------------------------------------------------------- torque saturation counted


def test_saturation_flags_count_what_the_true_motor_could_not_deliver():
    """torque_saturation_fraction used to count only the controller's own clip at the
    nominal ±torque_max. A true plant whose motor gives less (here its torque-speed line,
    no-load speed 0.15 rad/s) was under-counted (4.3 % instead of 11.7 % here). The flags
    now equal a loop written with the public API that flags a period when the controller
    clipped or the plant applied less than commanded."""
    from steadyaim.analysis.closed_loop import base_motion, simulate_closed_loop
    from steadyaim.control.plant import GimbalParams, GimbalPlant, JointParams
    from steadyaim.geometry.aiming import aim

    n, dt, m = 300, 0.01, 10
    t = np.arange(n) * dt
    att = np.stack([0.4 + 0.05 * np.sin(3 * t), 0.1 + 0.05 * np.sin(2.3 * t),
                    0.05 * np.sin(1.7 * t)], axis=-1)
    motion = base_motion(t, att, target=(0.6, 0.2))
    nominal = GimbalParams()
    slow = GimbalParams(azimuth=JointParams(inertia=0.02, viscous=0.02, coulomb=0.03,
                                            torque_max=1.5, rate_max=0.15),
                        pitch=nominal.pitch)
    res = simulate_closed_loop(motion, kalman=None, gimbal=nominal, plant=slow,
                               control_rate_hz=1000.0)

    L3 = motion.C_turntable_from_body
    st = StabilizationStepper(L3, dt=dt / m)
    a0 = aim(*motion.attitude_true[0], motion.target_azimuth, motion.target_pitch, mount=L3)
    pl = GimbalPlant(slow, q0=(a0[0], a0[1]))
    wT = motion.rates_body_true @ L3.T
    pl.set_base_rate(wT[0])
    flags = []
    for k in range(n):
        w1 = wT[k + 1] if k + 1 < n else wT[k]
        for i in range(m):
            args = motion.attitude_ins[k] if i == 0 else (None, None, None)
            out = st.step(t[k] + i * dt / m, *args, gyro=motion.gyro_body[k],
                          target=(motion.target_azimuth, motion.target_pitch),
                          encoders=pl.encoders()).copy()
            applied = pl.advance(out[4:6], wT[k] + (i + 1.0) / m * (w1 - wT[k]), dt / m)
            flags.append(bool(out[8]) or bool(np.any(np.abs(applied) < np.abs(out[4:6]) - 1e-12)))
    np.testing.assert_array_equal(res.torque_saturated, flags)
    frac = res.metrics()["torque_saturation_fraction"]
    assert 0.08 < frac < 0.2
