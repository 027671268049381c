"""Linear algebra on stacks of small matrices: one call for all of them, the same numbers.

NumPy's ``linalg.lstsq`` takes one matrix. The joint path's node derivatives
(:class:`pdsc.motion.trajectory.JointTrajectory`) solve two least-squares problems per node,
thousands on a contour of the paper's arm, and NumPy's Python around each call
costs more than LAPACK's work. :func:`lstsq` hands
the whole stack to the LAPACK kernel that ``np.linalg.lstsq`` calls one matrix at a
time (gelsd, NumPy's generalized ufunc), so each solution is bit for bit the one of
``np.linalg.lstsq`` (``tests/test_linalg.py`` checks it, rank-deficient and wide
matrices included: a NumPy that changed this kernel would fail there).
"""

from __future__ import annotations

import numpy as np

__all__ = ["lstsq"]


def _did_not_converge(err, flag):
    raise np.linalg.LinAlgError("SVD did not converge in Linear Least Squares")


def lstsq(A, B):
    """``np.linalg.lstsq(A[i], B[i], rcond=None)[0]`` for every ``i``.

    Parameters
    ----------
    A : (N, m, n) array
    B : (N, m) array

    Returns
    -------
    (N, n) array
        The minimum-norm least-squares solutions, with NumPy's default ``rcond``
        (machine epsilon times ``max(m, n)``).
    """
    from numpy.linalg import _umath_linalg

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 3 or B.shape != A.shape[:2]:
        raise ValueError(f"lstsq: a stack (N, m, n) of matrices and (N, m) of right-hand sides, got {A.shape} "
                         f"and {B.shape}")
    rcond = np.finfo(float).eps * max(A.shape[1:])
    # As np.linalg.lstsq calls it.
    with np.errstate(call=_did_not_converge, invalid="call", over="ignore", divide="ignore", under="ignore"):
        x = _umath_linalg.lstsq(A, B[..., None], rcond, signature="ddd->ddid")[0]
    return x[..., 0].copy()
