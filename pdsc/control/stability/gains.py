"""The slave gains of the PDSC law (12) and the theorem's constant K (:mod:`pdsc.control.stability`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdsc.control.laws import synchronization_matrix
from pdsc.errors import GainError

__all__ = ["TheoremGains"]


def _slave_matrix(value, n, name) -> np.ndarray:
    """A slave gain as an (n, n) matrix, from a scalar, a diagonal (n,) or a matrix."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = a * np.eye(n)
    elif a.ndim == 1:
        if a.shape[0] != n:
            hint = (" (the paper's tables list every joint: drop the master's entry)"
                    if a.shape[0] == n + 1 else "")
            raise GainError(f"{name}: expected {n} slave gains (a vector of {n} or a {n} x {n} matrix), "
                            f"got {a.shape[0]} values{hint}")
        a = np.diag(a)
    elif a.shape != (n, n):
        raise GainError(f"{name}: expected a {n} x {n} matrix for the {n} slaves, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise GainError(f"{name}: gains must be finite, got {value!r}")
    return a


@dataclass(frozen=True)
class TheoremGains:
    """Slave gains of the PDSC law (12) and the theorem's constant K.

    Parameters
    ----------
    Kps, Kds, B : (n, n) arrays
        Slave proportional and derivative gains and the coupling gain (B = 0 is
        PDC-PD). Not required to be positive: that is what condition 1 checks.
    K : (n, n) array
        The user's constant K of Eq. (28), symmetric positive definite.
    """

    Kps: np.ndarray
    Kds: np.ndarray
    B: np.ndarray
    K: np.ndarray

    @classmethod
    def from_values(cls, Kps, Kds, B, K, n) -> "TheoremGains":
        """Gains from scalars, diagonals (n,) or (n, n) matrices for ``n`` slaves.

        Raises
        ------
        GainError
            On a wrong size, a non-finite value, or a K that is not symmetric
            positive definite.
        """
        K = _slave_matrix(K, n, "K")
        if not np.allclose(K, K.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(K).max())):
            raise GainError(f"K must be symmetric (only its symmetric part enters Eq. 28), got {K.tolist()}")
        lam = np.linalg.eigvalsh(K).min()
        if lam <= 0:
            raise GainError(f"K must be positive definite, its smallest eigenvalue is {lam:.6g}")
        return cls(_slave_matrix(Kps, n, "Kps"), _slave_matrix(Kds, n, "Kds"), _slave_matrix(B, n, "B"), K)

    @property
    def n(self) -> int:
        return self.Kps.shape[0]

    @property
    def coupling(self) -> np.ndarray:
        """I + B T, Eq. (12)."""
        return np.eye(self.n) + self.B @ synchronization_matrix(self.n)

    @property
    def Kps_bar(self) -> np.ndarray:
        return self.Kps @ self.coupling

    @property
    def Kds_bar(self) -> np.ndarray:
        return self.Kds @ self.coupling

    def with_K(self, K) -> "TheoremGains":
        return TheoremGains.from_values(self.Kps, self.Kds, self.B, K, self.n)
