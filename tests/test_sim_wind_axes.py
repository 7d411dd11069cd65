"""Dryden turbulence in the standard's low-altitude wind axes (wind.turbulence_axes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from steadyaim.geometry.rotations import attitude_matrix
from steadyaim.sim import load_scenario, preset_scenario
from steadyaim.sim.flight import flight_wind
from steadyaim.sim.scenario import preset_path
from steadyaim.sim.wind import dryden_low_altitude

D = math.pi / 180


def test_wind_axes_components_have_the_standards_statistics_in_geographic_axes():
    scn = preset_scenario("strong").replace(turbulence_axes="wind", mean_wind_from=120 * D,
                                            gust_amplitude=(0.0, 0.0, 0.0))
    n = 400_000
    w_body = flight_wind(scn, n, np.random.default_rng(0))
    geo = w_body @ attitude_matrix(*scn.attitude)  # C^T w, row vectors
    p = dryden_low_altitude(scn.altitude, scn.airframe.airspeed, scn.w20)
    sv, su, sw = p.sigma
    # vertical: sigma_w; along the mean wind (blowing towards 300 deg): sigma_u
    a = 300 * D
    along = geo @ np.array([math.sin(a), math.cos(a), 0.0])
    assert geo[:, 2].std() == pytest.approx(sw, rel=0.05)
    assert along.std() == pytest.approx(su, rel=0.08)
    # the body axes see the rotated covariance, not the body-axis shortcut's diagonal
    body = preset_scenario("strong").replace(turbulence_axes="body",
                                             gust_amplitude=(0.0, 0.0, 0.0))
    wb = flight_wind(body, n, np.random.default_rng(0))
    assert wb[:, 2].std() == pytest.approx(sw, rel=0.05)  # shortcut: w along body z
    assert abs(w_body[:, 2].std() - sw) > 0.1 * sw


_PRESET_WIND_KEYS = ('turbulence_axes = "wind"', "mean_wind_from_deg", "rotational = true")


def _with(text_key: str) -> str:
    """The weak preset with its optional wind keys removed and ``text_key`` added."""
    lines = [ln for ln in preset_path("weak").read_text().splitlines(keepends=True)
             if not ln.startswith(_PRESET_WIND_KEYS)]
    t = "".join(lines)
    return t.replace("turbulence = true\n", "turbulence = true\n" + text_key + "\n")


def test_wind_axes_keys_validated(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text(_with('turbulence_axes = "wind"\nmean_wind_from_deg = 120.0'))
    s = load_scenario(p)
    assert s.turbulence_axes == "wind" and s.mean_wind_from == pytest.approx(120 * D)
    p.write_text(_with('turbulence_axes = "wind"'))
    with pytest.raises(ValueError, match="missing field 'wind.mean_wind_from_deg'"):
        load_scenario(p)
    p.write_text(_with('turbulence_axes = "earth"'))
    with pytest.raises(ValueError, match="wind.turbulence_axes must be one of"):
        load_scenario(p)
    p.write_text(_with(""))
    assert load_scenario(p).turbulence_axes == "body"  # absent key: the body-axis form
    assert load_scenario(p).rotational_turbulence is False
    p.write_text(_with("rotational = true"))
    assert load_scenario(p).rotational_turbulence is True
    p.write_text(_with("rotational = 1"))
    with pytest.raises(ValueError, match="wind.rotational must be true or false"):
        load_scenario(p)
    # the shipped presets use the standard's axes and the rotational gusts
    for name in ("weak", "strong"):
        scn = preset_scenario(name)
        assert scn.turbulence_axes == "wind" and scn.rotational_turbulence is True
        assert scn.mean_wind_from == pytest.approx(320 * D)


def test_rotational_p_gust_variance_closed_form_and_linear_gusts_untouched():
    from steadyaim.sim.flight import flight_wind_and_rates

    base = preset_scenario("strong").replace(gust_amplitude=(0.0, 0.0, 0.0),
                                             rotational_turbulence=False)
    rot = base.replace(rotational_turbulence=True)
    n = 300_000
    w0, r0 = flight_wind_and_rates(base, n, np.random.default_rng(4))
    w1, r1 = flight_wind_and_rates(rot, n, np.random.default_rng(4))
    assert r0 is None and np.array_equal(w0, w1)  # drawn after the linear gusts
    p = dryden_low_altitude(base.altitude, base.airframe.airspeed, base.w20)
    V, b, sw, Lw = p.airspeed, base.airframe.span, p.sigma[2], p.length[2]
    # integral of the one-sided MIL-F-8785C p_g spectrum over omega (Lorentzian)
    tau = 4 * b / (math.pi * V)
    var = sw**2 / (V * Lw) * 0.8 * (math.pi * Lw / (4 * b)) ** (1 / 3) * math.pi / (2 * tau)
    assert r1[:, 1].std() == pytest.approx(math.sqrt(var), rel=0.05)  # p_g about body y
    # q_g = (s/V)/(1 + (4b/piV)s) w_g: its variance is the integral of
    # (w/V)^2 / (1 + (4bw/piV)^2) Phi_w(w) up to the Nyquist frequency
    from scipy.integrate import quad

    def phi_w(om):
        x = Lw * om / V
        return sw**2 * Lw / (math.pi * V) * (1 + 3 * x * x) / (1 + x * x) ** 2

    var_q = quad(lambda om: (om / V) ** 2 / (1 + (tau * om) ** 2) * phi_w(om), 0,
                 math.pi / base.dt, limit=200)[0]
    assert r1[:, 0].std() == pytest.approx(math.sqrt(var_q), rel=0.1)  # q_g about body x


@pytest.mark.parametrize("b1,b0,a1,a0,fs", [(1 / 25.0, 0.0, 4 * 1.2 / (math.pi * 25), 1.0, 100.0),
                                           (-1 / 30.0, 0.0, 3 * 2.0 / (math.pi * 30), 1.0, 500.0),
                                           (0.5, 2.0, 3.0, 1.0, 50.0)])
def test_closed_form_bilinear_equals_scipy(b1, b0, a1, a0, fs):
    from scipy.signal import bilinear

    from steadyaim.sim.wind import bilinear_first_order

    b, a = bilinear_first_order(b1, b0, a1, a0, fs)
    bs, as_ = bilinear([b1, b0], [a1, a0], fs=fs)
    np.testing.assert_allclose(b, bs, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(a, as_, rtol=1e-13, atol=1e-16)
