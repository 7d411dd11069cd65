"""Frozen Kalman parameters (:class:`KalmanParams`) and what is derived from them once:
:class:`Coefficients` (ΓQΓᵀ, wrap flags, thresholds, the exact block decomposition) and,
per block layout, the kernel's coefficient record (:class:`Layout`). See docs/kalman.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from steadyaim._validate import as_float_array
from steadyaim.estimation.kalman import _kernels as kk
from steadyaim.estimation.kalman._kernels import Structure

__all__ = ["KalmanParams", "Coefficients", "Layout", "Structure"]

#: Adaptation codes of the kernels.
ADAPT_CODES = {None: 0, "Q": 1, "R": 2}


# ----------------------------------------------------------------------------------------
# checks shared by the parameter classes and the presets


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64 if a.dtype != np.bool_ else np.bool_, copy=True)
    a.setflags(write=False)
    return a


def _check_spd(name: str, M: np.ndarray, *, strict: bool) -> None:
    if not np.allclose(M, M.T, rtol=1e-10, atol=1e-14 * max(1.0, np.abs(M).max(initial=0.0))):
        raise ValueError(f"{name} must be symmetric")
    ev = np.linalg.eigvalsh(0.5 * (M + M.T)) if M.size else np.zeros(0)
    tol = 1e-12 * max(1.0, np.abs(ev).max(initial=0.0))
    if strict and np.any(ev <= 0):
        raise ValueError(f"{name} must be positive definite (smallest eigenvalue {ev.min():.3g})")
    if not strict and np.any(ev < -tol):
        raise ValueError(
            f"{name} must be positive semi-definite (smallest eigenvalue {ev.min():.3g})"
        )


def _matrix(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    a = as_float_array(name, value)
    if a.ndim == 0 and shape == (1, 1):
        a = a.reshape(1, 1)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; got {a.shape}")
    return a


def _number(name: str, v) -> float:
    """``float(v)``; ``ValueError`` naming ``name`` if it is not a number."""
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number; got {v!r}") from None


def _posint(name, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} must be a positive integer; got {v!r}")
    return int(v)


def _posfloat(name, v, *, allow_zero=False) -> float:
    f = _number(name, v)
    if not math.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise ValueError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} "
                         f"finite number; got {v!r}")
    return f


def _per_axis(name, v, k, *, allow_zero=False) -> np.ndarray:
    a = as_float_array(name, v)
    if a.ndim == 0:
        a = np.full(k, float(a))
    if a.shape != (k,):
        raise ValueError(f"{name} must be a number or have shape ({k},); got {a.shape}")
    for x in a:
        _posfloat(name, x, allow_zero=allow_zero)
    return a


def cv_blocks(dt, accel_psd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Φ(dt) and Q(dt) (n = 2k) of per-axis white-noise-acceleration models; ``dt`` a
    float, or (N,) for (N, n, n) (one model per interval).

    Per axis ``[θ, ω]``: Φ = [[1, dt], [0, 1]], Q = q [[dt³/3, dt²/2], [dt²/2, dt]].
    """
    dt = np.asarray(dt, dtype=np.float64)
    n = 2 * accel_psd.shape[0]
    Phi = np.zeros(dt.shape + (n, n))
    Q = np.zeros(dt.shape + (n, n))
    for i, q in enumerate(accel_psd):
        a, r = 2 * i, 2 * i + 1
        Phi[..., a, a] = Phi[..., r, r] = 1.0
        Phi[..., a, r] = dt
        Q[..., a, a] = q * (dt**3 / 3)
        Q[..., a, r] = Q[..., r, a] = q * (dt**2 / 2)
        Q[..., r, r] = q * dt
    return Phi, Q


# ----------------------------------------------------------------------------------------
# parameters


#: Largest innovation window of the adaptive model (its buffer is allocated up front).
MAX_ADAPT_WINDOW = 100_000


@dataclass(frozen=True, eq=False)
class KalmanParams:
    """Frozen parameters of a linear discrete Kalman filter (eqs. 24-30).

    Parameters
    ----------
    Phi : (n, n) array
        State transition matrix Φ (eq. 24).
    H : (k, n) array
        Measurement matrix (eq. 25).
    Q : (m, m) array
        Process-noise covariance of w (eq. 27), symmetric positive semi-definite.
    R : (k, k) array
        Measurement-noise covariance of v (eq. 28), symmetric positive definite.
    Gamma : (n, m) array, optional
        Noise input matrix Γ (eq. 24); default the identity (then m = n).
    angle_mask : (n,) bool array, optional
        True for angle states (a full turn is 2π): a row ``H[i] = e_j`` of one has its
        innovation wrapped into (-π, π]; a row mixing one with anything else raises
        ``ValueError``. Default: no angles (docs/kalman.md#angle-wrap).
    gate : float, optional
        Chi-square threshold on the NIS ``yᵀ S⁻¹ y`` of the full k components: a larger
        NIS rejects the measurement (same probability with m < k components present).
        ``None``: no gating (docs/kalman.md#innovation-gating).
    adapt : {None, "Q", "R"}
        Innovation-adaptive scaling of ΓQΓᵀ or R (see :func:`adaptive_params`); ``None``: off.
    adapt_window : int
        Number of recent innovations in the adaptive window (default 10).
    adapt_alpha : float
        False-alarm probability of the window chi-square test that triggers the
        adaptation (default 1e-3).
    adapt_max : float
        Upper bound of the adaptive scale factor (default 1e6).
    dt, accel_psd : float and (n/2,) array, optional
        Set together (by :func:`cv_params`; checked): the per-axis constant-velocity
        model at sample time ``dt``, s, with spectral densities ``accel_psd``. Enables
        time-stamped input (``dt=`` of ``run``/``step``); without them the model is per
        step and time-stamped input raises ``ValueError``.

    Notes
    -----
    Arrays are copied and made read-only. Derived quantities live in
    :attr:`coefficients` (computed once, on first use); ``Qd``, ``meas_wrap`` and
    ``gate_thresholds`` read them from there.
    """

    Phi: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    Gamma: np.ndarray | None = None
    angle_mask: np.ndarray | None = None
    gate: float | None = None
    adapt: str | None = None
    adapt_window: int = 10
    adapt_alpha: float = 1e-3
    adapt_max: float = 1e6
    dt: float | None = None
    accel_psd: np.ndarray | None = None

    def __post_init__(self):
        Phi = as_float_array("Phi", self.Phi)
        if Phi.ndim == 0:
            Phi = Phi.reshape(1, 1)
        if Phi.ndim != 2 or Phi.shape[0] != Phi.shape[1] or Phi.shape[0] == 0:
            raise ValueError(f"Phi must be a square (n, n) matrix; got shape {Phi.shape}")
        n = Phi.shape[0]
        H = as_float_array("H", self.H)
        if H.ndim < 2 and n == 1:
            H = H.reshape(-1, 1)
        if H.ndim != 2 or H.shape[1] != n or H.shape[0] == 0:
            raise ValueError(f"H must have shape (k, {n}); got {H.shape}")
        k = H.shape[0]
        if self.Gamma is None:
            Gamma = np.eye(n)
        else:
            Gamma = as_float_array("Gamma", self.Gamma)
            if Gamma.ndim != 2 or Gamma.shape[0] != n:
                raise ValueError(f"Gamma must have shape ({n}, m); got {Gamma.shape}")
        mq = Gamma.shape[1]
        Q = _matrix("Q", self.Q, (mq, mq))
        _check_spd("Q", Q, strict=False)
        R = _matrix("R", self.R, (k, k))
        _check_spd("R", R, strict=True)
        if self.angle_mask is None:
            mask = np.zeros(n, dtype=bool)
        else:
            mask = np.asarray(self.angle_mask)
            if mask.dtype != np.bool_ or mask.shape != (n,):
                raise ValueError(f"angle_mask must be a bool array of shape ({n},); got "
                                 f"{mask.dtype} {mask.shape}")
        for i in range(k):
            nz = np.flatnonzero(H[i])
            if np.any(mask[nz]) and (len(nz) != 1 or H[i, nz[0]] != 1.0):
                raise ValueError(
                    f"H row {i} mixes angle state(s) {list(nz[mask[nz]])} with other terms; "
                    "an angle measurement row must be a unit vector H[i] = e_j"
                )
        gate = self.gate
        if gate is not None:
            gate = _posfloat("gate", gate)  # a chi-square threshold
        if self.adapt not in ADAPT_CODES:
            raise ValueError(f"adapt must be None, 'Q' or 'R'; got {self.adapt!r}")
        win = _posint("adapt_window", self.adapt_window)
        if win > MAX_ADAPT_WINDOW:  # (issue 11) its buffer is allocated: 1e9 hung the CLI
            raise ValueError(f"adapt_window must be <= {MAX_ADAPT_WINDOW}; got {win!r}")
        alpha = _number("adapt_alpha", self.adapt_alpha)
        if not (0.0 < alpha < 1.0):
            raise ValueError(f"adapt_alpha must be in (0, 1); got {self.adapt_alpha}")
        amax = _number("adapt_max", self.adapt_max)
        if not (math.isfinite(amax) and amax >= 1.0):
            raise ValueError(f"adapt_max must be finite and >= 1; got {self.adapt_max}")
        dt, qa = self.dt, self.accel_psd
        if (dt is None) != (qa is None):
            raise ValueError("dt and accel_psd go together (the constant-velocity model)")
        if dt is not None:
            dt = _posfloat("dt", dt)
            if n % 2:
                raise ValueError(f"accel_psd: a constant-velocity model has 2 states per axis; "
                                 f"n = {n}")
            qa = _per_axis("accel_psd", qa, n // 2, allow_zero=True)
            Phi_c, Q_c = cv_blocks(dt, qa)
            if not (np.array_equal(Gamma, np.eye(n)) and np.allclose(Phi, Phi_c, rtol=1e-12,
                                                                      atol=0)
                    and np.allclose(Q, Q_c, rtol=1e-12, atol=0)):
                raise ValueError("accel_psd: Phi, Q and Gamma are not the constant-velocity "
                                 "model at dt with this accel_psd (build it with cv_params)")
            qa = _readonly(qa)
        s = object.__setattr__
        s(self, "Phi", _readonly(Phi))
        s(self, "H", _readonly(H))
        s(self, "Q", _readonly(Q))
        s(self, "R", _readonly(R))
        s(self, "Gamma", _readonly(Gamma))
        s(self, "angle_mask", _readonly(mask))
        s(self, "gate", gate)
        s(self, "adapt_window", win)
        s(self, "adapt_alpha", alpha)
        s(self, "adapt_max", amax)
        s(self, "dt", dt)
        s(self, "accel_psd", qa)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.Phi.shape[0]

    @property
    def k(self) -> int:
        """Number of measurement components."""
        return self.H.shape[0]

    @property
    def timed(self) -> bool:
        """True if the model takes time-stamped input (a constant-velocity model)."""
        return self.dt is not None

    def replace(self, **changes) -> KalmanParams:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    @cached_property
    def coefficients(self) -> Coefficients:
        """The derived :class:`Coefficients` (computed once per parameter object)."""
        return Coefficients(self)

    @property
    def Qd(self) -> np.ndarray:
        """ΓQΓᵀ (n, n)."""
        return self.coefficients.Qd

    @property
    def meas_wrap(self) -> np.ndarray:
        """(k,) bool: measurement components whose innovation is wrapped."""
        return self.coefficients.meas_wrap

    @property
    def gate_thresholds(self) -> np.ndarray:
        """(k + 1,) gate threshold by number of present components (inf: none)."""
        return self.coefficients.gate_thresholds


# ----------------------------------------------------------------------------------------
# coefficients


class Coefficients:
    """Everything derived from one :class:`KalmanParams`, computed once.

    Attributes
    ----------
    Qd : (n, n) array
        ΓQΓᵀ (symmetrised).
    meas_wrap : (k,) bool array
        Components measuring an angle state (innovation wrapped).
    gate_thresholds, adapt_thresholds : (k + 1,), (window·k + 1,) arrays
        NIS threshold by number of present components, and ``χ²₁₋α(D)/D`` for D
        components in the adaptive window (inf without a gate / adaptation).
    adapt_code : int
        0 none, 1 scale Q, 2 scale R.
    blocks : list of (states, measurements)
        The exact decomposition into independent equal-sized blocks, or None.

    :meth:`layout` gives the (cached) :class:`Layout` for a state covariance.
    """

    def __init__(self, params: KalmanParams):
        self.params = params
        n, k = params.n, params.k
        H, mask = params.H, np.asarray(params.angle_mask)
        wrap = np.any((H != 0) & mask, axis=1)
        if params.gate is not None or params.adapt is not None:
            from scipy.stats import chi2  # only needed for thresholds (import is slow)
        if params.gate is not None:
            p = chi2.cdf(params.gate, k)
            gthr = np.array([np.inf] + [float(chi2.ppf(p, m)) for m in range(1, k + 1)])
            gthr[k] = params.gate
        else:
            gthr = np.full(k + 1, np.inf)
        if params.adapt is not None:
            D = np.arange(1, params.adapt_window * k + 1)
            athr = np.concatenate([[np.inf], chi2.ppf(1.0 - params.adapt_alpha, D) / D])
        else:
            athr = np.full(1, np.inf)
        G = np.asarray(params.Gamma)
        Qd = G @ params.Q @ G.T
        self.Qd = _readonly(0.5 * (Qd + Qd.T))
        self.meas_wrap = _readonly(wrap)
        self.gate_thresholds = _readonly(gthr)
        self.adapt_thresholds = _readonly(athr)
        self.adapt_code = ADAPT_CODES[params.adapt]
        self.blocks = _components(params, self.Qd, None)
        self._block_of = np.zeros(n, dtype=np.int64)
        if self.blocks is not None:
            self._block_of = np.empty(n, dtype=np.int64)
            for q, (st, _) in enumerate(self.blocks):
                self._block_of[st] = q
        self._layouts: dict = {}

    def layout(self, P: np.ndarray | None) -> Layout:
        """The block layout for a state covariance ``P`` (None: one general block).

        The model's own decomposition, unless ``P`` couples its blocks (then the
        decomposition of the model together with ``P``). Cached per partition.
        """
        p = self.params
        if P is None or self.blocks is None:
            blocks = None
        else:
            bo = self._block_of
            off = bo[:, None] != bo[None, :]
            blocks = self.blocks if not np.any(P[off]) else _components(p, self.Qd, P)
        key = None if blocks is None else tuple(tuple(s) for s, _ in blocks)
        lay = self._layouts.get(key)
        if lay is None:
            lay = self._layouts[key] = Layout(self, blocks)
        return lay


def _components(params: KalmanParams, Qd: np.ndarray, P0: np.ndarray | None):
    """Independent (states, measurements) blocks of the model (and P0), or None."""
    H, R = params.H, params.R
    if not np.all(np.any(H != 0, axis=1)):
        return None
    row_state = np.argmax(H != 0, axis=1)  # first state of each measurement row
    C = (params.Phi != 0) | (Qd != 0) | ((H.T != 0) @ (H != 0)) | np.eye(params.n, dtype=bool)
    if P0 is not None:
        C |= P0 != 0
    ii, jj = np.nonzero(R)
    C[row_state[ii], row_state[jj]] = True
    C |= C.T
    while True:  # transitive closure: C[i, j] when states i and j are connected
        C2 = C @ C
        if np.array_equal(C2, C):
            break
        C = C2
    root = np.argmax(C, axis=1)  # the smallest state of each state's block
    blocks = [(np.flatnonzero(root == r).tolist(), np.flatnonzero(root[row_state] == r).tolist())
              for r in np.unique(root)]
    sizes = {(len(s), len(m)) for s, m in blocks}
    if len(sizes) != 1 or next(iter(sizes))[1] == 0:
        return None
    return blocks


class Layout:
    """One block layout of a model: ``blocks``; ``nb``, ``b``, ``c`` (blocks, states and
    components per block); index maps ``sidx`` (nb, b), ``midx`` (nb, c); its
    ``structure``; the kernel's coefficient record ``cf``, ``ci`` (see
    docs/kalman.md#the-kernels) and the structure's compiled entry points
    ``run_kernel``, ``angles_kernel``, ``step_kernel``."""

    def __init__(self, coefficients: Coefficients, blocks):
        p = coefficients.params
        if blocks is None:
            blocks = [(list(range(p.n)), list(range(p.k)))]
        self.blocks = blocks
        self.sidx = np.array([s for s, _ in blocks], dtype=np.int64)
        self.midx = np.array([m for _, m in blocks], dtype=np.int64)
        S, M = self.sidx, self.midx
        Phi = np.ascontiguousarray(p.Phi[S[:, :, None], S[:, None, :]])
        Qd = np.ascontiguousarray(coefficients.Qd[S[:, :, None], S[:, None, :]])
        H = np.ascontiguousarray(p.H[M[:, :, None], S[:, None, :]])
        R = np.ascontiguousarray(p.R[M[:, :, None], M[:, None, :]])
        wrap = coefficients.meas_wrap[M]
        self.nb, self.b = S.shape
        self.c = M.shape[1]
        self.n, self.k = p.n, p.k
        self.identity = bool(np.array_equal(S.reshape(-1), np.arange(p.n)))
        #: block and position in the block of each full-state index
        self.block_of = np.empty(p.n, dtype=np.int64)
        self.local_of = np.empty(p.n, dtype=np.int64)
        for q in range(self.nb):
            self.block_of[S[q]] = q
            self.local_of[S[q]] = np.arange(self.b)
        plain = p.gate is None and p.adapt is None
        if p.adapt is None and self.b == 1 and self.c == 1:
            st = Structure.SCALAR if p.gate is None else Structure.SCALAR_GATED
        elif plain and self.b == 2 and (self.c == 1 or (self.c == 2 and not np.any(R[:, 0, 1]))):
            st = Structure.TWO if self.c == 1 else Structure.TWO2
        else:
            st = Structure.GENERAL
        self.structure = st
        #: the compiled entry points of this structure
        self.run_kernel = kk.RUN[st]
        self.step_kernel = kk.STEP[st]
        self.angles_kernel = kk.RUN_ANGLES[st]
        # constant-velocity pairs (block, local angle, local rate) for time-stamped input
        cvi = np.zeros((0, 3), dtype=np.int64)
        cvq = np.zeros(0)
        if p.accel_psd is not None:
            a = np.arange(0, p.n, 2)  # the angle states; a + 1 their rates
            assert np.array_equal(self.block_of[a], self.block_of[a + 1])  # Φ couples them
            cvi = np.stack([self.block_of[a], self.local_of[a], self.local_of[a + 1]], axis=1)
            cvq = np.array(p.accel_psd, dtype=np.float64)
        self.M = p.adapt_window
        self.cf, self.ci = kk.pack_coef(st, Phi, Qd, H, R, wrap.astype(np.int64), S, M,
                                        np.array(coefficients.gate_thresholds),
                                        coefficients.adapt_code,
                                        np.array(coefficients.adapt_thresholds), p.adapt_max,
                                        cvi, cvq, self.M)
        self._Phi, self._Qd = Phi, Qd

    def new_buffers(self):
        """One filter's state and scratch ``(sf, si)`` (see ``_kernels.buffer_sizes``) and
        its views ``(x (nb, b), P (nb, b, b), window (M, 2), rejected (k,))``."""
        dims = (self.nb, self.b, self.c, self.k, self.M)
        nf, ni = kk.buffer_sizes(*dims)
        sf, si = np.zeros(nf), np.zeros(ni, dtype=np.int64)
        x, P, window, Phi, Qd, rej = kk.state_views(sf, si, *dims)
        Phi[...] = self._Phi  # overwritten per time-stamped step
        Qd[...] = self._Qd
        return sf, si, (x, P, window, rej)

    def pack(self, x: np.ndarray, P: np.ndarray, xb: np.ndarray, Pb: np.ndarray) -> None:
        """Full ``x`` (n,), ``P`` (n, n) → block-packed ``xb`` (nb, b), ``Pb`` (nb, b, b)."""
        S = self.sidx
        xb[...] = x[S]
        Pb[...] = P[S[:, :, None], S[:, None, :]]

    def unpack_x(self, xb: np.ndarray) -> np.ndarray:
        """Block-packed (nb, b) → full (n,) copy."""
        if self.identity:
            return xb.reshape(self.n).copy()
        x = np.empty(self.n)
        x[self.sidx] = xb
        return x

    def unpack_P(self, Pb: np.ndarray) -> np.ndarray:
        """(..., nb, b, b) -> (..., n, n)."""
        lead = Pb.shape[:-3]
        P = np.zeros(lead + (self.n, self.n))
        S = self.sidx
        P[..., S[:, :, None], S[:, None, :]] = Pb
        return P
