"""Small symmetric positive-definite solves on the window's per-frame path, by LAPACK's Cholesky directly.

The window solves a few 3x3 to 9x9 systems on every frame (the static and the arm-correction filter's
steps, the correction's refresh test). ``numpy.linalg.solve`` spends ~4x the arithmetic on its checks
and error-state context there (~10 us a call against ~2.5 us); these call LAPACK through SciPy and
raise ``numpy.linalg.LinAlgError``, as ``numpy.linalg`` does, where the matrix is not positive definite
or the result not finite, so a caller's handling stays the same.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack


def solve_spd(A: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """``A^-1 B`` for a symmetric positive-definite ``A (n, n)`` (its upper triangle is read) and ``B (n,)``
    or ``(n, k)``."""
    _, X, info = lapack.dposv(A, B)
    if info != 0 or not math.isfinite(X.sum()):
        raise np.linalg.LinAlgError(f"not positive definite (LAPACK dposv info {info}) or not finite")
    return X


def whiten(S: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """``L^-1 B`` for the Cholesky factor ``L`` of a symmetric positive-definite ``S = L L^T (n, n)`` (its lower
    triangle is read) and ``B (n, k)``: ``B^T S^-1 B`` is then ``W^T W``, exactly symmetric as numpy forms it.

    ``L^-1`` is formed (LAPACK ``dtrtri``) and multiplied, not solved for: OpenBLAS's triangular solve wakes
    its threads even for a 4x4 system, which doubles its time when the other core is busy.
    """
    L, info = lapack.dpotrf(S, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"not positive definite (LAPACK dpotrf info {info})")
    L_inv, info = lapack.dtrtri(L, lower=1)
    W = L_inv @ B
    if info != 0 or not math.isfinite(W.sum()):
        raise np.linalg.LinAlgError(f"singular Cholesky factor (LAPACK dtrtri info {info}) or not finite")
    return W
