"""Review of issue 6: bad inputs to the real-time stepper are rejected before they touch
its state (a NaN encoder reading used to poison the controller's integrators for good)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from steadyaim.servo.stepper import StabilizationStepper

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
    """``python -m steadyaim.servo`` used to end in a traceback on a bad path."""
    from steadyaim.servo.identify import main

    f = tmp_path / "empty.txt"
    f.write_text("")
    argv = {
        "missing": [str(tmp_path / "nope.txt")],
        "directory": [str(tmp_path)],
        "empty": [str(f)],
        "out_is_file": ["--out", str(f)],
    }[kind]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("python -m steadyaim.servo: error:") and "\n" not in err, err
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
