"""The Lyapunov function (28), its derivative (34), the bounds (39) and the disturbance rho (26)-(27)
(:mod:`pdsc.control.stability`)."""

from __future__ import annotations

import numpy as np

from pdsc.errors import PdscError
from pdsc.control.stability._common import _sym
from pdsc.control.stability.conditions import _cross_matrix
from pdsc.control.stability.gains import TheoremGains

__all__ = [
    "lyapunov",
    "lyapunov_derivative",
    "lyapunov_derivative_bound",
    "ultimate_bounds",
    "disturbance_from_model",
    "disturbance_from_errors",
]


# ------------------------------------------------------------------ Lyapunov function, Eq. (28)
def lyapunov(e_s, de_s, qd_m, M_ss, gains: TheoremGains) -> np.ndarray:
    """V of Eq. (28) at each sample.

    ``V = 1/2 e^T (Kp + K + Kd) e + qd_m^2 e^T M_ss e' + 1/2 qd_m^2 e'^T M_ss e'``.

    Parameters
    ----------
    e_s, de_s : (N, n) arrays
        Tracking error and its relative derivative.
    qd_m : (N,) array
    M_ss : (N, n, n) array
    gains : TheoremGains
    """
    e, de = np.atleast_2d(e_s), np.atleast_2d(de_s)
    N = np.asarray(qd_m, float)[:, None, None] ** 2 * M_ss
    E = gains.Kps_bar + gains.K + gains.Kds_bar
    return (0.5 * np.einsum("ki,ij,kj->k", e, E, e) + np.einsum("ki,kij,kj->k", e, N, de)
            + 0.5 * np.einsum("ki,kij,kj->k", de, N, de))


def lyapunov_derivative(e_s, de_s, rho, qd_m, qdd_m, M_ss, C_ss, gains: TheoremGains) -> np.ndarray:
    """dV/dq_m along the error dynamics (26), the identity (34) of the module docstring.

    ``V' = -e^T sym(Kp) e - e'^T (sym(Kd) - qd_m^2 M_ss) e' + e^T A e' + (e + e')^T rho``
    with ``A = K + qd_m C_ss^T + qdd_m M_ss + skw(Kp) - skw(Kd)``.

    Exact where (26) holds with this rho and M_ss, C_ss satisfy P3 along the motion.
    """
    e, de, rho = np.atleast_2d(e_s), np.atleast_2d(de_s), np.atleast_2d(rho)
    qd_m = np.asarray(qd_m, float)
    A = _cross_matrix(gains, qd_m, np.asarray(qdd_m, float), M_ss, C_ss, "derived")
    D = _sym(gains.Kds_bar) - qd_m[:, None, None] ** 2 * M_ss
    return (-np.einsum("ki,ij,kj->k", e, _sym(gains.Kps_bar), e) - np.einsum("ki,kij,kj->k", de, D, de)
            + np.einsum("ki,kij,kj->k", e, A, de) + np.einsum("ki,ki->k", e + de, rho))


def lyapunov_derivative_bound(e_norm, de_norm, rho_norm, rho_e, rho_de) -> np.ndarray:
    """The right-hand side of the bound (34): ``-rho_e x^2 - rho_e' y^2 + ||rho|| (x + y)``."""
    x, y = np.asarray(e_norm, float), np.asarray(de_norm, float)
    return -np.asarray(rho_e) * x**2 - np.asarray(rho_de) * y**2 + np.asarray(rho_norm) * (x + y)


def ultimate_bounds(rho_e, rho_de, rho_norm, form="eq39"):
    """Ultimate bounds on ||e_s|| and ||e_s'||, Eq. (39).

    Parameters
    ----------
    rho_e, rho_de : float or array
        Margins of conditions 4 and 5.
    rho_norm : float or array
        ||rho||.
    form : {"eq39", "sharp"}
        ``"eq39"``: as printed, ``2 sqrt(1/rho_e^2 + 1/(rho_e rho_e')) ||rho||``
        (and likewise for e_s'). ``"sharp"``: the extent of the set where the bound
        (34) is not negative, ``||rho||/2 (1/rho_e + sqrt(1/rho_e^2 + 1/(rho_e rho_e')))``;
        at most half of Eq. (39).

    Returns
    -------
    (bound_e, bound_de) : inf where rho_e <= 0 or rho_e' <= 0.
    """
    if form not in ("eq39", "sharp"):
        raise PdscError(f"unknown form {form!r} of the ultimate bounds; choose 'eq39' or 'sharp'")
    p = np.asarray(rho_e, dtype=float)
    q = np.asarray(rho_de, dtype=float)
    r = np.asarray(rho_norm, dtype=float)
    ok = (p > 0) & (q > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = 1.0 / (p * q)
        if form == "eq39":
            be = 2.0 * np.sqrt(1.0 / p**2 + cross) * r
            bde = 2.0 * np.sqrt(1.0 / q**2 + cross) * r
        else:
            be = 0.5 * r * (1.0 / p + np.sqrt(1.0 / p**2 + cross))
            bde = 0.5 * r * (1.0 / q + np.sqrt(1.0 / q**2 + cross))
    return np.where(ok, be, np.inf), np.where(ok, bde, np.inf)


# ------------------------------------------------------------------ disturbance rho, Eqs. (26)-(27)
def disturbance_from_model(qd_m, qdd_m, M_ss, C_ss, M_sm, C_sm, G_s, F_s, dq_sd, ddq_sd) -> np.ndarray:
    """rho by its definition, Eq. (27), at the actual state.

    ``rho = qd_m^2 M_ss q_sd'' + (qdd_m M_ss + qd_m C_ss) q_sd' + qdd_m M_sm + qd_m C_sm + G_s + F_s``,
    i.e. the slave torque that would make the arm follow the desired relative
    motion exactly, Eq. (7) with q_sd in place of q_s. Shapes: (N,), (N,),
    (N, n, n) x 2, (N, n) for the rest.
    """
    a = np.asarray(qd_m, float)[:, None]
    ad = np.asarray(qdd_m, float)[:, None]
    return (np.einsum("kij,kj->ki", a[:, :, None] ** 2 * M_ss, ddq_sd)
            + np.einsum("kij,kj->ki", ad[:, :, None] * M_ss + a[:, :, None] * C_ss, dq_sd)
            + ad * M_sm + a * C_sm + G_s + F_s)


def disturbance_from_errors(e_s, de_s, dde_s, qd_m, qdd_m, M_ss, C_ss, gains: TheoremGains) -> np.ndarray:
    """rho as the left-hand side of the error dynamics, Eq. (26).

    ``rho = qd_m^2 M_ss e'' + (Kds_bar + qdd_m M_ss + qd_m C_ss) e' + Kps_bar e``.
    Equals :func:`disturbance_from_model` where the applied slave torque is exactly
    the law (12); a regularised relative derivative near qd_m = 0 breaks that.
    """
    a = np.asarray(qd_m, float)[:, None, None]
    ad = np.asarray(qdd_m, float)[:, None, None]
    return (np.einsum("kij,kj->ki", a**2 * M_ss, dde_s)
            + np.einsum("kij,kj->ki", gains.Kds_bar + ad * M_ss + a * C_ss, de_s)
            + np.einsum("ij,kj->ki", gains.Kps_bar, e_s))
