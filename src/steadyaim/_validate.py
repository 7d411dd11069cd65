"""Input checks shared by the public API: every error names the argument."""

from __future__ import annotations

import numpy as np


def as_float_array(name: str, value, *, finite: bool = True) -> np.ndarray:
    """``value`` as float64; ``ValueError`` naming ``name`` if it is not numeric or finite."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric; got {value!r}") from None
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def as_vectors(name: str, value, *, finite: bool = True) -> np.ndarray:
    """A float64 array of shape ``(..., 3)``."""
    arr = as_float_array(name, value, finite=finite)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3); got {arr.shape}")
    return arr


def check_rotation_matrix(
    name: str, value, *, orthonormalize: bool = False, atol: float = 1e-6
) -> np.ndarray:
    """A float64 array of shape ``(..., 3, 3)`` holding proper rotations.

    With ``orthonormalize=True`` each matrix is projected onto SO(3) by SVD (the
    nearest rotation in the Frobenius norm); a matrix with determinant <= 0 (a
    reflection, e.g. a frame of the other handedness, or a singular matrix) has
    no meaningful nearest rotation and still raises. Otherwise a matrix further
    than ``atol`` from orthonormal, or with determinant -1, raises ``ValueError``.
    """
    arr = as_float_array(name, value)
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3); got {arr.shape}")
    if orthonormalize:
        if np.any(np.linalg.det(arr) <= 0):
            raise ValueError(
                f"{name} has determinant <= 0 (a reflection or a singular matrix); "
                "orthonormalize only repairs a nearly orthonormal rotation"
            )
        return project_to_rotation(arr)
    err = np.abs(np.einsum("...ji,...jk->...ik", arr, arr) - np.eye(3)).max(initial=0.0)
    if err > atol:
        raise ValueError(
            f"{name} is not a rotation matrix (|C^T C - I| = {err:.2e} > {atol:g}); "
            "pass orthonormalize=True to project it onto SO(3)"
        )
    if np.any(np.linalg.det(arr) < 0):
        raise ValueError(f"{name} has determinant -1 (a reflection, not a rotation)")
    return arr


def project_to_rotation(C: np.ndarray) -> np.ndarray:
    """Nearest proper rotation (Frobenius norm) to each ``(..., 3, 3)`` matrix, by SVD."""
    U, _, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(C.shape[:-2] + (3,))
    D[..., 2] = d
    return (U * D[..., None, :]) @ Vt
