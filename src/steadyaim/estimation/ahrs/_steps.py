"""One-sample entry points of the compiled kernels (shared code with the batch loops).

Each takes ONE workspace array ``w`` (float64: the filter's state, its parameters and a
4-slot output) plus the three sample vectors and writes the new orientation (wxyz
q_enu_from_sensor) to ``w[*_Q:*_Q+4]``; :func:`entry_point` gives the compiled function
for float64 C-contiguous arguments, skipping the dispatcher's type resolution. Why (numba's
per-call cost): docs/ahrs.md, "Stepper speed". The entry point does not check the layout,
so the kernels check the sample vectors' shapes and strides (``ValueError`` before any
state changes; the Python wrapper then names the wrong input).

Workspace layouts (offsets are the constants below):

* MEKF: ``[state (N_STATE) | params (N_PARAMS) | q (4)]``
* Madgwick / Mahony: ``[state (7: q in NWU, Mahony's integral term) | gain (beta or
  2·Kp) | 2·Ki (Mahony) | dt | use_mag (1.0/0.0) | q (4)]``
"""

from __future__ import annotations

import functools

import numba
import numpy as np
from numba import njit

from ._classic import madgwick_step, mahony_step, q_enu
from ._mekf import N_PARAMS, N_STATE, S_SCRATCH, mekf_step

MW_P = N_STATE
MW_Q = N_STATE + N_PARAMS
MW_SIZE = MW_Q + 4

CW_GAIN = 7
CW_KI = 8
CW_DT = 9
CW_USEMAG = 10
CW_Q = 11
CW_SIZE = CW_Q + 4


@njit(cache=True, inline="always")
def _check(g, a, m):
    if g.shape[0] != 3 or a.shape[0] != 3 or m.shape[0] != 3:
        raise ValueError("gyr, acc and mag must each have shape (3,)")
    # the entry point unboxes a strided view as if it were contiguous: refuse it
    if g.strides[0] != 8 or a.strides[0] != 8 or m.strides[0] != 8:
        raise ValueError("gyr, acc and mag must each be contiguous")


@njit(cache=True)
def mekf_one(w, g, a, m):
    _check(g, a, m)
    mekf_step(w, w[MW_P:MW_Q], w[S_SCRATCH:S_SCRATCH + 9],
              g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2])
    w[MW_Q] = w[0]
    w[MW_Q + 1] = w[1]
    w[MW_Q + 2] = w[2]
    w[MW_Q + 3] = w[3]


@njit(cache=True, inline="always")
def _enu(w):
    w[CW_Q], w[CW_Q + 1], w[CW_Q + 2], w[CW_Q + 3] = q_enu(w)


@njit(cache=True)
def madgwick_one(w, g, a, m):
    _check(g, a, m)
    if w[CW_USEMAG] > 0.5:
        madgwick_step(w, w[CW_GAIN], w[CW_DT], g[0], g[1], g[2], a[0], a[1], a[2],
                      m[0], m[1], m[2])
    else:
        madgwick_step(w, w[CW_GAIN], w[CW_DT], g[0], g[1], g[2], a[0], a[1], a[2],
                      0.0, 0.0, 0.0)
    _enu(w)


@njit(cache=True)
def mahony_one(w, g, a, m):
    _check(g, a, m)
    if w[CW_USEMAG] > 0.5:
        mahony_step(w, w[CW_GAIN], w[CW_KI], w[CW_DT], g[0], g[1], g[2], a[0], a[1], a[2],
                    m[0], m[1], m[2])
    else:
        mahony_step(w, w[CW_GAIN], w[CW_KI], w[CW_DT], g[0], g[1], g[2], a[0], a[1], a[2],
                    0.0, 0.0, 0.0)
    _enu(w)


@functools.cache
def entry_point(kernel):
    """The compiled ``kernel(w, g, a, m)`` for four float64 C-contiguous 1-D arrays,
    loaded from numba's cache or compiled once."""
    a = numba.typeof(np.zeros(3))
    return kernel.compile((a, a, a, a))
