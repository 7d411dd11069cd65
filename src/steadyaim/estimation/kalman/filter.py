"""The filter object: :class:`KalmanFilter` (eqs. 26-30) and its batch :class:`KalmanResult`."""

from __future__ import annotations

import math

import numpy as np

from steadyaim._validate import as_float_array
from steadyaim.estimation.kalman import _kernels as kk
from steadyaim.estimation.kalman._kernels import Structure
from steadyaim.estimation.kalman.params import KalmanParams, Layout
from steadyaim.estimation.kalman.state import KalmanState

__all__ = ["KalmanFilter", "KalmanResult", "Structure"]

_EMPTY = np.zeros(0)

#: Largest |measurement| accepted: the update squares innovations, and 1e308**2 is inf.
Z_MAX = kk.Z_MAX


def check_values(a: np.ndarray, what: str = "Z") -> None:
    """The :func:`check_status` error if ``a`` holds an inf or a value beyond ±:data:`Z_MAX`
    (NaN is a dropout)."""
    big = np.abs(a) > Z_MAX
    if np.any(big):
        check_status(kk.INFINITE if np.any(np.isinf(a[big])) else kk.TOO_LARGE, what=what)


def check_status(status: int, row: int | None = None, what: str = "Z") -> None:
    """Raise the ``ValueError`` of a kernel status code (0 is fine)."""
    if status == kk.OK:
        return
    where = "" if row is None else f" at row {row}"
    if status == kk.INFINITE:
        raise ValueError(f"{what} must not contain inf (use NaN for dropouts){where}")
    if status == kk.TOO_LARGE:
        raise ValueError(f"{what} must be within ±{Z_MAX:g} (its square must fit a float)"
                         f"{where}")
    raise ValueError(f"innovation covariance H P Hᵀ + R is not positive definite{where}")


def check_dt(params: KalmanParams, dt, N: int | None) -> np.ndarray:
    """Per-row intervals for time-stamped input: (0,) for none, else (N,) (or (1,))."""
    if dt is None:
        return _EMPTY
    if not params.timed:
        raise ValueError("dt: this model is per step (e.g. the paper's preset: Q is a variance "
                         "per sample); time-stamped input needs a constant-velocity model "
                         "(cv_params)")
    a = as_float_array("dt", dt)
    if a.ndim == 0:
        a = np.full(1 if N is None else N, float(a))
    if a.ndim != 1 or (N is not None and a.shape[0] != N):
        raise ValueError(f"dt must be a number or have shape ({N},); got {a.shape}")
    if np.any(a < 0):
        raise ValueError("dt must be >= 0 (time stamps must not go backwards)")
    return np.ascontiguousarray(a, dtype=np.float64)


def branch_reference(m: int, unwrap: bool, wrap: bool) -> tuple[float, np.ndarray]:
    """``(keep, last)`` of the angle kernels for ``m`` output columns (see ``_kernels._emit``):
    the measurement's branch (default), the continuous state (``unwrap``), or wrapped
    into (-π, π] (``wrap``)."""
    if wrap:
        return 0.0, np.zeros(m)
    return (math.nan if unwrap else 1.0), np.full(m, np.nan)


class KalmanResult:
    """Histories of a batch run (:meth:`KalmanFilter.run`).

    Attributes
    ----------
    x : (N, n) array
        Filtered (posterior) state after each measurement row.
    P : (N, n, n) array
        Posterior covariance after each row (built on first access).
    rejected : (N, k) bool array
        Components that were present but rejected by the NIS gate.
    nis : (N,) array
        NIS over the present components (NaN when none was present).
    scale : (N,) array
        Adaptive scale factor applied at each row (1 without adaptation).
    dt : (N,) array or None
        Time-stamped runs: the interval before each row, s.
    """

    def __init__(self, x, P_blocks, layout: Layout, rejected, nis, scale, dt=None):
        self.x = x
        self._P_blocks = P_blocks  # (N, nb, b, b)
        self._layout = layout
        self._P: np.ndarray | None = None
        self.rejected = rejected
        self.nis = nis
        self._scale = scale  # None: no adaptation (all ones, built on access)
        self.dt = dt

    @property
    def scale(self) -> np.ndarray:
        if self._scale is None:
            self._scale = np.ones(self.x.shape[0])
        return self._scale

    @property
    def P(self) -> np.ndarray:
        P = self._P
        if P is None:
            P = self._P = self._layout.unpack_P(self._P_blocks)
        return P

    @property
    def std(self) -> np.ndarray:
        """(N, n) 1σ of each state, ``sqrt(diag P)``."""
        out = np.empty_like(self.x)
        d = np.diagonal(self._P_blocks, axis1=-2, axis2=-1)  # (N, nb, b)
        out[:, self._layout.sidx] = np.sqrt(np.clip(d, 0.0, None))
        return out

    def __len__(self) -> int:
        return self.x.shape[0]


class KalmanFilter:
    """A linear discrete Kalman filter (eqs. 26-30), I/O-free, restorable.

    Parameters
    ----------
    params : KalmanParams
        The model.
    state : KalmanState
        Initial estimate x0 (n,) and covariance P0 (n, n); copied.
    decompose : bool
        Split the model into independent blocks when it is exactly separable (default);
        False: one block of the full matrices (same results to rounding, slower; tests).

    Notes
    -----
    ``predict``, ``update``, ``step`` and ``run`` share one compiled step, run per
    independent block when the model splits exactly (the layout's :attr:`structure`
    selects the step); ``step`` allocates nothing beyond the returned copy. Time-stamped
    input (``dt=``) needs ``params.timed`` (:func:`cv_params`). See docs/kalman.md.

    Examples
    --------
    ``step`` is predict + update; batch ``run`` gives the same numbers:

    >>> import numpy as np
    >>> import steadyaim as sa
    >>> kf = sa.KalmanFilter(sa.paper_params(k=1), sa.paper_state([0.0]))
    >>> x1 = kf.step([np.radians(1.0)])
    >>> bool(np.isclose(x1[0], np.radians(1.0) * (1 + 1e-4) / (1 + 1e-4 + 0.09)))
    True

    References
    ----------
    .. [1] "Development of Steady Aiming System Based on Kalman Filter and
       Coordinate Transformation", IEEE Access, eqs. 26-30.
    .. [2] R. S. Bucy and P. D. Joseph, "Filtering for Stochastic Processes with
       Applications to Guidance", Interscience, 1968 (the Joseph-form covariance update).
    """

    _layout: Layout

    def __init__(self, params: KalmanParams, state: KalmanState, *, decompose: bool = True):
        self._decompose = bool(decompose)
        if not isinstance(params, KalmanParams):
            raise ValueError(f"params must be a KalmanParams; got {type(params).__name__}")
        self._params = params
        self._coef = params.coefficients
        self._zbuf = np.empty(params.k)
        self.last_nis = math.nan
        self.last_scale = 1.0
        self.restore(state)

    # -- state -----------------------------------------------------------------------

    @property
    def params(self) -> KalmanParams:
        return self._params

    @property
    def layout(self) -> Layout:
        """The block layout in use (blocks, index maps, the kernel's coefficient record)."""
        return self._layout

    @property
    def structure(self) -> Structure:
        """Which compiled step runs (:class:`Structure`)."""
        return self.layout.structure

    @property
    def state(self) -> KalmanState:
        """A snapshot copy of the current state."""
        lay = self.layout
        win = None if self._params.adapt is None else self._window.copy()
        return KalmanState(lay.unpack_x(self._xb), lay.unpack_P(self._Pb), win)

    def restore(self, state: KalmanState) -> None:
        """Continue from ``state`` (copied)."""
        if not isinstance(state, KalmanState):
            raise ValueError(f"state must be a KalmanState; got {type(state).__name__}")
        p = self._params
        if state.x.shape != (p.n,):
            raise ValueError(f"state.x must have shape ({p.n},); got {state.x.shape}")
        if not (np.all(np.isfinite(state.x)) and np.all(np.isfinite(state.P))):
            raise ValueError("state must be finite (no NaN or inf in x or P)")
        lay = self._coef.layout(state.P if self._decompose else None)
        M = p.adapt_window
        if state.window is not None and p.adapt is not None and state.window.shape != (M, 2):
            raise ValueError(f"state.window must have shape ({M}, 2); got {state.window.shape}")
        if lay is not getattr(self, "_layout", None):
            self._layout = lay
            self._sf, self._si, (self._xb, self._Pb, self._window, self._rej) = lay.new_buffers()
            self._xflat = self._xb.reshape(-1)  # the full state when the layout is the identity
        lay.pack(state.x, state.P, self._xb, self._Pb)
        self._window[...] = 0.0 if state.window is None or p.adapt is None else state.window

    @property
    def x(self) -> np.ndarray:
        """(n,) current estimate (a copy)."""
        return self.layout.unpack_x(self._xb)

    # -- doors -----------------------------------------------------------------------

    def _z(self, z) -> np.ndarray:
        if type(z) is np.ndarray and z.dtype == np.float64 and z.shape == self._zbuf.shape:
            if z.flags.c_contiguous and not kk.has_inf(z):  # has_inf: also |z| > Z_MAX
                return z
        try:
            a = np.asarray(z, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"z must be numeric; got {z!r}") from None
        if a.ndim == 0 and self._params.k == 1:
            a = a.reshape(1)
        if a.shape != self._zbuf.shape:
            raise ValueError(f"z must have shape ({self._params.k},); got {a.shape}")
        check_values(a, "z")
        return np.ascontiguousarray(a)

    def _dt(self, dt) -> float:
        if dt is None:
            return math.nan
        return float(check_dt(self._params, dt, 1)[0])

    def predict(self, dt=None) -> None:
        """One-step prediction, eqs. 26-27 (nominal Q); ``dt`` s for a timed model."""
        lay = self.layout
        kk.predict(lay.cf, lay.ci, self._sf, self._si, self._dt(dt))

    def update(self, z) -> None:
        """Measurement update, eqs. 28-30 (Joseph form); NaN components are skipped.

        Parameters
        ----------
        z : (k,) array
            Measurement; NaN marks a missing component. Rejection by the gate is
            reported in :attr:`last_rejected`, the NIS in :attr:`last_nis`.
        """
        z = self._z(z)
        lay = self.layout
        st, nis, sc = kk.update(lay.cf, lay.ci, self._sf, self._si, z)
        check_status(st)
        self.last_nis, self.last_scale = nis, sc

    def step(self, z, dt=None) -> np.ndarray:
        """Predict + update with one measurement ``z`` (k,); returns a copy of x (n,).

        ``dt``: seconds since the previous step, for a timed model (:func:`cv_params`);
        None uses the model's own Φ, Q.
        """
        z = self._z(z)
        lay = self._layout
        st, nis, sc = lay.step_kernel(lay.cf, lay.ci, self._sf, self._si, z,
                                      math.nan if dt is None else self._dt(dt))
        if st:
            check_status(st)
        self.last_nis, self.last_scale = nis, sc
        if lay.identity:
            return self._xflat.copy()
        return lay.unpack_x(self._xb)

    @property
    def last_rejected(self) -> np.ndarray:
        """(k,) bool: components rejected by the gate at the last update (copy)."""
        return self._rej != 0

    def run(self, Z, dt=None) -> KalmanResult:
        """Filter every row of ``Z`` (N, k) (predict + update each); the state advances.

        Parameters
        ----------
        Z : (N, k) array
            Measurements; NaN marks missing components.
        dt : float or (N,) array, optional
            Timed models only (:func:`cv_params`): the interval, s, from the
            previous state to each row (Φ(dt), Q(dt) per row; 0 = no prediction).
            None: the model's own Φ, Q every row.

        Returns
        -------
        KalmanResult
            ``.x`` (N, n), ``.P`` (N, n, n), ``.rejected`` (N, k), ``.nis`` (N,),
            ``.scale`` (N,). Identical to N calls of :meth:`step` (with the same dt).
        """
        p, lay = self._params, self.layout
        Z = as_float_array("Z", Z, finite=False)
        if Z.ndim == 1 and p.k == 1:
            Z = Z[:, None]
        if Z.ndim != 2 or Z.shape[1] != p.k:
            raise ValueError(f"Z must have shape (N, {p.k}); got {Z.shape}")
        check_values(Z)
        Z = np.ascontiguousarray(Z)
        N = Z.shape[0]
        dts = check_dt(p, dt, N)
        X = np.empty((N, p.n))
        nis = np.empty(N)
        Pb = np.empty((N, lay.nb, lay.b, lay.b))
        gated = lay.structure in (Structure.SCALAR_GATED, Structure.GENERAL)
        rej = np.empty((N, p.k), dtype=bool) if gated else np.zeros((N, p.k), dtype=bool)
        scale = np.empty(N) if p.adapt is not None else None
        out = (X, Pb.reshape(N, lay.nb * lay.b * lay.b), nis, rej if gated else rej[:0],
               _EMPTY if scale is None else scale)
        st, done = lay.run_kernel(lay.cf, lay.ci, self._sf, self._si, Z, dts, out)
        check_status(st, done)
        if N:
            self.last_nis = float(nis[-1])
            self.last_scale = 1.0 if scale is None else float(scale[-1])
            self._rej[:] = rej[-1]
        return KalmanResult(X, Pb, lay, rej, nis, scale, None if dt is None else dts)

    def _run_angles(self, Z, *, unit: float, cols, unwrap: bool, dt=None,
                    diagnostics: bool = False, wrap: bool = False, want_std: bool = True,
                    out=None):
        """The batch of ``filter_angles`` (its options): ``(est, std, nis, rejected, scale)``
        of states ``cols`` in the caller's unit (``unit`` per radian) from ``Z`` (N, k) in
        that unit; the last three None unless ``diagnostics``. The state advances."""
        p, lay = self._params, self.layout
        N = Z.shape[0]
        dts = check_dt(p, dt, N)
        cols = np.asarray(cols, dtype=np.int64)
        est = np.empty((N, len(cols))) if out is None else out
        std = np.empty((N if want_std else 1, len(cols)))
        nis = np.empty(N) if diagnostics else _EMPTY
        rej = np.zeros((N, p.k), dtype=bool) if diagnostics else np.zeros((0, p.k), dtype=bool)
        scale = np.empty(N) if diagnostics else _EMPTY
        keep, last = branch_reference(len(cols), unwrap, wrap)
        spec = (float(unit), keep, lay.block_of[cols], lay.local_of[cols], last)
        st, done = lay.angles_kernel(lay.cf, lay.ci, self._sf, self._si, Z, dts, spec,
                                     (est, std, nis, rej, scale))
        check_status(st, done, "z")
        extra = (nis, rej, scale) if diagnostics else (None, None, None)
        return (est, std if want_std else None, *extra)
