"""filter_angles filters the independent channels of a model (paper, cv without a gate)
one column per thread from CHANNELS_APART_MIN rows: the numbers are those of the joint
kernel bit for bit (the joint run is forced by raising the threshold)."""

import numpy as np
import pytest

from steadyaim.estimation.kalman import api, filter_angles

N = api.CHANNELS_APART_MIN + 11


def _z(rng, order="C"):
    z = np.cumsum(rng.normal(0.0, 0.05, (N, 3)), axis=0)
    z = np.angle(np.exp(1j * z))  # through ±π
    z[rng.choice(N, N // 20, replace=False), rng.integers(0, 3, N // 20)] = np.nan  # dropouts
    z[:5, 1] = np.nan  # a column starting with a dropout (x0 from its first finite value)
    return np.asarray(z, order=order)


def _joint(monkeypatch, *args, **kw):
    with monkeypatch.context() as m:
        m.setattr(api, "CHANNELS_APART_MIN", 10**12)
        return filter_angles(*args, **kw)


CASES = [dict(model="paper"), dict(model="paper", q=1e-5, r=1e-4),
         dict(model="cv", dt=0.01), dict(model="cv", t="t"), dict(model="paper", t="t"),
         dict(model="cv", dt=0.01, accel_psd=0.3)]


@pytest.mark.parametrize("kw", CASES)
@pytest.mark.parametrize("branch", [{}, {"wrap": True}, {"unwrap": True}])
def test_channels_apart_equal_the_joint_kernel(monkeypatch, kw, branch):
    rng = np.random.default_rng(len(str(kw)) + len(branch))
    kw = dict(kw, **branch)
    if kw.get("t") == "t":
        kw["t"] = np.cumsum(rng.uniform(0.005, 0.02, N))
    calls = []
    orig = api._filter_channels
    monkeypatch.setattr(api, "_filter_channels", lambda *a: calls.append(1) or orig(*a))
    for order in ("C", "F"):
        z = _z(rng, order)
        ref = _joint(monkeypatch, z, **kw)
        got = filter_angles(z, **kw)
        assert np.array_equal(got, ref, equal_nan=True)
        if order == "C":  # in place (the columns of C-order out are not contiguous)
            inplace = z.copy()
            assert filter_angles(inplace, out=inplace, **kw) is inplace
            assert np.array_equal(inplace, ref, equal_nan=True)
        else:  # column-major z: column-major estimates, no copies
            assert got.flags.f_contiguous
    assert calls  # the threaded path ran


@pytest.mark.parametrize("kw", [dict(model="adaptive"), dict(model="paper", gate=9.0),
                                dict(model="cv", dt=0.01, gate=9.0)])
def test_coupled_channels_stay_joint(monkeypatch, kw):
    """A gate (the NIS over all channels) or adaptation couples the channels."""
    calls = []
    monkeypatch.setattr(api, "_filter_channels", lambda *a: calls.append(1))
    z = _z(np.random.default_rng(1))
    filter_angles(z, **kw)
    assert not calls


def test_errors_as_the_joint_kernel_names_them(monkeypatch):
    z = _z(np.random.default_rng(2))
    z[900, 2] = np.inf
    z[1200, 0] = np.inf
    with pytest.raises(ValueError) as joint:
        _joint(monkeypatch, z, model="paper")
    with pytest.raises(ValueError) as apart:
        filter_angles(z, model="paper")
    assert str(apart.value) == str(joint.value) and "row 900" in str(joint.value)
