r"""The stability theorem of Ouyang & Pano (Sec. 4) as a checker.

Conditions of Eq. (15) along a trajectory, the Lyapunov function of Eq. (28),
its derivative, the lumped disturbance rho of Eqs. (26)-(27) and the ultimate
bounds of Eq. (39), on arrays.

Notation
--------
``a = qd_m``, ``a_dot = qdd_m``, ``'`` is d/dq_m, ``M = M_ss``, ``C = C_ss``
(Christoffel form), ``N = a^2 M``, ``Kp = Kps (I + B T)`` (Kps_bar),
``Kd = Kds (I + B T)`` (Kds_bar), ``sym X = (X + X^T)/2``,
``skw X = (X - X^T)/2``, ``x = ||e_s||``, ``y = ||e_s'||``, ``r = ||rho||``.
K is the user's constant symmetric K > 0.

Error dynamics (26), from Eq. (7) and the law (12)::

    N e'' + (Kd + a_dot M + a C) e' + Kp e = rho                         (26)
    rho = N q_sd'' + (a_dot M + a C) q_sd' + a_dot M_sm + a C_sm + G_s + F_s   (27)

with M, C, G, F at the actual state. Lyapunov function (28)::

    V = 1/2 e^T (Kp + K + Kd) e + e^T N e' + 1/2 e'^T N e'               (28)

Derivation of dV/dq_m (the printed Eq. 34 and condition 5 lost their operators)
-------------------------------------------------------------------------------
Two facts along the motion: ``da/dq_m = a_dot / a``, so ``(a^2)' = 2 a_dot``;
and ``M' = dM/dt / a = (C + C^T) / a`` (property P3). Hence

    N' = 2 a_dot M + a (C + C^T).

Differentiating (28) (only symmetric parts enter quadratic forms) and
substituting ``N e'' = rho - (Kd + a_dot M + a C) e' - Kp e`` from (26)::

    V' = e^T sym(Kp + K + Kd) e' + e'^T N e' + e^T N' e' + 1/2 e'^T N' e'
         + (e + e')^T N e''
       = - e^T sym(Kp) e - e'^T (sym(Kd) - a^2 M) e' + e^T A e' + (e + e')^T rho   (34)

    A = K + a C^T + a_dot M + skw(Kp) - skw(Kd).

(The e'-e' terms in a_dot M and a sym(C) cancel exactly; in the e-e' terms,
``sym(Kp) - Kp^T = skw(Kp)`` and ``sym(Kd) - Kd = -skw(Kd)``.) This is an
identity, checked in the tests against finite differences of V along an
integrated Eq. (26). With ``|e^T A e'| <= ||A||_2 x y <= 1/2 ||A||_2 (x^2 + y^2)``
and ``|(e + e')^T rho| <= r (x + y)``::

    V' <= - rho_e x^2 - rho_e' y^2 + r (x + y)                           (34, bound)
    rho_e  = lambda_min(sym Kp) - 1/2 ||A||_2                             (condition 4)
    rho_e' = lambda_min(sym Kd - qd_m^2 M_ss) - 1/2 ||A||_2               (condition 5)

so the "master-motion term" of condition 5 is ``-qd_m^2``.

The printed theorem (reading ``"printed"``)
-------------------------------------------
Both readings are described in ``docs/readings.md#stability-theorem``.
Dropping ``(a^2)' = 2 a_dot`` (treating qd_m as constant when differentiating N)
and taking Kp, Kd symmetric, the same steps give exactly the printed
``A = K + qd_m C^T - qdd_m M_ss`` and the e'^2 coefficient
``Kd + (qdd_m - qd_m^2) M_ss``; the paper then bounds the cross term by
``lambda_max(A)``, which is valid only for a symmetric positive definite A (hence
its condition 2). Reading ``"printed"`` checks that form, with lambda_max and
"> 0" of the non-symmetric A taken on its symmetric part::

    C2: sym(A_p) > 0,   C4: lambda_min(sym Kp) > 1/2 lambda_max(sym A_p),
    C5: lambda_min(sym Kd + (qdd_m - qd_m^2) M_ss) > 1/2 lambda_max(sym A_p).

Reading ``"derived"`` (the default) checks the derived form above; its C2 is
``sym(A) > 0`` with the derived A. Under the derived reading C2 is not needed by
the bound (34) (the spectral norm bounds the cross term for any A) and C1
follows from C4 and C5; both are reported because they are conditions of the
theorem as stated. Conditions 1 and 3 do not depend on the reading::

    C1: sym(Kp) > 0 and sym(Kd) > 0,
    C3: lambda_min(sym Kp) > qd_m^2 lambda_max(M_ss) > 0

(C3 makes V positive definite: the Schur complement of N in the block matrix of
(28) is ``Kp - N``; its second inequality fails wherever the master is at rest,
where the position domain is singular.)

Positive definiteness of the non-symmetric Kp, Kd and A is always checked on
their symmetric parts, since ``x^T X x = x^T sym(X) x``; their eigenvalues can be
positive while the quadratic form is indefinite.

Beside the five conditions the checker reports a sharp margin (not in the
paper): ``lambda_min(Q)`` with ``Q = [[sym Kp, -A/2], [-A^T/2, sym Kd - N]]`` and
the derived A, so that ``V' = -z^T Q z + (e + e')^T rho`` for ``z = [e; e']``.
Q > 0 is necessary and sufficient for the quadratic part of V' to be negative
definite; the derived C4 and C5 imply it.

Ultimate bounds (39)
--------------------
The bound (34) is negative outside the set
``S = {rho_e x^2 + rho_e' y^2 <= r (x + y)}``. Eq. (39) as printed,

    ||e_s||  <= 2 sqrt(1/rho_e^2  + 1/(rho_e rho_e')) r,
    ||e_s'|| <= 2 sqrt(1/rho_e'^2 + 1/(rho_e rho_e')) r,

bounds S; the sharp extent of S (completing the square) is
``x_max = r/2 (1/rho_e + sqrt(1/rho_e^2 + 1/(rho_e rho_e')))`` (and y_max likewise),
at most half of Eq. (39). Note that S is where V may grow: the trajectories are
ultimately confined to the smallest sublevel set of V containing S, which can
reach beyond S in the directions where V is flat. The theorem's bound uses the
infimum of the margins and the supremum of r over the run (the "uniform" bounds
below); the pointwise values are reported as a diagnostic.

T is :func:`pdsc.control.laws.synchronization_matrix`. For one slave it is
``[[0]]``: there is nothing to synchronise, ``I + B T = I`` and the theorem is
that of PDC-PD.

Modules
-------
``pdsc.control.stability`` re-exports the public names of its modules, along the theorem's data flow:

- :mod:`pdsc.control.stability.gains`: :class:`TheoremGains` (Kps, Kds, B, K);
- :mod:`pdsc.control.stability.conditions`: :func:`theorem_margins`, :class:`StabilityReport`, :class:`Condition`;
- :mod:`pdsc.control.stability.samples`: :class:`TheoremSamples`, :func:`check_stability`, :func:`suggest_K`;
- :mod:`pdsc.control.stability.lyapunov`: V (28), dV/dq_m (34), the bounds (39), rho (26)-(27);
- :mod:`pdsc.control.stability.run`: :func:`analyse_run`, :func:`analyse_simulation`, :func:`conditions_along`.
"""

# The modules first (the package's attribute ``lyapunov`` becomes the function below).
from pdsc.control.stability import conditions as _conditions
from pdsc.control.stability import gains as _gains
from pdsc.control.stability import lyapunov as _lyapunov
from pdsc.control.stability import run as _run
from pdsc.control.stability import samples as _samples
from pdsc.control.stability._common import CONDITIONS, READINGS, SHARP, SYMMETRIC_PART_NOTE
from pdsc.control.stability.conditions import *  # noqa: F403
from pdsc.control.stability.gains import *  # noqa: F403
from pdsc.control.stability.lyapunov import *  # noqa: F403
from pdsc.control.stability.run import *  # noqa: F403
from pdsc.control.stability.samples import *  # noqa: F403

__all__ = ["READINGS", "CONDITIONS", "SHARP", "SYMMETRIC_PART_NOTE",
           *_gains.__all__, *_conditions.__all__, *_samples.__all__, *_lyapunov.__all__, *_run.__all__]
