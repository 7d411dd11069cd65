"""Public AHRS filters: parameters, state, the filter (batch and one-sample stepper) and
the input checks. The batch entry points :func:`~steadyaim.estimation.ahrs.api.run` and
:func:`~steadyaim.estimation.ahrs.api.estimate` are in :mod:`steadyaim.estimation.ahrs.api`,
above this module and the offline smoother (:mod:`steadyaim.estimation.ahrs.offline`).

Quaternions leaving this module are **wxyz**, ``q_geo_from_sensor`` with the
geographic frame **ENU** (x East, y North, z Up): ``v_geo = q ⊗ v_sensor ⊗ q⁻¹``.
Gyro in rad/s, accelerometer in m/s² (specific force: +9.81 along the sensor's up
axis at rest), magnetometer in any unit (only its direction and norm relative to
its own reference are used). North is magnetic North (add the declination
yourself).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, fields, replace

import numpy as np

from steadyaim._validate import (
    MAX_ACC_M_S2,
    MAX_GYRO_RAD_S,
    MAX_MAG,
    RATE_HZ_RANGE,
    check_abs_bound,
)

from . import _classic, _mekf, _steps
from .broad import quat_from_acc_mag

__all__ = [
    "METHODS",
    "MekfParams",
    "MadgwickParams",
    "MahonyParams",
    "AhrsState",
    "AhrsResult",
    "AhrsFilter",
    "check_inputs",
]

METHODS: tuple[str, ...] = ("mekf", "mekf_offline", "madgwick", "mahony")

_DEG = math.pi / 180.0
G0 = 9.80665


def _check_nonnegative(params) -> None:
    """Every field of a Params dataclass a finite number >= 0 (a ValueError naming it)."""
    for f in fields(params):
        v = getattr(params, f.name)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{type(params).__name__}.{f.name} must be a finite number >= 0; "
                             f"got {v!r}")


@dataclass(frozen=True)
class MekfParams:
    """Parameters of the error-state Kalman filter (``method="mekf"``), SI units.

    The defaults are physical values for a consumer/industrial MEMS IMU and for a
    sensor that is moved about but does not travel (a gimbal, a hand-held or
    body-worn sensor), not values fitted to a data set; ``docs/ahrs.md`` gives
    the reasoning for each.
    """

    #: gyro white-noise density (rad/s/√Hz); 0.01 °/s/√Hz is typical of MEMS gyros.
    gyr_noise: float = 0.01 * _DEG
    #: residual gyro scale-factor + misalignment error (fraction; process noise ∝ |ω|) ...
    gyr_scale_error: float = 0.005
    #: ... and the correlation time of the attitude error it causes (s).
    gyr_scale_tau: float = 0.5
    #: gyro bias instability as a random walk (rad/s/√s): 0.1 °/s per 100 s.
    bias_rw: float = 0.1 * _DEG / 10.0
    #: initial bias uncertainty (rad/s).
    bias_sigma_init: float = 0.5 * _DEG
    #: largest bias magnitude accepted per axis (rad/s).
    bias_clip: float = 2.0 * _DEG
    #: accelerometer white-noise density (m/s²/√Hz), 300 µg/√Hz.
    acc_noise: float = 300e-6 * G0
    #: leak time constant of the high-passed velocity (s; VQF's tau_acc is 3 s; chosen by
    #: leave-one-out).
    vel_tau: float = 6.0
    #: std of the high-passed horizontal velocity (m/s) ...
    vel_sigma: float = 0.5
    #: ... and its correlation time (s); with vel_sigma the pseudo-measurement PSD.
    vel_corr_time: float = 1.0
    #: NIS (2 dof) above which the velocity update is down-weighted (99.9 %).
    acc_gate: float = 13.8
    #: heading std of the undisturbed indoor/outdoor field (rad) ...
    mag_heading_sigma: float = 3.0 * _DEG
    #: ... and its correlation time (s; chosen by leave-one-out between 1.5 s and 3 s).
    mag_corr_time: float = 1.5
    #: field norm deviation (fraction of the reference) beyond which it is disturbed.
    mag_norm_th: float = 0.1
    #: dip-angle deviation (rad) beyond which the field is disturbed.
    mag_dip_th: float = 10.0 * _DEG
    #: longest rejection (s) before the current field is adopted anyway.
    mag_max_rejection: float = 60.0
    #: a steady new field lasting this long (s) becomes the reference.
    mag_new_time: float = 20.0
    #: reference norm/dip adaptation time constant while undisturbed (s).
    mag_ref_tau: float = 20.0
    #: a field must be consistent this long (s) before it corrects the heading again
    #: (VQF's magMinUndisturbedTime is 0.5 s; chosen by leave-one-out, docs/ahrs.md).
    mag_min_undisturbed: float = 0.0
    #: a steady new field only counts while the sensor turns faster than this (rad/s):
    #: a field that moves with the sensor (attached magnet) is not steady then (VQF's).
    mag_new_min_gyr: float = 20.0 * _DEG
    #: heading disagreement (rad; magnetometer vs the gyro-propagated heading, low-passed)
    #: beyond 3 σ of the heading above which the field is disturbed; 0 switches the test
    #: off (chosen by leave-one-out, docs/ahrs.md) ...
    mag_heading_th: float = 0.0
    #: ... and the low-pass time constant of that disagreement (s).
    mag_heading_tau: float = 1.0
    #: memory (s) of the sensor-fixed field offset estimate (a magnet attached to the
    #: sensor, hard iron), estimated from the gyro alone; 0 switches it off (chosen by
    #: leave-one-out).
    mag_offset_tau: float = 20.0
    #: time between the two field samples of one offset equation (s).
    mag_offset_dt: float = 0.5
    #: information (rad²) in the offset's weakest direction needed to apply it.
    mag_offset_info: float = 2.0
    #: error of one offset equation without rotation (fraction of the field: magnetometer
    #: noise, field gradients); with gyr_scale_error it weights each equation by
    #: 1 / (1 + (gyr_scale_error · φ / this)²), φ the rotation between its two samples;
    #: 0 = unweighted (chosen by leave-one-out between 0.5 % and 1 %).
    mag_offset_noise: float = 0.01
    #: the offset is applied only when its Wald statistic bᵀ Cov(b)⁻¹ b, with the covariance
    #: from the equations' residual scatter, exceeds this: χ²(3 dof) at 99.9 %; 0 = no test.
    mag_offset_significance: float = 16.27
    #: the heading update corrects the gyro bias too (1) or the heading only (0, as VQF;
    #: chosen by leave-one-out).
    mag_corrects_bias: float = 0.0
    #: rest detection: gyro deviation from its low-pass (rad/s).
    rest_gyr_th: float = 2.0 * _DEG
    #: rest detection: accelerometer deviation from its low-pass (m/s²).
    rest_acc_th: float = 0.5
    #: rest detection: minimum steady time (s).
    rest_min_t: float = 1.5
    #: rest detection: low-pass time constant (s).
    rest_tau: float = 0.5
    #: residual angular-rate std while "at rest" (rad/s) (table vibration, drift).
    rest_gyr_sigma: float = 0.05 * _DEG
    #: residual tilt std of the low-passed accelerometer at rest (rad), e.g. acc bias.
    rest_tilt_sigma: float = 0.3 * _DEG
    #: initial tilt and heading std (rad).
    tilt_sigma_init: float = 5.0 * _DEG
    heading_sigma_init: float = 5.0 * _DEG
    #: update (covariance) rate (Hz); the strapdown part runs at the sample rate.
    update_rate_hz: float = 25.0

    def __post_init__(self):
        _check_nonnegative(self)
        for name in ("vel_tau", "rest_tau", "update_rate_hz", "mag_ref_tau", "mag_new_time",
                     "acc_gate", "mag_heading_tau"):
            if getattr(self, name) <= 0:
                raise ValueError(f"MekfParams.{name} must be > 0")

    def replace(self, **changes) -> MekfParams:
        return replace(self, **changes)

    def vector(self, rate_hz: float, use_mag: bool) -> np.ndarray:
        """The kernel's parameter vector (see ``_mekf`` for the layout)."""
        p = np.zeros(_mekf.N_PARAMS)
        p[_mekf.P_DT] = 1.0 / rate_hz
        p[_mekf.P_QG] = self.gyr_noise**2
        p[_mekf.P_SCALE] = self.gyr_scale_error
        p[_mekf.P_TAUS] = self.gyr_scale_tau
        p[_mekf.P_QB] = self.bias_rw**2
        p[_mekf.P_B0] = self.bias_sigma_init
        p[_mekf.P_QA] = self.acc_noise**2
        p[_mekf.P_TAUW] = self.vel_tau
        p[_mekf.P_RW] = self.vel_sigma**2 * self.vel_corr_time
        p[_mekf.P_GATE] = self.acc_gate
        p[_mekf.P_RM] = self.mag_heading_sigma**2 * self.mag_corr_time
        p[_mekf.P_MNORM] = self.mag_norm_th
        p[_mekf.P_MDIP] = self.mag_dip_th
        p[_mekf.P_MMAXREJ] = self.mag_max_rejection
        p[_mekf.P_MNEW] = self.mag_new_time
        p[_mekf.P_RESTG] = self.rest_gyr_th
        p[_mekf.P_RESTA] = self.rest_acc_th
        p[_mekf.P_RESTT] = self.rest_min_t
        p[_mekf.P_RESTTAU] = self.rest_tau
        p[_mekf.P_RESTRB] = self.gyr_noise**2 + self.rest_gyr_sigma**2 * 1.0
        p[_mekf.P_RESTRA] = self.rest_tilt_sigma**2 * 1.0
        p[_mekf.P_M] = max(1.0, float(round(rate_hz / self.update_rate_hz)))
        p[_mekf.P_USEMAG] = 1.0 if use_mag else 0.0
        p[_mekf.P_TILT0] = self.tilt_sigma_init
        p[_mekf.P_HEAD0] = self.heading_sigma_init
        p[_mekf.P_BCLIP] = self.bias_clip
        p[_mekf.P_MREFTAU] = self.mag_ref_tau
        p[_mekf.P_W0] = self.vel_sigma
        p[_mekf.P_MMINUND] = self.mag_min_undisturbed
        p[_mekf.P_MNEWGYR] = self.mag_new_min_gyr
        p[_mekf.P_MDISTH] = self.mag_heading_th
        p[_mekf.P_MDISTAU] = self.mag_heading_tau
        p[_mekf.P_HITAU] = self.mag_offset_tau
        p[_mekf.P_HIDT] = self.mag_offset_dt
        p[_mekf.P_HIINFO] = self.mag_offset_info
        p[_mekf.P_MAGBIAS] = self.mag_corrects_bias
        p[_mekf.P_HIEPS] = self.mag_offset_noise
        p[_mekf.P_HIWALD] = self.mag_offset_significance
        return p


@dataclass(frozen=True)
class MadgwickParams:
    """Madgwick's gradient-descent filter. ``beta`` (rad/s): gain; 0.1 is the
    reference code's default; BROAD's best common value over its 39 trials is 0.12."""

    beta: float = 0.1

    def __post_init__(self):
        _check_nonnegative(self)


@dataclass(frozen=True)
class MahonyParams:
    """Mahony's explicit complementary filter. ``kp`` (rad/s) and ``ki`` (rad/s²)
    as in the reference code (which stores 2·Kp and 2·Ki); its defaults 0.5 and 0.
    BROAD's best common values over its 39 trials: kp=0.74, ki=0.0012."""

    kp: float = 0.5
    ki: float = 0.0

    def __post_init__(self):
        _check_nonnegative(self)


_PARAMS = {"mekf": MekfParams, "mekf_offline": MekfParams, "madgwick": MadgwickParams,
           "mahony": MahonyParams}


def make_params(method: str, params=None, **overrides):
    """Params object for ``method`` from an instance, a dict and/or keyword overrides."""
    check_method(method)
    cls = _PARAMS[method]
    if params is None:
        params = cls()
    elif isinstance(params, dict):
        overrides = {**params, **overrides}
        params = cls()
    elif not isinstance(params, cls):
        raise ValueError(f"params for method {method!r} must be {cls.__name__}; got "
                         f"{type(params).__name__}")
    if overrides:
        known = {f.name for f in fields(cls)}
        bad = sorted(set(overrides) - known)
        if bad:
            raise ValueError(f"unknown parameter(s) for {method!r}: {', '.join(bad)} "
                             f"(known: {', '.join(sorted(known))})")
        params = replace(params, **overrides)
    return params


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    return method


@dataclass(frozen=True)
class AhrsState:
    """A snapshot of a filter: ``method`` and its internal state vector (copied).

    ``q`` is the current orientation (wxyz, q_enu_from_sensor); ``bias`` the gyro
    bias estimate (rad/s, sensor frame; zeros for Madgwick, Mahony's integral term
    otherwise)."""

    method: str
    vector: np.ndarray = field(repr=False)
    q: np.ndarray
    bias: np.ndarray

    def copy(self) -> AhrsState:
        return AhrsState(self.method, self.vector.copy(), self.q.copy(), self.bias.copy())


@dataclass
class AhrsResult:
    """Output of a batch run. ``q`` (N, 4) wxyz q_enu_from_sensor. ``heading_free``:
    True when no magnetometer was used (the heading is then relative to the first
    sample's). Flags (N,) bool, all False for methods that do not produce them:
    ``rest``, ``mag_disturbed`` (the field was rejected), ``acc_disturbed`` (the
    acceleration update was down-weighted), ``mag_used`` (a heading update used the
    magnetometer in the latest update interval). ``attitude_cov`` (N, 3, 3) rad²
    global-frame attitude covariance (MEKF only, else None). ``warnings``: notes
    about the input (units, degraded magnetometer)."""

    q: np.ndarray
    heading_free: bool
    rest: np.ndarray
    mag_disturbed: np.ndarray
    acc_disturbed: np.ndarray
    mag_used: np.ndarray
    attitude_cov: np.ndarray | None = None
    method: str = "mekf"
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.q.shape[0])


_H = math.sqrt(0.5)


def _enu_to_nwu(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([_H * (w + z), _H * (x + y), _H * (y - x), _H * (z - w)])


class AhrsFilter:
    """One orientation filter, run in batch (:meth:`run`) or sample by sample
    (:meth:`step`) on the same compiled kernel; both give identical numbers.

    Parameters
    ----------
    method : "mekf" (default), "madgwick" or "mahony"
    rate_hz : float
        Sample rate (Hz).
    params : the method's Params object, a dict, or None for the defaults.
    use_mag : bool
        False for a 6D filter (heading free).
    q0 : (4,) wxyz q_enu_from_sensor, optional
        Initial orientation for Madgwick/Mahony (default: from the first
        accelerometer and magnetometer sample, as BROAD's evaluation does). The
        MEKF always initialises its tilt from the first accelerometer sample and its
        heading from the first undisturbed magnetometer sample.
    """

    def __init__(self, method: str = "mekf", *, rate_hz: float, params=None,
                 use_mag: bool = True, q0=None, **overrides):
        check_method(method)
        if method == "mekf_offline":
            raise ValueError("mekf_offline needs the whole recording: use estimate() or run()")
        self.method = method
        self.rate_hz = _check_rate(rate_hz)
        self.params = make_params(method, params, **overrides)
        self.use_mag = bool(use_mag)
        self._dt = 1.0 / self.rate_hz
        # one workspace array per filter: state | parameters | output q (see _steps);
        # self._s, self._p and self._q are views into it
        if method == "mekf":
            if q0 is not None:
                raise ValueError("q0 is not used by the MEKF (it initialises from the data)")
            self._w = np.zeros(_steps.MW_SIZE)
            self._s = self._w[:_mekf.N_STATE]
            self._p = self._w[_steps.MW_P:_steps.MW_Q]
            self._p[:] = self.params.vector(self.rate_hz, self.use_mag)
            self._q = self._w[_steps.MW_Q:]
            self._kernel = _steps.entry_point(_steps.mekf_one)
            self._nomag = np.full(3, np.nan)
        else:
            self._w = np.zeros(_steps.CW_SIZE)
            self._s = self._w[:4 if method == "madgwick" else 7]
            self._s[0] = 1.0
            self._nomag = np.zeros(3)
            if method == "madgwick":
                self._kernel = _steps.entry_point(_steps.madgwick_one)
                self._w[_steps.CW_GAIN] = float(self.params.beta)
            else:
                self._kernel = _steps.entry_point(_steps.mahony_one)
                self._w[_steps.CW_GAIN] = 2.0 * self.params.kp
                self._w[_steps.CW_KI] = 2.0 * self.params.ki
            self._w[_steps.CW_DT] = self._dt
            self._w[_steps.CW_USEMAG] = 1.0 if self.use_mag else 0.0
            self._q = self._w[_steps.CW_Q:]
            self._q0_pending = q0 is None
            if self._q0_pending:
                # per-instance overrides of the class's methods, popped from __dict__ again
                # by _step_classic_first once initialised (written there, not as attributes:
                # a method is not a settable attribute to a type checker)
                self.__dict__["step"] = self._step_classic_first
                self.__dict__["step_unchecked"] = self._step_unchecked_first
            if q0 is not None:
                q = np.asarray(q0, dtype=np.float64)
                if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) == 0:
                    raise ValueError(
                        f"q0 must be a finite nonzero (4,) wxyz quaternion; got {q0!r}")
                self._s[:4] = _enu_to_nwu(q / np.linalg.norm(q))
        self._q_out = self._q.view()
        self._q_out.flags.writeable = False
        #: the (3,) array to pass as ``mag`` to :meth:`step_unchecked` when there is no
        #: magnetometer sample (NaN for the MEKF, zeros for Madgwick/Mahony, as their
        #: reference code); do not write into it
        self.no_mag = self._nomag

    # -- state --------------------------------------------------------------------------
    @property
    def state(self) -> AhrsState:
        """A copy of the current state (restore it with :meth:`restore`)."""
        return AhrsState(self.method, self._s.copy(), self.q, self.bias)

    def restore(self, state: AhrsState) -> None:
        """Continue from a snapshot taken from a filter of the same method."""
        if not isinstance(state, AhrsState) or state.method != self.method:
            raise ValueError(f"state must be an AhrsState of method {self.method!r}")
        if state.vector.shape != self._s.shape:
            raise ValueError("state vector has the wrong size for this filter")
        self._s[:] = state.vector
        if self.method != "mekf":
            self._initialised()

    @property
    def q(self) -> np.ndarray:
        """Current orientation, wxyz q_enu_from_sensor."""
        if self.method == "mekf":
            return self._s[:4].copy()
        return np.array(_classic.q_enu(self._s))

    @property
    def bias(self) -> np.ndarray:
        """Gyro bias estimate (rad/s): MEKF's bias state; for Mahony minus its
        integral feedback (the bias it compensates); zeros for Madgwick."""
        if self.method == "mekf":
            return self._s[_mekf.S_B:_mekf.S_B + 3].copy()
        if self.method == "mahony":
            return -self._s[4:7].copy()
        return np.zeros(3)

    @property
    def rest(self) -> bool:
        return self.method == "mekf" and bool(self._s[_mekf.S_REST] > 0.5)

    @property
    def mag_disturbed(self) -> bool:
        return self.method == "mekf" and bool(self._s[_mekf.S_MAGDIST] > 0.5)

    # -- running ------------------------------------------------------------------------
    def _init_classic(self, acc, mag):
        if not self._q0_pending:
            return True
        if not np.all(np.isfinite(acc)) or not np.any(acc):
            return False
        if self.use_mag and mag is not None and np.all(np.isfinite(mag)) and np.any(mag):
            q = quat_from_acc_mag(acc, mag)
        else:
            q = _tilt_quat(acc)
        self._s[:4] = _enu_to_nwu(q)
        self._initialised()
        return True

    def _initialised(self) -> None:
        """Madgwick/Mahony have their initial orientation: back to the class's fast steps."""
        self._q0_pending = False
        self.__dict__.pop("step", None)
        self.__dict__.pop("step_unchecked", None)

    def step(self, gyr, acc, mag=None) -> np.ndarray:
        """One sample (each a (3,) array; float64 ndarrays take the fast path).
        Returns the new orientation, a new (4,) array, wxyz q_enu_from_sensor."""
        if mag is None or not self.use_mag:
            mag = self._nomag
        if type(gyr) is np.ndarray and type(acc) is np.ndarray and type(mag) is np.ndarray:
            try:
                self._kernel(self._w, gyr, acc, mag)
                return self._q.copy()
            except (TypeError, ValueError):  # dtype (unboxing), shape or strides (kernel),
                pass  # both detected before the state changed: convert or name it below
        g, a = _one("gyr", gyr), _one("acc", acc)
        m = mag if mag is self._nomag else _one("mag", mag)
        self._kernel(self._w, g, a, m)
        return self._q.copy()

    def step_unchecked(self, gyr, acc, mag) -> np.ndarray:
        """The real-time fast path of :meth:`step` (the same kernel, bit for bit): ``gyr``,
        ``acc``, ``mag`` C-contiguous float64 (3,) ndarrays, all three always (``mag``
        :attr:`no_mag` or NaN without a sample); anything else is refused tersely before the
        state changes (``TypeError``, ``ValueError``). Returns the filter's own read-only
        (4,) output buffer (wxyz q_enu_from_sensor), overwritten by the next step. See
        docs/ahrs.md, "Stepper speed".
        """
        self._kernel(self._w, gyr, acc, mag)
        return self._q_out

    def _step_classic_first(self, gyr, acc, mag=None):
        """Madgwick/Mahony before their first sample: initialise from it, then step.
        (A caller may hold this bound method past the first sample: then it only
        forwards.)"""
        if not self._q0_pending:
            return AhrsFilter.step(self, gyr, acc, mag)
        m = None if (mag is None or not self.use_mag) else _one("mag", mag)
        self._init_classic(_one("acc", acc), m)
        return AhrsFilter.step(self, gyr, acc, mag)

    def _step_unchecked_first(self, gyr, acc, mag):
        if self._q0_pending:
            self._step_classic_first(gyr, acc, mag)
        else:
            self._kernel(self._w, gyr, acc, mag)
        return self._q_out

    def run(self, gyr, acc, mag=None, *, keep_cov: bool = False) -> AhrsResult:
        """Process N samples (arrays (N, 3)); continues from the current state."""
        gyr, acc, mag, notes = check_inputs(gyr, acc, mag, rate_hz=self.rate_hz)
        return self._run(gyr, acc, mag, keep_cov, notes)

    def _run(self, gyr, acc, mag, keep_cov, notes, rec=None) -> AhrsResult:
        """Batch run from the current state. ``rec`` (MEKF only): an array of
        ``_mekf.N_REC`` columns that receives the per-update record for the smoother's
        Rauch-Tung-Striebel pass (:func:`_mekf.mekf_batch_record`); the number of rows
        written is left in ``self._n_rec``."""
        use_mag = self.use_mag and mag is not None
        n = gyr.shape[0]
        q = np.empty((n, 4))
        flags = np.zeros((n, 4))
        cov = None
        if self.method == "mekf":
            if use_mag != (self._p[_mekf.P_USEMAG] > 0.5):
                raise ValueError("this filter was made with use_mag="
                                 f"{self.use_mag}; pass mag accordingly")
            cov = np.empty((n if keep_cov else 0, 3, 3))
            m = mag if use_mag else np.empty((0, 3))
            if rec is None:
                _mekf.mekf_batch(self._s, self._p, gyr, acc, m, q, flags, cov)
            else:
                self._n_rec = _mekf.mekf_batch_record(self._s, self._p, gyr, acc, m, q, flags,
                                                      cov, rec)
            if not keep_cov:
                cov = None
        else:
            if self._q0_pending:
                for i in range(n):
                    if self._init_classic(acc[i], mag[i] if use_mag else None):
                        break
            m = mag if use_mag else np.empty((0, 3))
            if self.method == "madgwick":
                _classic.madgwick_batch(self._s, self.params.beta, self._dt, gyr, acc, m,
                                        use_mag, q)
            else:
                _classic.mahony_batch(self._s, 2.0 * self.params.kp, 2.0 * self.params.ki,
                                      self._dt, gyr, acc, m, use_mag, q)
        res = AhrsResult(
            q=q, heading_free=not use_mag, rest=flags[:, 0] > 0.5,
            mag_disturbed=flags[:, 1] > 0.5, acc_disturbed=flags[:, 2] > 0.5,
            mag_used=flags[:, 3] > 0.5, attitude_cov=cov, method=self.method, warnings=notes,
        )
        if use_mag and self.method == "mekf" and n and not res.mag_used.any():
            res.warnings.append("the magnetometer was never used (missing, saturated or "
                                "disturbed throughout): the heading is free (6D)")
            res.heading_free = True
        return res


def _tilt_quat(acc: np.ndarray) -> np.ndarray:
    s = np.zeros(_mekf.N_STATE)
    p = MekfParams().vector(100.0, False)
    _mekf.mekf_init(s, p, float(acc[0]), float(acc[1]), float(acc[2]))
    return s[:4].copy()


def _one(name: str, v) -> np.ndarray:
    try:
        a = np.ascontiguousarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric; got {v!r}") from None
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,) for one sample; got {a.shape}")
    return a


def _check_rate(rate_hz) -> float:
    try:
        r = float(rate_hz)
    except (TypeError, ValueError):
        raise ValueError(f"rate_hz must be a number; got {rate_hz!r}") from None
    if not math.isfinite(r) or r <= 0:
        raise ValueError(f"rate_hz must be a finite positive number (Hz); got {rate_hz!r}")
    lo, hi = RATE_HZ_RANGE
    if not lo <= r <= hi:  # 1e308 Hz: dt underflows; 1e-300 Hz: gyro * dt overflows
        raise ValueError(f"rate_hz must be within {lo:g}..{hi:g} Hz; got {r:g}")
    return r


def _vectors(name: str, v, n: int | None) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape (N, 3)") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3); got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} samples but gyr has {n}")
    if np.isinf(a).any():
        raise ValueError(f"{name} holds ±inf (NaN marks a dropout; inf is an error)")
    return np.ascontiguousarray(a)


def check_inputs(gyr, acc, mag=None, *, rate_hz: float):
    """Validate shapes and units; returns (gyr, acc, mag, notes) as contiguous float64.

    Errors (``ValueError``) for wrong shapes, ±inf and non-finite rates. Unit
    problems that are certain raise (an accelerometer whose median norm is far from
    g: in g instead of m/s², or in mg); a gyro that looks like deg/s (median
    |ω| > 10 rad/s while the angles it implies disagree with nothing we can check)
    is warned about (``warnings.warn`` and in ``notes``).
    """
    _check_rate(rate_hz)
    gyr = _vectors("gyr", gyr, None)
    n = gyr.shape[0]
    acc = _vectors("acc", acc, n)
    if mag is not None:
        mag = _vectors("mag", mag, n)
    # physical bounds before the maths (quaternion integration squares the rates)
    check_abs_bound("gyr", gyr, MAX_GYRO_RAD_S, "rad/s")
    check_abs_bound("acc", acc, MAX_ACC_M_S2, "m/s²")
    if mag is not None:
        check_abs_bound("mag", mag, MAX_MAG, "(any unit)")
    notes: list[str] = []
    a = np.linalg.norm(acc, axis=1)
    a = a[np.isfinite(a)]
    if a.size:
        med = float(np.median(a))
        if 0.5 < med < 2.0:
            raise ValueError(f"acc looks like it is in g (median norm {med:.3g}); pass m/s² "
                             "(multiply by 9.80665)")
        if 500.0 < med < 2000.0:
            raise ValueError(f"acc looks like it is in mg (median norm {med:.4g}); pass m/s² "
                             "(multiply by 0.00980665)")
        if not 5.0 < med < 20.0:
            raise ValueError(f"acc median norm is {med:.4g}, not about 9.81 m/s²: "
                             "is it in m/s², and is it the specific force?")
    g = np.linalg.norm(gyr, axis=1)
    g = g[np.isfinite(g)]
    if g.size:
        p95 = float(np.percentile(g, 95))
        if p95 > 35.0:  # 2000 °/s, the largest MEMS gyro range, is 34.9 rad/s
            msg = (f"gyr looks like deg/s (95th percentile |ω| = {p95:.3g}, above any MEMS "
                   "range in rad/s); pass rad/s")
            warnings.warn(msg, stacklevel=3)
            notes.append(msg)
        elif n > 2:
            suspected = _deg_per_s_suspected(gyr, acc, rate_hz)
            if suspected:
                warnings.warn(suspected, stacklevel=3)
                notes.append(suspected)
    if mag is not None and n and not mag_usable(mag):
        notes.append("the magnetometer holds no valid sample: 6D (heading free)")
    return gyr, acc, mag, notes


def mag_usable(mag: np.ndarray) -> bool:
    """``mag`` (N, 3) has a finite sample that is not all zeros."""
    finite = np.all(np.isfinite(mag), axis=1)
    return bool(finite.any() and np.any(mag[finite]))


def _deg_per_s_suspected(gyr: np.ndarray, acc: np.ndarray, rate_hz: float) -> str | None:
    """The accelerometer's direction turns by much less than the gyro says.

    Over 0.1 s blocks, the angle between successive mean specific-force directions
    (the tilt part of the motion) is at most the rotation the gyro integrates; a gyro in
    deg/s read as rad/s integrates 57 times too much. Warn when the accelerometer saw
    more than 20° of tilting in all and the gyro claims over 20 times that.
    """
    k = max(1, int(round(0.1 * rate_hz)))
    m = (len(acc) // k) * k
    if m < 3 * k:
        return None
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN blocks (dropouts)
        a = np.nanmean(acc[:m].reshape(-1, k, 3), axis=1)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        tilt = np.nansum(np.arccos(np.clip(np.sum(a[1:] * a[:-1], axis=1), -1.0, 1.0)))
        rot = np.nansum(np.linalg.norm(gyr[k // 2:m - k // 2], axis=1)) / rate_hz
    if tilt > np.deg2rad(20.0) and rot > 20.0 * tilt:
        return (f"gyr looks like deg/s: it integrates {np.rad2deg(rot):.0f}° of rotation while "
                f"the accelerometer tilted by {np.rad2deg(tilt):.0f}°; pass rad/s")
    return None
