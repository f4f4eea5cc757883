"""Solve and invert the tracker's small dense systems inside compiled kernels.

These are written as loops for numba. ``np.linalg.solve`` and ``np.linalg.inv`` inside a
kernel compile numba's whole LAPACK wrapper: its argument checks, copies and error
messages cost about 6 s of first-run compile per caller. A 4x4 or 5x5 system needs none of
that. Gaussian elimination with partial pivoting is what LAPACK's ``gesv`` does, so the
results agree with it to rounding and an exactly singular matrix raises the same
``LinAlgError``.
"""

import numba
import numpy as np

from stabfit_common import key_caches


@numba.njit(cache=True)
def solve_into(a, b, out):
    """Solve the n x n system a x = b (n x m right-hand sides) into ``out``; a and b kept.

    Raises
    ------
    numpy.linalg.LinAlgError
        When a pivot is exactly zero (the matrix is singular).
    """
    n, m = b.shape
    lu = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            lu[i, j] = a[i, j]
        for j in range(m):
            out[i, j] = b[i, j]
    for col in range(n):
        pivot = col
        for i in range(col + 1, n):
            if abs(lu[i, col]) > abs(lu[pivot, col]):
                pivot = i
        if lu[pivot, col] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular.")
        if pivot != col:
            for j in range(n):
                lu[col, j], lu[pivot, j] = lu[pivot, j], lu[col, j]
            for j in range(m):
                out[col, j], out[pivot, j] = out[pivot, j], out[col, j]
        for i in range(col + 1, n):
            factor = lu[i, col] / lu[col, col]
            if factor == 0.0:
                continue
            for j in range(col + 1, n):
                lu[i, j] -= factor * lu[col, j]
            for j in range(m):
                out[i, j] -= factor * out[col, j]
    for i in range(n - 1, -1, -1):
        for j in range(m):
            acc = out[i, j]
            for k in range(i + 1, n):
                acc -= lu[i, k] * out[k, j]
            out[i, j] = acc / lu[i, i]


@numba.njit(cache=True)
def inverse(a):
    """The inverse of the n x n matrix a (``LinAlgError`` when it is exactly singular)."""
    n = a.shape[0]
    eye = np.zeros((n, n))
    for i in range(n):
        eye[i, i] = 1.0
    out = np.empty((n, n))
    solve_into(a, eye, out)
    return out


# the cached kernels above recompile when any module they are made from changes
key_caches(globals())
