"""Compiled kernels (numba) for the linear Kalman filter, eqs. 24-30.

The state is held *block-packed* (``nb`` independent blocks of ``b`` states and ``c``
components; one block with ``b = n``, ``c = k`` when the model does not split). A
kernel takes four flat buffers: the layout's coefficients ``cf``/``ci``
(:func:`pack_coef`) and one filter's state and scratch ``sf``/``si``
(:func:`buffer_sizes`), of which :func:`coef` and :func:`work` make borrowed typed
views. Each :class:`Structure` has three entry points made by :func:`_entries`
(``RUN[s]``, ``RUN_ANGLES[s]``, ``STEP[s]``), all on the one inline :func:`_step`, so
batch and step-by-step results are identical bit for bit. See
docs/kalman.md#the-kernels for the record's fields and why it is built this way.

Status codes: 0 ok, -1 an innovation covariance is not positive definite, -2 a
measurement is infinite, -3 beyond ±Z_MAX (the callers raise).
"""

from __future__ import annotations

import math
from collections import namedtuple
from enum import IntEnum

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

from steadyaim.geometry._kernels import wrap_pi

OK = 0
NOT_SPD = -1
INFINITE = -2
TOO_LARGE = -3

#: Largest |measurement| accepted: the update squares innovations, and 1e308**2 is inf.
Z_MAX = 1.0e150


class Structure(IntEnum):
    """Which step a block layout runs (chosen once per layout, see ``params.Layout``)."""

    #: b = c = 1, no gate, no adaptation: independent scalar filters
    SCALAR = 0
    #: b = c = 1 with an NIS gate over all present components
    SCALAR_GATED = 1
    #: b = 2, c = 1, no gate or adaptation (angle + rate seen by the angle)
    TWO = 2
    #: b = 2, c = 2, no gate or adaptation, R diagonal per block (angle + rate seen by
    #: angle and gyro)
    TWO2 = 3
    #: anything else: full block algebra with dropouts, gating and adaptation
    GENERAL = 4


# plain ints for the compiled code
_SCALAR, _SCALAR_GATED, _TWO, _TWO2 = (int(Structure.SCALAR), int(Structure.SCALAR_GATED),
                                       int(Structure.TWO), int(Structure.TWO2))

#: Block sizes (b, c) each structure fixes at compile time (-1: read from the record).
SIZES = {Structure.SCALAR: (1, 1), Structure.SCALAR_GATED: (1, 1), Structure.TWO: (2, 1),
         Structure.TWO2: (2, 2), Structure.GENERAL: (-1, -1)}

# --------------------------------------------------------------------------------------
# the records: coefficients (per layout) and state + scratch (per filter)

Coef = namedtuple("Coef", ["nb", "b", "c", "k", "M", "adapt", "Phi", "Qd", "H", "R", "wrap", "sidx",
                           "midx", "gate_thr", "adapt_thr", "adapt_max", "cvi", "cvq"])
Work = namedtuple("Work", ["x", "P", "window", "Phi", "Qd", "y", "w", "HP", "S", "L", "K", "tb",
                           "tbb", "tbb2", "dd", "z", "av", "rej"])

#: Length of the int header of ``ci``: kind, nb, b, c, k, adapt, number of cv pairs,
#: length of the adaptive-threshold table, rows M of the adaptive window.
HEADER = 9


def pack_coef(kind, Phi, Qd, H, R, wrap, sidx, midx, gate_thr, adapt, adapt_thr, adapt_max,
              cvi, cvq, M):
    """The flat ``(cf, ci)`` buffers of a layout (arrays in the module table's shapes)."""
    nb, c, b = H.shape
    k = gate_thr.shape[0] - 1
    head = [int(kind), nb, b, c, k, int(adapt), cvi.shape[0], adapt_thr.shape[0], M]
    ci = np.concatenate([head, sidx.ravel(), midx.ravel(), wrap.ravel(), cvi.ravel()])
    cf = np.concatenate([Phi.ravel(), Qd.ravel(), H.ravel(), R.ravel(), gate_thr.ravel(),
                         adapt_thr.ravel(), [float(adapt_max)], cvq.ravel()])
    return np.ascontiguousarray(cf, dtype=np.float64), np.ascontiguousarray(ci, dtype=np.int64)


def _float_fields(nb, b, c, k, M):
    """Shapes of the fields of ``sf``, in order (as :func:`work` reads them)."""
    return [(nb, b), (nb, b, b), (M, 2), (nb, b, b), (nb, b, b), (nb, c), (nb, c), (nb, c, b),
            (nb, c, c), (nb, c, c), (nb, b, c), (1, max(b, c)), (b, b), (b, b), (nb, 3), (k,)]


def buffer_sizes(nb, b, c, k, M):
    """Lengths of one filter's float and int buffers ``sf``, ``si``."""
    return sum(math.prod(s) for s in _float_fields(nb, b, c, k, M)), nb * (c + 1) + k


def state_views(sf, si, nb, b, c, k, M):
    """numpy views ``(x, P, window, Phi, Qd, rej)`` of a filter's buffers (the first
    fields of ``sf``: Φ and ΓQΓᵀ are the copies time-stamped steps overwrite)."""
    out, o = [], 0
    for s in _float_fields(nb, b, c, k, M)[:5]:
        out.append(sf[o:o + math.prod(s)].reshape(s))
        o += math.prod(s)
    return (*out, si[nb * (c + 1):])


@intrinsic
def _at(typingctx, arr, off):
    """Pointer to element ``off`` of the 1-D ``arr`` (borrowed: no reference is taken)."""
    sig = types.CPointer(arr.dtype)(arr, off)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, value=args[0])
        return builder.gep(ary.data, [args[1]])

    return sig, codegen


@njit(cache=True, inline="always")
def _take(buf, o, shape):
    """``(view of buf[o:] with shape, offset after it)``."""
    v = carray(_at(buf, o), shape)
    return v, o + v.size


@njit(cache=True, inline="always")
def coef(cf, ci, B, C):
    """The :class:`Coef` views of a layout's buffers; ``B``, ``C`` the block sizes when
    the structure fixes them (constants: the index arithmetic folds), else -1."""
    nb, k, adapt, ncv, nat, M = ci[1], ci[4], ci[5], ci[6], ci[7], ci[8]
    b = ci[2] if B < 0 else B
    c = ci[3] if C < 0 else C
    sidx, o = _take(ci, HEADER, (nb, b))
    midx, o = _take(ci, o, (nb, c))
    wrap, o = _take(ci, o, (nb, c))
    cvi, o = _take(ci, o, (ncv, 3))
    Phi, o = _take(cf, 0, (nb, b, b))
    Qd, o = _take(cf, o, (nb, b, b))
    H, o = _take(cf, o, (nb, c, b))
    R, o = _take(cf, o, (nb, c, c))
    gate_thr, o = _take(cf, o, (k + 1,))
    adapt_thr, o = _take(cf, o, (nat,))
    cvq, _ = _take(cf, o + 1, (ncv,))
    return Coef(nb, b, c, k, M, adapt, Phi, Qd, H, R, wrap, sidx, midx, gate_thr, adapt_thr,
                cf[o], cvi, cvq)


@njit(cache=True, inline="always")
def work(c, sf, si):
    """The :class:`Work` views of a filter's buffers (fields as :func:`_float_fields`)."""
    nb, b, cc = c.nb, c.b, c.c
    x, o = _take(sf, 0, (nb, b))
    P, o = _take(sf, o, (nb, b, b))
    window, o = _take(sf, o, (c.M, 2))
    Phi, o = _take(sf, o, (nb, b, b))
    Qd, o = _take(sf, o, (nb, b, b))
    y, o = _take(sf, o, (nb, cc))
    w, o = _take(sf, o, (nb, cc))
    HP, o = _take(sf, o, (nb, cc, b))
    S, o = _take(sf, o, (nb, cc, cc))
    L, o = _take(sf, o, (nb, cc, cc))
    K, o = _take(sf, o, (nb, b, cc))
    tb, o = _take(sf, o, (1, max(b, cc)))
    tbb, o = _take(sf, o, (b, b))
    tbb2, o = _take(sf, o, (b, b))
    dd, o = _take(sf, o, (nb, 3))
    z, _ = _take(sf, o, (c.k,))
    av, o = _take(si, 0, (nb, cc + 1))
    rej, _ = _take(si, o, (c.k,))
    return Work(x, P, window, Phi, Qd, y, w, HP, S, L, K, tb, tbb, tbb2, dd, z, av, rej)


# --------------------------------------------------------------------------------------
# small shared pieces


@njit(cache=True, inline="always")
def _innov(zq, hx, wrap_it):
    """Innovation ``z − Hx`` (eq. 29), wrapped into (-π, π] for angle components."""
    d = zq - hx
    if wrap_it != 0 and (d > math.pi or d <= -math.pi):
        d = wrap_pi(d)
    return d


@njit(cache=True)
def has_inf(z):
    """True if the 1-D array ``z`` holds ±inf or a value beyond ±1e150 (``Z_MAX``: its
    square would overflow). NaN is a dropout; these are errors."""
    for i in range(z.shape[0]):
        if math.isinf(z[i]) or abs(z[i]) > Z_MAX:
            return True
    return False


@njit(cache=True, inline="always")
def _discretise(cvi, cvq, dt, Phi, Qd):
    """Φ(dt), Q(dt) of the cv pairs into ``Phi``, ``Qd`` (as ``params.cv_blocks``, eq. 24)."""
    dt2 = dt * dt
    for p in range(cvi.shape[0]):
        q = cvi[p, 0]
        a = cvi[p, 1]
        r = cvi[p, 2]
        s = cvq[p]
        Phi[q, a, r] = dt
        Qd[q, a, a] = s * (dt2 * dt / 3.0)
        Qd[q, a, r] = s * (dt2 / 2.0)
        Qd[q, r, a] = s * (dt2 / 2.0)
        Qd[q, r, r] = s * dt


@njit(cache=True, inline="always")
def _read_row(Z, t, ui, z):
    """Row ``t`` of ``Z`` times ``ui`` (1 / the caller's unit) into ``z``; a status (an
    inf, or |Z| > Z_MAX). A product: exact for radians, and cheaper than a division."""
    for i in range(z.shape[0]):
        v = Z[t, i]
        if abs(v) > Z_MAX:
            return INFINITE if math.isinf(v) else TOO_LARGE
        z[i] = v * ui
    return OK


# --------------------------------------------------------------------------------------
# b = c = 1: independent scalar filters (exact special case of the general kernel)


@njit(cache=True, inline="always")
def _scalar_predict(phi, qd, x, p):
    """Eqs. 26-27 for one scalar state (the operation order of :func:`_predict`)."""
    return phi * x, phi * p * phi + qd


@njit(cache=True, inline="always")
def _scalar_gain(h, r, pq):
    """``(h p, 1 / (h p h + r))`` — eq. 28's pieces for one scalar state."""
    hp = h * pq
    return hp, 1.0 / (hp * h + r)


@njit(cache=True, inline="always")
def _scalar_correct(h, r, xq, pq, hp, dn, kq):
    """Eq. 29 and the Joseph form of eq. 30 for one scalar state."""
    xq += hp * dn
    a = 1.0 - kq * h
    return xq, (a * pq) * a + kq * (r * kq)


@njit(cache=True, inline="always")
def _scalar_step(gated, Phi, Qd, H, R, wrap, midx, gate_thr, x, P, z, rej, dd):
    """One step of independent scalar filters (b = c = 1); returns the NIS. Gated, the NIS
    over the present components decides before any correction (the pieces wait in ``dd``)."""
    nb = x.shape[0]
    nis = 0.0
    m = 0
    if gated:
        for i in range(rej.shape[0]):
            rej[i] = 0
    for q in range(nb):
        xq, pq = _scalar_predict(Phi[q, 0, 0], Qd[q, 0, 0], x[q, 0], P[q, 0, 0])
        if gated:
            dd[q, 0] = 0.0
        zq = z[midx[q, 0]]
        if math.isfinite(zq):
            h = H[q, 0, 0]
            r = R[q, 0, 0]
            d = _innov(zq, h * xq, wrap[q, 0])
            hp, inv = _scalar_gain(h, r, pq)
            dn = d * inv
            if gated:
                dd[q, 0] = 1.0
                dd[q, 1] = dn
                dd[q, 2] = hp * inv
            else:
                xq, pq = _scalar_correct(h, r, xq, pq, hp, dn, hp * inv)
            nis += d * dn
            m += 1
        x[q, 0] = xq
        P[q, 0, 0] = pq
    if m == 0:
        return math.nan
    if gated:
        if nis > gate_thr[m]:
            for q in range(nb):
                if dd[q, 0] != 0.0:
                    rej[midx[q, 0]] = 1
            return nis
        for q in range(nb):
            if dd[q, 0] != 0.0:
                h = H[q, 0, 0]
                pq = P[q, 0, 0]
                x[q, 0], P[q, 0, 0] = _scalar_correct(h, R[q, 0, 0], x[q, 0], pq, h * pq,
                                                      dd[q, 1], dd[q, 2])
    return nis


# --------------------------------------------------------------------------------------
# b = 2, c = 1 or 2 without gating or adaptation (per-axis angle + rate): the same
# arithmetic as _predict/_update, with the 2×2 algebra unrolled


@njit(cache=True, inline="always")
def _two_predict(Phi, Qd, q, x0, x1, p00, p01, p11):
    """Eqs. 26-27 for one two-state block ``q`` (P symmetric: p00, p01, p11)."""
    f00 = Phi[q, 0, 0]
    f01 = Phi[q, 0, 1]
    f10 = Phi[q, 1, 0]
    f11 = Phi[q, 1, 1]
    x0, x1 = f00 * x0 + f01 * x1, f10 * x0 + f11 * x1
    t00 = f00 * p00 + f01 * p01
    t01 = f00 * p01 + f01 * p11
    t10 = f10 * p00 + f11 * p01
    t11 = f10 * p01 + f11 * p11
    p00 = (t00 * f00 + t01 * f01) + Qd[q, 0, 0]
    p01 = (t00 * f10 + t01 * f11) + Qd[q, 0, 1]
    p11 = (t10 * f10 + t11 * f11) + Qd[q, 1, 1]
    return x0, x1, p00, p01, p11


@njit(cache=True, inline="always")
def _two_joseph(a00, a01, a10, a11, p00, p01, p11):
    """``A P Aᵀ`` for a 2×2 A and symmetric P (the first term of eq. 30's Joseph form)."""
    u00 = a00 * p00 + a01 * p01
    u01 = a00 * p01 + a01 * p11
    u10 = a10 * p00 + a11 * p01
    u11 = a10 * p01 + a11 * p11
    return u00 * a00 + u01 * a01, u00 * a10 + u01 * a11, u10 * a10 + u11 * a11


@njit(cache=True, inline="always")
def _two_update_one(h0, h1, r, wrap_it, zq, x0, x1, p00, p01, p11):
    """Eqs. 28-30 (Joseph form) for a two-state block seeing one component ``zq``: the new
    ``(x0, x1, p00, p01, p11)`` and the NIS term ``d² / S``."""
    d = _innov(zq, h0 * x0 + h1 * x1, wrap_it)
    hp0 = h0 * p00 + h1 * p01
    hp1 = h0 * p01 + h1 * p11
    inv = 1.0 / ((hp0 * h0 + hp1 * h1) + r)  # eq. 28
    dn = d * inv
    x0 += hp0 * dn  # eq. 29
    x1 += hp1 * dn
    k0 = hp0 * inv
    k1 = hp1 * inv
    # Joseph form (eq. 30): A = I - K H
    j00, j01, j11 = _two_joseph(1.0 - k0 * h0, -(k0 * h1), -(k1 * h0), 1.0 - k1 * h1,
                                p00, p01, p11)
    p00 = j00 + k0 * (r * k0)
    p01 = j01 + k0 * (r * k1)
    p11 = j11 + k1 * (r * k1)
    return x0, x1, p00, p01, p11, d * dn


@njit(cache=True, inline="always")
def _two_step(Phi, Qd, H, R, wrap, midx, x, P, z):
    """One step of b = 2 blocks seeing ``c`` (1 or 2) components with a diagonal R
    block, one present component after the other (exact: sequential processing,
    Bierman 1977); returns the NIS, the sum of the components' terms."""
    nis = 0.0
    m = 0
    for q in range(x.shape[0]):
        x0, x1, p00, p01, p11 = _two_predict(Phi, Qd, q, x[q, 0], x[q, 1], P[q, 0, 0],
                                             P[q, 0, 1], P[q, 1, 1])
        for a in range(midx.shape[1]):
            za = z[midx[q, a]]
            if math.isfinite(za):
                x0, x1, p00, p01, p11, dnis = _two_update_one(
                    H[q, a, 0], H[q, a, 1], R[q, a, a], wrap[q, a], za, x0, x1, p00, p01, p11)
                nis += dnis
                m += 1
        x[q, 0] = x0
        x[q, 1] = x1
        P[q, 0, 0] = p00
        P[q, 0, 1] = p01
        P[q, 1, 0] = p01
        P[q, 1, 1] = p11
    return nis if m > 0 else math.nan


# --------------------------------------------------------------------------------------
# general blocks: predict, then update in stages (present components, innovations,
# adaptation, factor + NIS + gate, gain + Joseph form)


@njit(cache=True)
def _predict(Phi, Qd, x, P, tb, tbb):
    """Eqs. 26-27 for every block: x ← Φx, P ← ΦPΦᵀ + ΓQΓᵀ."""
    nb, b = x.shape
    for q in range(nb):
        for i in range(b):
            s = 0.0
            for j in range(b):
                s += Phi[q, i, j] * x[q, j]
            tb[i] = s
        for i in range(b):
            x[q, i] = tb[i]
        # tbb = Φ P
        for i in range(b):
            for j in range(b):
                s = 0.0
                for m in range(b):
                    s += Phi[q, i, m] * P[q, m, j]
                tbb[i, j] = s
        # P = tbb Φᵀ + Qd, symmetric by construction (upper computed, mirrored)
        for i in range(b):
            for j in range(i, b):
                s = 0.0
                for m in range(b):
                    s += tbb[i, m] * Phi[q, j, m]
                v = s + Qd[q, i, j]
                P[q, i, j] = v
                P[q, j, i] = v


@njit(cache=True, inline="always")
def _chol(S, L, q, m):
    """Lower Cholesky factor of the leading m×m of S[q] into L[q]; False if not SPD."""
    for i in range(m):
        for j in range(i + 1):
            s = S[q, i, j]
            for t in range(j):
                s -= L[q, i, t] * L[q, j, t]
            if i == j:
                if not (s > 0.0):
                    return False
                L[q, i, i] = math.sqrt(s)
            else:
                L[q, i, j] = s / L[q, j, j]
    return True


@njit(cache=True, inline="always")
def _chol_solve(L, q, m, v, qv):
    """v[qv] ← S[q]⁻¹ v[qv] in place, S[q] = L[q] L[q]ᵀ (leading m×m); v is 2-D."""
    for i in range(m):
        s = v[qv, i]
        for t in range(i):
            s -= L[q, i, t] * v[qv, t]
        v[qv, i] = s / L[q, i, i]
    for i in range(m - 1, -1, -1):
        s = v[qv, i]
        for t in range(i + 1, m):
            s -= L[q, t, i] * v[qv, t]
        v[qv, i] = s / L[q, i, i]


@njit(cache=True, inline="always")
def _present(midx, z, av, rej):
    """Per block, the present (finite) components into ``av[q, :m]``, m in ``av[q, c]``;
    clears ``rej``; returns the total number of present components."""
    nb, cc = midx.shape
    for i in range(z.shape[0]):
        rej[i] = 0
    mtot = 0
    for q in range(nb):
        m = 0
        for a in range(cc):
            if math.isfinite(z[midx[q, a]]):
                av[q, m] = a
                m += 1
        av[q, cc] = m
        mtot += m
    return mtot


@njit(cache=True, inline="always")
def _hp(H, P, q, ia, a, b, HP):
    """Row ``a`` of HP = H P for block ``q`` and component ``ia``."""
    for j in range(b):
        s = 0.0
        for t in range(b):
            s += H[q, ia, t] * P[q, t, j]
        HP[q, a, j] = s


@njit(cache=True, inline="always")
def _hqh(H, Qd, q, ia, ib, b):
    """``(H ΓQΓᵀ Hᵀ)[ia, ib]`` of block ``q``."""
    s = 0.0
    for j in range(b):
        for t in range(b):
            s += H[q, ia, j] * Qd[q, j, t] * H[q, ib, t]
    return s


@njit(cache=True, inline="always")
def _innovations(H, R, wrap, midx, x, P, z, av, y, HP, S):
    """y = z − Hx (eq. 29, wrapped), HP = H P and S = H P Hᵀ + R (eq. 28), per block."""
    nb, b = x.shape
    cc = midx.shape[1]
    for q in range(nb):
        m = av[q, cc]
        for a in range(m):
            ia = av[q, a]
            s = 0.0
            for j in range(b):
                s += H[q, ia, j] * x[q, j]
            y[q, a] = _innov(z[midx[q, ia]], s, wrap[q, ia])
            _hp(H, P, q, ia, a, b, HP)
        for a in range(m):
            ia = av[q, a]
            for a2 in range(a + 1):
                ib = av[q, a2]
                s = 0.0
                for j in range(b):
                    s += HP[q, a, j] * H[q, ib, j]
                v = s + R[q, ia, ib]
                S[q, a, a2] = v
                S[q, a2, a] = v


@njit(cache=True, inline="always")
def _solve_nis(av, y, S, L, w, cc):
    """Factor S per block, ``w = S⁻¹ y``; returns ``(ok, yᵀ S⁻¹ y)``."""
    nis = 0.0
    for q in range(av.shape[0]):
        m = av[q, cc]
        if m == 0:
            continue
        if not _chol(S, L, q, m):
            return False, math.nan
        for a in range(m):
            w[q, a] = y[q, a]
        _chol_solve(L, q, m, w, q)
        for a in range(m):
            nis += y[q, a] * w[q, a]
    return True, nis


@njit(cache=True, inline="always")
def _adapt(adapt, adapt_thr, adapt_max, H, R, P, Qd, window, mtot, av, y, HP, S, L, w):
    """Innovation-adaptive scaling (nominal NIS into the window, chi-square test, inflate
    ΓQΓᵀ (adapt 1) or R (adapt 2) in P / HP / S by covariance matching); ``(ok, scale)``."""
    nb, b = P.shape[0], P.shape[1]
    cc = av.shape[1] - 1
    ok, nis0 = _solve_nis(av, y, S, L, w, cc)
    if not ok:
        return False, 1.0
    trS = 0.0
    trX = 0.0
    for q in range(nb):
        for a in range(av[q, cc]):
            ia = av[q, a]
            trS += S[q, a, a]
            trX += _hqh(H, Qd, q, ia, ia, b) if adapt == 1 else R[q, ia, ia]
    M = window.shape[0]
    for r in range(M - 1):
        window[r, 0] = window[r + 1, 0]
        window[r, 1] = window[r + 1, 1]
    window[M - 1, 0] = nis0
    window[M - 1, 1] = mtot
    e = 0.0
    D = 0
    for r in range(M):
        if window[r, 1] > 0:
            e += window[r, 0]
            D += int(window[r, 1])
    e /= D
    if not (e > adapt_thr[D] and trX > 0.0):
        return True, 1.0
    # covariance matching: inflate Q (or R) so that tr S grows by the factor e
    scale = min(1.0 + (e - 1.0) * trS / trX, adapt_max)
    ex = scale - 1.0
    for q in range(nb):
        m = av[q, cc]
        if adapt == 1:
            for i in range(b):
                for j in range(b):
                    P[q, i, j] += ex * Qd[q, i, j]
            for a in range(m):
                _hp(H, P, q, av[q, a], a, b, HP)
        for a in range(m):
            ia = av[q, a]
            for a2 in range(m):
                ib = av[q, a2]
                if adapt == 1:
                    S[q, a, a2] += ex * _hqh(H, Qd, q, ia, ib, b)
                else:
                    S[q, a, a2] += ex * R[q, ia, ib]
    return True, scale


@njit(cache=True, inline="always")
def _correct(H, R, x, P, av, w, HP, L, K, rs, tb, tbb, tbb2):
    """Gain Kᵀ = S⁻¹ H P (eq. 28), x ← x + K y (eq. 29), Joseph-form P (eq. 30); ``rs``
    scales R in the K R Kᵀ term (the adaptive-R factor, else 1)."""
    nb, b = x.shape
    cc = av.shape[1] - 1
    for q in range(nb):
        m = av[q, cc]
        if m == 0:
            continue
        # Kᵀ = S⁻¹ H P, column by column
        for j in range(b):
            for a in range(m):
                tb[0, a] = HP[q, a, j]
            _chol_solve(L, q, m, tb, 0)
            for a in range(m):
                K[q, j, a] = tb[0, a]
        # x ← x + (HP)ᵀ S⁻¹ y
        for j in range(b):
            s = 0.0
            for a in range(m):
                s += HP[q, a, j] * w[q, a]
            x[q, j] += s
        # P ← (I-KH) P (I-KH)ᵀ + K R Kᵀ
        for i in range(b):
            for j in range(b):
                s = 1.0 if i == j else 0.0
                for a in range(m):
                    s -= K[q, i, a] * H[q, av[q, a], j]
                tbb[i, j] = s
        for i in range(b):
            for j in range(b):
                s = 0.0
                for t in range(b):
                    s += tbb[i, t] * P[q, t, j]
                tbb2[i, j] = s
        for i in range(b):
            for j in range(i, b):
                s = 0.0
                for t in range(b):
                    s += tbb2[i, t] * tbb[j, t]
                s2 = 0.0
                for a in range(m):
                    ia = av[q, a]
                    s3 = 0.0
                    for a2 in range(m):
                        s3 += R[q, ia, av[q, a2]] * K[q, j, a2]
                    s2 += K[q, i, a] * (rs * s3)
                v = s + s2
                P[q, i, j] = v
                P[q, j, i] = v


@njit(cache=True)
def _update(c, wk, z, Qd):
    """Eqs. 28-30 (Joseph form) for all blocks, with dropouts, gating and adaptation;
    ``(status, nis over the present components (NaN if none), adaptive scale)``."""
    H, R, wrap, midx, gate_thr, adapt = c.H, c.R, c.wrap, c.midx, c.gate_thr, c.adapt
    av, y, w, HP, S, L, rej = wk.av, wk.y, wk.w, wk.HP, wk.S, wk.L, wk.rej
    x, P, window = wk.x, wk.P, wk.window
    cc = midx.shape[1]
    mtot = _present(midx, z, av, rej)
    if mtot == 0:
        return OK, math.nan, 1.0
    _innovations(H, R, wrap, midx, x, P, z, av, y, HP, S)
    scale = 1.0
    if adapt != 0:
        ok, scale = _adapt(adapt, c.adapt_thr, c.adapt_max, H, R, P, Qd, window, mtot, av, y,
                           HP, S, L, w)
        if not ok:
            return NOT_SPD, math.nan, 1.0
    ok, nis = _solve_nis(av, y, S, L, w, cc)
    if not ok:
        return NOT_SPD, math.nan, scale
    if nis > gate_thr[mtot]:
        for q in range(av.shape[0]):
            for a in range(av[q, cc]):
                rej[midx[q, av[q, a]]] = 1
        return OK, nis, scale
    _correct(H, R, x, P, av, w, HP, L, wk.K, scale if adapt == 2 else 1.0, wk.tb, wk.tbb,
             wk.tbb2)
    return OK, nis, scale


# --------------------------------------------------------------------------------------
# the templates: one step of any structure, a batch of rows, and the entry points


@njit(cache=True, inline="always")
def _step(c, wk, kind, Phi, Qd, z):
    """Predict with (Φ, ΓQΓᵀ) and update with ``z``; returns ``(status, nis, scale)``."""
    if kind == _SCALAR or kind == _SCALAR_GATED:
        return OK, _scalar_step(kind == _SCALAR_GATED, Phi, Qd, c.H, c.R, c.wrap, c.midx,
                                c.gate_thr, wk.x, wk.P, z, wk.rej, wk.dd), 1.0
    if kind == _TWO or kind == _TWO2:
        return OK, _two_step(Phi, Qd, c.H, c.R, c.wrap, c.midx, wk.x, wk.P, z), 1.0
    _predict(Phi, Qd, wk.x, wk.P, wk.tb[0], wk.tbb)
    return _update(c, wk, z, Qd)


@njit(cache=True, inline="always")
def _emit(t, est, var, zj, last, j, u, est_out, std_out, ts):
    """Output column ``j`` of row ``t`` in the caller's unit ``u`` per radian, on the 2π
    branch nearest the reference ``zj`` (the last finite one during a dropout). ``zj =
    z * keep`` and the initial ``last`` choose the branch (no run-time branch: see
    docs/kalman.md#the-kernels): ``keep`` 1, ``last`` NaN the measurement's; ``keep``
    NaN the continuous state; ``keep`` 0, ``last`` 0 wrapped into (-π, π]. The 1σ goes
    to row ``t * ts`` of ``std_out`` (``ts`` 0: a one-row sink, no 1σ wanted)."""
    if math.isfinite(zj):
        last[j] = zj
    ref = last[j]
    if math.isfinite(ref):
        est = ref + _innov(est, ref, 1)
    est_out[t, j] = est * u
    std_out[t * ts, j] = math.sqrt(var if var > 0.0 else 0.0) * u


@njit(cache=True, inline="always")
def _rows(cf, ci, sf, si, Z, dts, spec, out, kind, B, C, angles):
    """Predict + update over every row of ``Z`` (N, k); returns (status, rows done).

    ``dts`` (N,) intervals for the cv pairs (length 0: constant Φ, Q); ``out`` =
    ``(A, B, nis, rejected, scale)``, the last three written when they have N rows.
    Histories (``angles`` False): ``A`` (N, n) the state, ``B`` (N, nb·b·b) packed P.
    Angles (``filter_angles``): ``Z`` in the caller's unit, ``spec = (u, keep, oq, oi,
    last)``; column j is state ``(oq[j], oi[j])``, measured by column j, into ``A`` (may
    be ``Z``: a row is read before it is written) and its 1σ into ``B`` (see :func:`_emit`).
    """
    c = coef(cf, ci, B, C)
    wk = work(c, sf, si)
    u, keep, oq, oi, last = spec
    A, Bo, nis_out, rej_out, scale_out = out
    x, P, rej, z, sidx, b = wk.x, wk.P, wk.rej, wk.z, c.sidx, c.b
    ui = 1.0 / u
    timed = B != 1 and dts.shape[0] > 0  # b = 1: no cv pairs
    Phi, Qd = (wk.Phi, wk.Qd) if timed else (c.Phi, c.Qd)
    N, k = Z.shape
    ts = 1 if Bo.shape[0] == N else 0
    want_nis, want_rej = nis_out.shape[0] == N, rej_out.shape[0] == N
    want_scale = scale_out.shape[0] == N
    for t in range(N):
        if angles:
            rs = _read_row(Z, t, ui, z)
            if rs != OK:
                return rs, t
            zt = z
        else:
            zt = Z[t]
        if timed:
            _discretise(c.cvi, c.cvq, dts[t], Phi, Qd)
        st, nis, sc = _step(c, wk, kind, Phi, Qd, zt)
        if st != OK:
            return st, t
        if angles:
            for j in range(oq.shape[0]):
                q = oq[j]
                i = 0 if B == 1 else oi[j]
                _emit(t, x[q, i], P[q, i, i], z[j] * keep, last, j, u, A, Bo, ts)
        else:
            for q in range(x.shape[0]):
                for i in range(b):
                    A[t, sidx[q, i]] = x[q, i]
                    for j in range(b):
                        Bo[t, (q * b + i) * b + j] = P[q, i, j]
        if want_nis:
            nis_out[t] = nis
        if want_rej:
            for i in range(k):
                rej_out[t, i] = rej[i] != 0
        if want_scale:
            scale_out[t] = sc
    return OK, N


@njit(cache=True, inline="always")
def _step1(cf, ci, sf, si, z, dt, kind, B, C):
    """One predict + update in place (``dt`` NaN: constant Φ, Q); (status, nis, scale)."""
    c = coef(cf, ci, B, C)
    wk = work(c, sf, si)
    Phi, Qd = c.Phi, c.Qd
    if B != 1 and not math.isnan(dt):
        Phi, Qd = wk.Phi, wk.Qd
        _discretise(c.cvi, c.cvq, dt, Phi, Qd)
    return _step(c, wk, kind, Phi, Qd, z)


def _entries(kind):
    """The compiled entry points of one :class:`Structure` (its value and block sizes
    are constants of the compiled code; numba caches each closure by their values)."""
    kind = int(kind)
    B, C = SIZES[kind]

    @njit(cache=True)
    def run(cf, ci, sf, si, Z, dts, out):
        """Histories of a batch (``out``: see :func:`_rows`)."""
        return _rows(cf, ci, sf, si, Z, dts, (1.0, 1.0, ci[:0], ci[:0], cf[:0]), out, kind,
                     B, C, False)

    @njit(cache=True)
    def run_angles(cf, ci, sf, si, Z, dts, spec, out):
        """The batch of ``filter_angles`` (``spec``, ``out``: see :func:`_rows`)."""
        return _rows(cf, ci, sf, si, Z, dts, spec, out, kind, B, C, True)

    @njit(cache=True)
    def step(cf, ci, sf, si, z, dt):
        """One step in place (``dt`` NaN: constant Φ, Q); (status, nis, scale)."""
        return _step1(cf, ci, sf, si, z, dt, kind, B, C)

    return run, run_angles, step


#: Entry points by :class:`Structure` value.
RUN, RUN_ANGLES, STEP = zip(*(_entries(s) for s in Structure))


@njit(cache=True)
def predict(cf, ci, sf, si, dt):
    """Eqs. 26-27 in place (``dt`` NaN: constant Φ, Q)."""
    c = coef(cf, ci, -1, -1)
    wk = work(c, sf, si)
    if math.isnan(dt):
        _predict(c.Phi, c.Qd, wk.x, wk.P, wk.tb[0], wk.tbb)
    else:
        _discretise(c.cvi, c.cvq, dt, wk.Phi, wk.Qd)
        _predict(wk.Phi, wk.Qd, wk.x, wk.P, wk.tb[0], wk.tbb)


@njit(cache=True)
def update(cf, ci, sf, si, z):
    """Eqs. 28-30 in place (the general update, exact for every structure)."""
    c = coef(cf, ci, -1, -1)
    return _update(c, work(c, sf, si), z, c.Qd)


@njit(cache=True)
def emit_angles(X, var, Z, u, keep, last, cols, est_out, std_out):
    """:func:`_emit` over histories (smoothed ``X`` (N, n), variances ``var`` (N, n));
    ``keep``, ``last`` as for :func:`_rows`."""
    no = cols.shape[0]
    for t in range(X.shape[0]):
        for j in range(no):
            s = cols[j]
            _emit(t, X[t, s], var[t, s], Z[t, j] / u * keep, last, j, u, est_out, std_out, 1)


@njit(cache=True)
def intervals(T, d):
    """True if the time stamps ``T`` (N,) are finite and non-decreasing with finite
    differences; then ``d[i] = T[i] - T[i-1]`` for i >= 1 (``d`` of length 0: only the
    check). One branch-free pass (callers find the row of a problem in numpy)."""
    N = T.shape[0]
    ok = N == 0 or math.isfinite(T[0])
    for i in range(1, N):
        v = T[i] - T[i - 1]
        ok &= (v >= 0.0) & (v < math.inf)  # NaN fails both: a NaN or inf stamp, a decrease
    if ok and d.shape[0] > 0:
        for i in range(1, N):
            d[i] = T[i] - T[i - 1]
    return ok


@njit(cache=True)
def first_finite(Z, u):
    """Per column the first finite value of ``Z / u`` (NaN if none)."""
    N, k = Z.shape
    out = np.full(k, np.nan)
    for j in range(k):
        for t in range(N):
            if math.isfinite(Z[t, j]):
                out[j] = Z[t, j] / u
                break
    return out


# --------------------------------------------------------------------------------------
# Rauch-Tung-Striebel smoother (full matrices)


@njit(cache=True)
def rts_backward(Phi, Qd, X, P, qscale, Xs, Ps):
    """RTS backward pass over filtered ``X`` (N, n), ``P`` (N, n, n) into ``Xs``, ``Ps``.

    ``Phi``, ``Qd``: (1, n, n), or (N, n, n) the transition *into* each row; prior k+1
    ``Φ P_k Φᵀ + qscale[k+1] ΓQΓᵀ``. Returns 0, or -1 when a prior is singular.
    """
    N, n = X.shape
    per_row = Phi.shape[0] > 1
    Xs[N - 1] = X[N - 1]
    Ps[N - 1] = P[N - 1]
    for t in range(N - 2, -1, -1):
        r = t + 1 if per_row else 0
        F = Phi[r]
        xp = F @ X[t]
        PPt = F @ P[t]
        Pp = PPt @ F.T + qscale[t + 1] * Qd[r]
        Pp = 0.5 * (Pp + Pp.T)
        # C = P_t Φᵀ Pp⁻¹  ->  Cᵀ = Pp⁻¹ Φ P_t (Pp symmetric)
        try:
            Ct = np.linalg.solve(Pp, PPt)
        except Exception:  # noqa: BLE001 - numba raises a generic error
            return -1
        C = Ct.T
        Xs[t] = X[t] + C @ (Xs[t + 1] - xp)
        Pt = P[t] + C @ (Ps[t + 1] - Pp) @ Ct
        Ps[t] = 0.5 * (Pt + Pt.T)
    return 0
