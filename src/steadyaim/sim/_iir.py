"""First-order IIR filtering and the controller canonical form of a strictly proper
filter: the two things the simulation took from :mod:`scipy.signal`, whose import alone
(about 0.5 s here) was a third of a worker's start. Both are checked equal to scipy's
``lfilter`` (bit for bit) and ``tf2ss`` in ``tests/test_sim_iir.py``."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["lfilter1", "tf2ss_strictly_proper"]


@njit(cache=True, error_model="numpy")
def _lfilter1(b0, b1, a1, x, out):  # pragma: no cover - compiled
    # scipy's direct form II transposed, in its order of operations: y = z + b0 x,
    # z = x b1 - y a1 (zero initial state)
    for j in range(x.shape[1]):
        z = 0.0
        for n in range(x.shape[0]):
            xn = x[n, j]
            yn = z + b0 * xn
            z = xn * b1 - yn * a1
            out[n, j] = yn


def lfilter1(b, a, x) -> np.ndarray:
    """``scipy.signal.lfilter(b, a, x, axis=0)`` for a first-order filter, zero initial state.

    Parameters
    ----------
    b : sequence of 1 or 2 floats
        Numerator ``b0 + b1 z⁻¹``.
    a : sequence of 2 floats
        Denominator ``a0 + a1 z⁻¹`` (``a0 != 0``).
    x : array_like, shape (N,) or (N, K)
        Filtered along axis 0.

    Returns
    -------
    ndarray, the shape of ``x``

    Examples
    --------
    >>> from steadyaim.sim._iir import lfilter1
    >>> lfilter1([1.0], [1.0, -0.5], [1.0, 0.0, 0.0])
    array([1.  , 0.5 , 0.25])

    References
    ----------
    .. [1] A. V. Oppenheim, R. W. Schafer, "Discrete-Time Signal Processing", 3rd ed.,
       Sec. 6.3 (direct form II transposed), as scipy.signal.lfilter implements it.
    """
    bb = [float(v) for v in b]
    aa = [float(v) for v in a]
    if len(aa) != 2 or not 1 <= len(bb) <= 2 or aa[0] == 0.0:
        raise ValueError(f"a first-order filter needs b of 1-2 and a of 2 coefficients, a[0] != 0;"
                         f" got b={b!r}, a={a!r}")
    if len(bb) == 1:
        bb.append(0.0)
    a0 = aa[0]
    b0, b1, a1 = bb[0] / a0, bb[1] / a0, aa[1] / a0
    xa = np.asarray(x, dtype=float)
    x2 = np.ascontiguousarray(xa.reshape(xa.shape[0], -1))
    out = np.empty_like(x2)
    _lfilter1(b0, b1, a1, x2, out)
    return out.reshape(xa.shape)


def tf2ss_strictly_proper(num, den):
    """``scipy.signal.tf2ss(num, den)`` for a strictly proper SISO filter (D = 0).

    Controller canonical form of ``num(s)/den(s)`` (descending powers):
    ``A = [[-a1, ..., -an], [1, 0, ...], ...]``, ``B = e1``, ``C`` the numerator
    padded to ``n``, all divided by ``den[0]``.

    Returns
    -------
    A (n, n), B (n, 1), C (1, n), D (1, 1) zeros

    Examples
    --------
    >>> from steadyaim.sim._iir import tf2ss_strictly_proper
    >>> A, B, C, D = tf2ss_strictly_proper([2.0], [1.0, 3.0])
    >>> A, B, C, D
    (array([[-3.]]), array([[1.]]), array([[2.]]), array([[0.]]))

    References
    ----------
    .. [1] T. Kailath, "Linear Systems", Prentice-Hall, 1980, Sec. 2.1 (controller form).
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if den.ndim != 1 or num.ndim != 1 or den.shape[0] < 2 or den[0] == 0.0:
        raise ValueError("den must be 1-D with at least 2 coefficients and den[0] != 0")
    num, den = num / den[0], den / den[0]
    nz = int(np.argmax(num != 0.0)) if np.any(num != 0.0) else num.shape[0]
    num = num[nz:]  # leading zeros stripped, as scipy's normalize does
    n = den.shape[0] - 1
    if num.shape[0] > n:
        raise ValueError("the filter must be strictly proper (num shorter than den)")
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] += np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, n))
    C[0, n - num.shape[0]:] = num
    return A, B, C, np.zeros((1, 1))
