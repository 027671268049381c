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

Error dynamics (26), from Eq. (7) and the law (12):

    N e'' + (Kd + a_dot M + a C) e' + Kp e = rho                         (26)
    rho = N q_sd'' + (a_dot M + a C) q_sd' + a_dot M_sm + a C_sm + G_s + F_s   (27)

with M, C, G, F at the actual state. Lyapunov function (28):

    V = 1/2 e^T (Kp + K + Kd) e + e^T N e' + 1/2 e'^T N e'               (28)

Derivation of dV/dq_m (the printed Eq. 34 and condition 5 lost their operators)
------------------------------------------------------------------------------
Two facts along the motion: ``da/dq_m = a_dot / a``, so ``(a^2)' = 2 a_dot``;
and ``M' = dM/dt / a = (C + C^T) / a`` (property P3). Hence

    N' = 2 a_dot M + a (C + C^T).

Differentiating (28) (only symmetric parts enter quadratic forms) and
substituting ``N e'' = rho - (Kd + a_dot M + a C) e' - Kp e`` from (26):

    V' = e^T sym(Kp + K + Kd) e' + e'^T N e' + e^T N' e' + 1/2 e'^T N' e'
         + (e + e')^T N e''
       = - e^T sym(Kp) e - e'^T (sym(Kd) - a^2 M) e' + e^T A e' + (e + e')^T rho   (34)

    A = K + a C^T + a_dot M + skw(Kp) - skw(Kd).

(The e'-e' terms in a_dot M and a sym(C) cancel exactly; in the e-e' terms,
``sym(Kp) - Kp^T = skw(Kp)`` and ``sym(Kd) - Kd = -skw(Kd)``.) This is an
identity, checked in the tests against finite differences of V along an
integrated Eq. (26). With ``|e^T A e'| <= ||A||_2 x y <= 1/2 ||A||_2 (x^2 + y^2)``
and ``|(e + e')^T rho| <= r (x + y)``:

    V' <= - rho_e x^2 - rho_e' y^2 + r (x + y)                           (34, bound)
    rho_e  = lambda_min(sym Kp) - 1/2 ||A||_2                             (condition 4)
    rho_e' = lambda_min(sym Kd - qd_m^2 M_ss) - 1/2 ||A||_2               (condition 5)

so the "master-motion term" of condition 5 is ``-qd_m^2``.

The printed theorem (reading ``"printed"``)
-------------------------------------------
Dropping ``(a^2)' = 2 a_dot`` (treating qd_m as constant when differentiating N)
and taking Kp, Kd symmetric, the same steps give exactly the printed
``A = K + qd_m C^T - qdd_m M_ss`` and the e'^2 coefficient
``Kd + (qdd_m - qd_m^2) M_ss``; the paper then bounds the cross term by
``lambda_max(A)``, which is valid only for a symmetric positive definite A (hence
its condition 2). Reading ``"printed"`` checks that form, with lambda_max and
"> 0" of the non-symmetric A taken on its symmetric part:

    C2: sym(A_p) > 0,   C4: lambda_min(sym Kp) > 1/2 lambda_max(sym A_p),
    C5: lambda_min(sym Kd + (qdd_m - qd_m^2) M_ss) > 1/2 lambda_max(sym A_p).

Reading ``"derived"`` (the default) checks the derived form above; its C2 is
``sym(A) > 0`` with the derived A. Under the derived reading C2 is not needed by
the bound (34) (the spectral norm bounds the cross term for any A) and C1
follows from C4 and C5; both are reported because they are conditions of the
theorem as stated. Conditions 1 and 3 do not depend on the reading:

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

T is :func:`pdsc.controllers.synchronization_matrix`. For one slave it is
``[[0]]``: there is nothing to synchronise, ``I + B T = I`` and the theorem is
that of PDC-PD.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .controllers import synchronization_matrix
from .dynamics import stacked_terms, to_relative
from .errors import GainError, PdscError

READINGS = ("derived", "printed")
CONDITIONS = ("C1", "C2", "C3", "C4", "C5")
SHARP = "sharp"
SYMMETRIC_PART_NOTE = ("Positive definiteness of the non-symmetric Kps(I+BT), Kds(I+BT) and A is checked "
                       "on their symmetric parts (x^T X x = x^T sym(X) x).")


def _sym(X):
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def _skw(X):
    return 0.5 * (X - np.swapaxes(X, -1, -2))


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


# ------------------------------------------------------------------ the five conditions
def _cross_matrix(gains, qd_m, qdd_m, M_ss, C_ss, reading):
    """The matrix A of the cross term e^T A e' (derived) or the printed A."""
    a = qd_m[:, None, None]
    ad = qdd_m[:, None, None]
    CT = np.swapaxes(C_ss, -1, -2)
    if reading == "derived":
        return gains.K + a * CT + ad * M_ss + _skw(gains.Kps_bar) - _skw(gains.Kds_bar)
    return gains.K + a * CT - ad * M_ss


@dataclass(frozen=True)
class Condition:
    """The margin of one condition of the theorem over the samples.

    Attributes
    ----------
    key : str
        ``"C1"`` .. ``"C5"`` or ``"sharp"``.
    statement : str
        The form that was checked.
    margin : (N,) array
        Left minus right side; the condition holds at a sample where it is > 0.
        NaN at excluded samples.
    t : (N,) array
    """

    key: str
    statement: str
    margin: np.ndarray
    t: np.ndarray = field(repr=False)

    @property
    def holds(self) -> bool:
        """Whether the margin is > 0 at every evaluated (non-NaN) sample (False if none was)."""
        m = self.margin[np.isfinite(self.margin)]
        return bool(m.size and np.all(m > 0))

    @property
    def n_failing(self) -> int:
        """Number of samples where the margin is <= 0."""
        return int(np.count_nonzero(self.margin <= 0))

    @property
    def first_failure(self) -> float | None:
        """Time of the first sample where the margin is <= 0, or None."""
        bad = np.flatnonzero(self.margin <= 0)
        return float(self.t[bad[0]]) if bad.size else None

    @property
    def worst(self) -> float:
        """Smallest margin over the evaluated samples (NaN if none was evaluated)."""
        return float(np.nanmin(self.margin)) if np.isfinite(self.margin).any() else float("nan")

    @property
    def worst_time(self) -> float:
        return float(self.t[np.nanargmin(self.margin)]) if np.isfinite(self.margin).any() else float("nan")


@dataclass(frozen=True)
class StabilityReport:
    """The conditions of the theorem, Eq. (15), at every sample of a trajectory.

    Attributes
    ----------
    t, qd_m, qdd_m : (N,) arrays
    conditions : tuple of Condition
        C1 .. C5 and the sharp margin (see the module docstring for the forms).
    reading : str
        ``"derived"`` or ``"printed"``.
    lam_min_Kp, lam_min_Kd : float
        lambda_min of sym(Kps_bar), sym(Kds_bar).
    lam_max_M : (N,) array
        lambda_max(M_ss).
    A_bound : (N,) array
        The bound of the cross term used in C4, C5: ||A||_2 (derived) or
        lambda_max(sym A) (printed).
    c3_gain, c3_motion : (N,) arrays
        The two inequalities of C3: lambda_min(sym Kp) - qd_m^2 lambda_max(M_ss)
        and qd_m^2 lambda_max(M_ss).
    gains : TheoremGains
    notes : tuple of str
    """

    t: np.ndarray
    qd_m: np.ndarray
    qdd_m: np.ndarray
    conditions: tuple
    reading: str
    lam_min_Kp: float
    lam_min_Kd: float
    lam_max_M: np.ndarray
    A_bound: np.ndarray
    c3_gain: np.ndarray
    c3_motion: np.ndarray
    gains: TheoremGains = field(repr=False)
    notes: tuple = ()

    def __getitem__(self, key) -> Condition:
        for c in self.conditions:
            if c.key == key:
                return c
        raise KeyError(f"no condition {key!r}; conditions: {', '.join(c.key for c in self.conditions)}")

    @property
    def rho_e(self) -> np.ndarray:
        """Margin of condition 4, rho_e of Eq. (39)."""
        return self["C4"].margin

    @property
    def rho_de(self) -> np.ndarray:
        """Margin of condition 5, rho_e' of Eq. (39)."""
        return self["C5"].margin

    @property
    def holds(self) -> dict:
        """{key: bool} for C1 .. C5 and the sharp margin."""
        return {c.key: c.holds for c in self.conditions}

    @property
    def first_failure(self) -> dict:
        """{key: time of the first failing sample, or None}."""
        return {c.key: c.first_failure for c in self.conditions}

    @property
    def worst(self) -> dict:
        """{key: (smallest margin, its time)}."""
        return {c.key: (c.worst, c.worst_time) for c in self.conditions}

    @property
    def holds_all(self) -> bool:
        """All five conditions of Eq. (15) hold at every sample."""
        return all(self[k].holds for k in CONDITIONS)

    @property
    def bound_conditions(self) -> tuple:
        """The conditions the Lyapunov argument (34)-(39) needs under this reading."""
        return ("C3", "C4", "C5") if self.reading == "derived" else CONDITIONS

    @property
    def bound_holds(self) -> bool:
        """V > 0 and the bound (34) with positive rho_e, rho_e' hold at every sample."""
        return all(self[k].holds for k in self.bound_conditions)

    # ------------------------------------------------------------ exits
    def to_frame(self):
        """A pandas DataFrame, one row per sample: margins and the quantities behind them."""
        import pandas as pd

        cols = {"t": self.t, "qd_m": self.qd_m, "qdd_m": self.qdd_m}
        cols.update({f"margin_{c.key}": c.margin for c in self.conditions})
        cols.update(lam_max_M=self.lam_max_M, A_bound=self.A_bound, c3_gain=self.c3_gain, c3_motion=self.c3_motion)
        return pd.DataFrame(cols)

    def to_dict(self, arrays=True) -> dict:
        """JSON-ready dict: summary per condition, and (optionally) the arrays as lists."""
        out = {
            "reading": self.reading,
            "notes": list(self.notes),
            "holds_all": self.holds_all,
            "bound_holds": self.bound_holds,
            "bound_conditions": list(self.bound_conditions),
            "lam_min_Kp_sym": self.lam_min_Kp,
            "lam_min_Kd_sym": self.lam_min_Kd,
            "K": self.gains.K.tolist(),
            "conditions": [
                {"key": c.key, "statement": c.statement, "holds": c.holds, "first_failure": c.first_failure,
                 "n_failing": c.n_failing,
                 "worst": _finite_or_none(c.worst), "worst_time": _finite_or_none(c.worst_time)}
                for c in self.conditions
            ],
        }
        if arrays:
            out["samples"] = {k: _json_list(v) for k, v in self.to_frame().items()}
        return out

    def to_json(self, path=None, arrays=True) -> str:
        """JSON text of :meth:`to_dict`; written to ``path`` if given."""
        return _json_text(self.to_dict(arrays), path)

    def plot(self, title=None):
        """Figure of the margins over time, one panel per condition; failing samples shaded."""
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(len(self.conditions), 1, sharex=True, figsize=(8, 1.7 * len(self.conditions)),
                                 constrained_layout=True)
        for ax, c in zip(axes, self.conditions):
            ax.plot(self.t, c.margin, lw=1.0)
            ax.axhline(0.0, color="k", lw=0.6)
            bad = c.margin <= 0
            if bad.any():
                ax.fill_between(self.t, 0, 1, where=bad, color="tab:red", alpha=0.25,
                                transform=ax.get_xaxis_transform(), step="mid")
            ax.set_ylabel(f"{c.key}\n[N m/rad]")
            ax.set_title(c.statement, fontsize=8, loc="left")
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(title or f"Stability conditions, Eq. (15), {self.reading} reading", fontsize=10)
        return fig

    def summary_text(self) -> str:
        """A plain-text table: per condition, whether it holds, its worst margin and first failure."""
        lines = [f"Stability theorem, Eq. (15), {self.reading} reading, {len(self.t)} samples, "
                 f"t in [{self.t[0]:.4g}, {self.t[-1]:.4g}] s; margins in N m/rad",
                 f"{'cond':6} {'holds':6} {'worst margin':>14} {'at t [s]':>10} {'first fails':>12} {'failing':>8}  "
                 "form checked"]
        for c in self.conditions:
            ff = "-" if c.first_failure is None else f"{c.first_failure:.4g}"
            lines.append(f"{c.key:6} {'yes' if c.holds else 'NO':6} {c.worst:14.6g} {c.worst_time:10.4g} {ff:>12} "
                         f"{c.n_failing:8d}  {c.statement}")
        c3 = self["C3"]
        if not c3.holds:
            which = []
            if np.nanmin(self.c3_gain) <= 0:
                which.append("lambda_min(sym Kp) > qd_m^2 lambda_max(M_ss)")
            if np.nanmin(self.c3_motion) <= 0:
                which.append("qd_m^2 lambda_max(M_ss) > 0 (the master is at rest)")
            lines.append("C3 fails in: " + "; ".join(which))
        lines.append(f"all five hold: {'yes' if self.holds_all else 'NO'}; "
                     f"the Lyapunov bound needs {', '.join(self.bound_conditions)}: "
                     f"{'yes' if self.bound_holds else 'NO'}")
        lines += list(self.notes)
        return "\n".join(lines)


def _json_text(d, path=None) -> str:
    text = json.dumps(d, indent=1)
    if path is not None:
        with open(path, "w") as fh:
            fh.write(text)
    return text


def _json_list(a):
    a = np.asarray(a, dtype=float)
    return [None if not np.isfinite(v) else float(v) for v in a.ravel()]


def _readonly(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _check_reading(reading):
    if reading not in READINGS:
        raise PdscError(f"unknown reading {reading!r} of the theorem; choose one of {', '.join(READINGS)}")


def _check_samples(t, qd_m, qdd_m, M_ss, C_ss):
    t = np.atleast_1d(np.asarray(t, dtype=float))
    N = t.shape[0]
    qd_m = np.broadcast_to(np.asarray(qd_m, dtype=float), (N,)) if np.ndim(qd_m) == 0 else np.asarray(qd_m, float)
    qdd_m = np.broadcast_to(np.asarray(qdd_m, dtype=float), (N,)) if np.ndim(qdd_m) == 0 else np.asarray(qdd_m, float)
    M_ss = np.asarray(M_ss, dtype=float)
    C_ss = np.asarray(C_ss, dtype=float)
    if M_ss.ndim == 2:
        M_ss = np.broadcast_to(M_ss, (N,) + M_ss.shape)
    if C_ss.ndim == 2:
        C_ss = np.broadcast_to(C_ss, (N,) + C_ss.shape)
    for name, arr, shape in (("qd_m", qd_m, (N,)), ("qdd_m", qdd_m, (N,))):
        if arr.shape != shape:
            raise PdscError(f"{name}: expected {N} samples (one per time of t), got shape {arr.shape}")
    if M_ss.ndim != 3 or M_ss.shape[0] != N or M_ss.shape[1] != M_ss.shape[2]:
        raise PdscError(f"M_ss: expected shape ({N}, n, n), got {M_ss.shape}")
    if C_ss.shape != M_ss.shape:
        raise PdscError(f"C_ss: expected shape {M_ss.shape} like M_ss, got {C_ss.shape}")
    return t, qd_m, qdd_m, M_ss, C_ss


def theorem_margins(t, qd_m, qdd_m, M_ss, C_ss, gains: TheoremGains, reading="derived") -> StabilityReport:
    """Evaluate the conditions of Eq. (15) at given master motion and slave-block matrices.

    Parameters
    ----------
    t : (N,) array
    qd_m, qdd_m : (N,) arrays or scalars
        Master velocity and acceleration.
    M_ss, C_ss : (N, n, n) arrays or (n, n)
        Slave blocks of the mass matrix and of the Christoffel Coriolis matrix.
    gains : TheoremGains
    reading : {"derived", "printed"}
        Form of C2, C4, C5 (module docstring). **Reading**: ``"derived"`` is
        derived here from Eqs. (26) and (28); ``"printed"`` is the paper's form.

    Returns
    -------
    StabilityReport
    """
    _check_reading(reading)
    t, qd_m, qdd_m, M_ss, C_ss = _check_samples(t, qd_m, qdd_m, M_ss, C_ss)
    if M_ss.shape[1] != gains.n:
        raise GainError(f"the gains are for {gains.n} slaves, the mass matrix block M_ss is {M_ss.shape[1]} x "
                        f"{M_ss.shape[1]}")
    Kp_s, Kd_s = _sym(gains.Kps_bar), _sym(gains.Kds_bar)
    lam_Kp = float(np.linalg.eigvalsh(Kp_s).min())
    lam_Kd = float(np.linalg.eigvalsh(Kd_s).min())
    # Samples with non-finite data (excluded by the caller, e.g. where the master is at
    # rest along a run) get NaN margins; LAPACK does not accept NaN.
    valid = (np.isfinite(qd_m) & np.isfinite(qdd_m) & np.all(np.isfinite(M_ss), axis=(1, 2))
             & np.all(np.isfinite(C_ss), axis=(1, 2)))
    a, ad, M, C = qd_m[valid], qdd_m[valid], M_ss[valid], C_ss[valid]
    a2 = a[:, None, None] ** 2
    lam_max_M_v = np.linalg.eigvalsh(M)[:, -1]
    A = _cross_matrix(gains, a, ad, M, C, reading)
    A_sym_eig = np.linalg.eigvalsh(_sym(A))
    if reading == "derived":
        A_bound_v = np.linalg.norm(A, ord=2, axis=(1, 2))
        de_block = Kd_s - a2 * M
        c5 = "lambda_min(sym Kds_bar - qd_m^2 M_ss) > 1/2 ||A||_2"
        a_text = "A = K + qd_m C_ss^T + qdd_m M_ss + skw(Kps_bar) - skw(Kds_bar)"
    else:
        A_bound_v = A_sym_eig[:, -1]
        de_block = Kd_s + (ad[:, None, None] - a2) * M
        c5 = "lambda_min(sym Kds_bar + (qdd_m - qd_m^2) M_ss) > 1/2 lambda_max(sym A)"
        a_text = "A = K + qd_m C_ss^T - qdd_m M_ss"

    def scatter(values):
        out = np.full(t.shape, np.nan)
        out[valid] = values
        return out

    lam_max_M = scatter(lam_max_M_v)
    A_bound = scatter(A_bound_v)
    c3_gain = lam_Kp - qd_m**2 * lam_max_M
    c3_motion = qd_m**2 * lam_max_M
    margins = {
        "C1": (np.full(t.shape, min(lam_Kp, lam_Kd)), "sym(Kps_bar) > 0 and sym(Kds_bar) > 0"),
        "C2": (scatter(A_sym_eig[:, 0]), f"sym(A) > 0, {a_text}"),
        "C3": (np.minimum(c3_gain, c3_motion), "lambda_min(sym Kps_bar) > qd_m^2 lambda_max(M_ss) > 0"),
        "C4": (lam_Kp - 0.5 * A_bound,
               "lambda_min(sym Kps_bar) > 1/2 " + ("||A||_2" if reading == "derived" else "lambda_max(sym A)")),
        "C5": (scatter(np.linalg.eigvalsh(de_block)[:, 0]) - 0.5 * A_bound, c5),
        SHARP: (scatter(_sharp_margin(gains, a, ad, M, C)),
                "lambda_min([[sym Kps_bar, -A/2], [-A^T/2, sym Kds_bar - qd_m^2 M_ss]]) > 0, derived A "
                "(not in the paper)"),
    }
    t = _readonly(t)
    conditions = tuple(Condition(k, s, _readonly(m), t) for k, (m, s) in margins.items())
    notes = (SYMMETRIC_PART_NOTE,
             "derived reading: C2 is reported as a condition of the theorem but the bound (34) does not need it; "
             "C1 follows from C4 and C5." if reading == "derived" else
             "printed reading: the paper's form, in which d(qd_m^2)/dq_m = 2 qdd_m is dropped; the bound with "
             "lambda_max(sym A) is not valid for a non-symmetric A.")
    return StabilityReport(t, _readonly(qd_m), _readonly(qdd_m), conditions, reading, lam_Kp, lam_Kd,
                           _readonly(lam_max_M), _readonly(A_bound), _readonly(c3_gain), _readonly(c3_motion),
                           gains, notes)


def _sharp_margin(gains, qd_m, qdd_m, M_ss, C_ss):
    A = _cross_matrix(gains, qd_m, qdd_m, M_ss, C_ss, "derived")
    N = qd_m[:, None, None] ** 2 * M_ss
    Kp_s = np.broadcast_to(_sym(gains.Kps_bar), A.shape)
    Q = np.block([[Kp_s, -0.5 * A], [-0.5 * np.swapaxes(A, -1, -2), _sym(gains.Kds_bar) - N]])
    return np.linalg.eigvalsh(Q)[:, 0]


# ------------------------------------------------------------------ along a trajectory
@dataclass(frozen=True)
class TheoremSamples:
    """What the theorem needs at each sample: master motion and the slave blocks M_ss, C_ss.

    Attributes
    ----------
    t, qd_m, qdd_m : (N,) arrays
    M_ss, C_ss : (N, n, n) arrays
    """

    t: np.ndarray
    qd_m: np.ndarray
    qdd_m: np.ndarray
    M_ss: np.ndarray
    C_ss: np.ndarray

    @classmethod
    def from_robot(cls, robot, t, theta, theta_dot, qdd_m, qd_m=None) -> "TheoremSamples":
        """M_ss and C_ss of ``robot`` at the given states (desired or actual).

        Parameters
        ----------
        t : (N,) array
        theta, theta_dot : (N, nv) arrays
            Joint angles and velocities. For the desired trajectory the slaves'
            velocities are ``qd_m q_sd'`` (Eq. 3), the desired joint velocities.
        qdd_m : (N,) array
            Master acceleration.
        qd_m : (N,) array, optional
            Master velocity; default ``theta_dot[:, robot.master]``. If given it must
            agree with that column.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        theta = np.asarray(theta, dtype=float)
        theta_dot = np.asarray(theta_dot, dtype=float)
        N, nv = t.shape[0], robot.nv
        for name, arr in (("theta", theta), ("theta_dot", theta_dot)):
            if arr.shape != (N, nv):
                raise PdscError(f"{name}: expected shape ({N}, {nv}) (samples x joints of {robot.name}), "
                                f"got {arr.shape}")
        master_column = theta_dot[:, robot.master]
        if qd_m is None:
            qd_m = master_column
        else:
            qd_m = np.asarray(qd_m, dtype=float)
            if qd_m.shape != (N,):
                raise PdscError(f"qd_m: expected {N} samples, got shape {qd_m.shape}")
            gap = np.abs(qd_m - master_column)
            if np.any(gap > 1e-9 * (1.0 + np.abs(master_column))):
                i = int(np.argmax(gap))
                raise PdscError(f"qd_m disagrees with theta_dot[:, master] at t = {t[i]:.6g} s: "
                                f"{qd_m[i]:.9g} vs {master_column[i]:.9g} rad/s")
        qdd_m = np.asarray(qdd_m, dtype=float)
        if qdd_m.shape != (N,):
            raise PdscError(f"qdd_m: expected {N} samples, got shape {qdd_m.shape}")
        M, C = stacked_terms(robot, theta, theta_dot)
        ss = np.ix_(robot.slaves, robot.slaves)
        return cls(t, np.array(qd_m, float), qdd_m, M[:, ss[0], ss[1]], C[:, ss[0], ss[1]])

    def check(self, gains: TheoremGains, reading="derived") -> StabilityReport:
        return theorem_margins(self.t, self.qd_m, self.qdd_m, self.M_ss, self.C_ss, gains, reading)

    def suggest_K(self, gains: TheoremGains, reading="derived", k_range=(1e-3, 1e7), n_grid=101) -> "KSuggestion":
        """See :func:`suggest_K`."""
        return _suggest_K(self, gains, reading, k_range, n_grid)


def check_stability(robot, t, theta, theta_dot, qdd_m, Kps, Kds, B, K, *, qd_m=None,
                    reading="derived") -> StabilityReport:
    """Evaluate every condition of the theorem, Eq. (15), along a desired trajectory.

    Parameters
    ----------
    robot : pdsc.robot.Robot
    t : (N,) array
    theta, theta_dot : (N, nv) arrays
        Desired joint angles and velocities (C_ss is taken at the desired state,
        ``qd_s = qd_m q_sd'``).
    qdd_m : (N,) array
        Desired master acceleration.
    Kps, Kds, B : scalar, (n,) diagonal or (n, n)
        Slave gains (n = robot.n_slaves).
    K : scalar, (n,) diagonal or (n, n) symmetric > 0
        The constant K of Eq. (28), chosen by the user (see :func:`suggest_K`).
    qd_m : (N,) array, optional
        Desired master velocity; default ``theta_dot[:, robot.master]``.
    reading : {"derived", "printed"}
        Form of conditions 2, 4, 5 (module docstring).

    Returns
    -------
    StabilityReport
    """
    gains = TheoremGains.from_values(Kps, Kds, B, K, robot.n_slaves)
    return TheoremSamples.from_robot(robot, t, theta, theta_dot, qdd_m, qd_m).check(gains, reading)


# ------------------------------------------------------------------ choosing K
@dataclass(frozen=True)
class KSuggestion:
    """The best K = k I for given gains along a trajectory.

    Attributes
    ----------
    k : float
        The best scale found (K = k I).
    margin : float
        The smallest margin of C2, C4, C5 over the samples at that k (the
        objective), in N m/rad.
    feasible : bool
        Whether all five conditions hold at every sample with K = k I.
    reason : str
        Why no K works (empty when feasible).
    report : StabilityReport
        The conditions at the suggested K.
    k_grid, objective : arrays
        The scanned scales and the objective on them, evaluated on the critical
        samples of the search (see :func:`suggest_K`): equal to the objective over
        all samples near the optimum, an upper bound of it elsewhere.
    """

    k: float
    margin: float
    feasible: bool
    reason: str
    report: StabilityReport = field(repr=False)
    k_grid: np.ndarray = field(repr=False)
    objective: np.ndarray = field(repr=False)

    @property
    def K(self) -> np.ndarray:
        return self.k * np.eye(self.report.gains.n)


K_DEPENDENT = ("C2", "C4", "C5")


def _maximise_margin(samples, gains, reading, grid):
    """The grid's best k, refined by a bounded scalar search; with the objective on the grid."""
    from scipy.optimize import minimize_scalar

    n = gains.n

    def objective(k):
        rep = samples.check(gains.with_K(k * np.eye(n)), reading)
        return min(np.nanmin(rep[c].margin) for c in K_DEPENDENT)

    values = np.array([objective(k) for k in grid])
    i = int(np.argmax(values))
    # Each K-dependent margin is concave in k (lambda_min of an affine matrix, minus a
    # norm of one), so their minimum over samples is unimodal: a bracketed scalar search
    # around the best grid point finds the maximum over K = k I.
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    k_best, best = grid[i], values[i]
    if b > a:
        res = minimize_scalar(lambda k: -objective(k), bounds=(a, b), method="bounded",
                              options={"xatol": 1e-10 * b})
        if -res.fun > best:
            k_best, best = float(res.x), float(-res.fun)
    return k_best, best, values


def _limiting_samples(report):
    """Indices of the samples at which each K-dependent margin of ``report`` is smallest."""
    return {int(np.nanargmin(report[c].margin)) for c in K_DEPENDENT if np.isfinite(report[c].margin).any()}


def _suggest_K(samples, gains, reading, k_range, n_grid):
    """See :func:`suggest_K`.

    The objective (the smallest K-dependent margin over the samples) is scanned and
    refined on a small set of critical samples, grown until the maximiser over them
    is one over all samples (cutting planes): the objective over a subset is at
    least the objective over all samples at every k, so a maximiser of the former at
    which both agree maximises the latter. Each round costs one evaluation on all
    samples, whatever the number of candidate k; the active samples at the optimum
    are few, and a round or two suffices.
    """
    lo, hi = map(float, k_range)
    if not 0 < lo < hi:
        raise GainError(f"k_range must satisfy 0 < low < high, got {k_range!r}")
    n = gains.n
    grid = np.geomspace(lo, hi, int(n_grid))
    report = samples.check(gains.with_K(np.sqrt(lo * hi) * np.eye(n)), reading)
    critical = _limiting_samples(report) or set(range(len(samples.t)))
    while True:
        sel = np.array(sorted(critical))
        subset = TheoremSamples(samples.t[sel], samples.qd_m[sel], samples.qdd_m[sel], samples.M_ss[sel],
                                samples.C_ss[sel])
        k_best, best, values = _maximise_margin(subset, gains, reading, grid)
        report = samples.check(gains.with_K(k_best * np.eye(n)), reading)
        missing = _limiting_samples(report) - critical
        full = min(report[c].worst for c in K_DEPENDENT)
        if not missing or full >= best:
            break
        critical |= missing
    best = full
    reasons = []
    for c in ("C1", "C3"):
        cond = report[c]
        if not cond.holds:
            reasons.append(f"{c} ({cond.statement}) does not depend on K and fails, first at "
                           f"t = {cond.first_failure:.6g} s (worst margin {cond.worst:.6g} "
                           f"at t = {cond.worst_time:.6g} s)")
    if best <= 0:
        limiting = min(K_DEPENDENT, key=lambda c: report[c].worst)
        cond = report[limiting]
        reasons.append(f"no K = k I with k in [{lo:.3g}, {hi:.3g}] makes C2, C4, C5 hold at every sample: the best, "
                       f"k = {k_best:.6g}, leaves {limiting} at margin {cond.worst:.6g} (t = {cond.worst_time:.6g} s)")
    return KSuggestion(float(k_best), float(best), report.holds_all, "; ".join(reasons), report,
                       _readonly(grid), _readonly(values))


def suggest_K(robot, t, theta, theta_dot, qdd_m, Kps, Kds, B, *, qd_m=None, reading="derived",
              k_range=(1e-3, 1e7), n_grid=101) -> KSuggestion:
    """The K = k I that maximises the smallest margin of conditions 2, 4 and 5.

    Conditions 1 and 3 do not depend on K; if they fail, no K helps and the
    suggestion says so. The scale k is scanned on a log grid over ``k_range``
    and refined by a bounded scalar search (the objective is concave in k), on
    a set of critical samples grown until the optimum over them is the optimum
    over all samples (cutting planes; a few evaluations on all samples,
    whatever ``n_grid``).

    Parameters
    ----------
    robot, t, theta, theta_dot, qdd_m, Kps, Kds, B, qd_m, reading :
        As in :func:`check_stability`.
    k_range : (float, float)
        Range of k scanned.
    n_grid : int
        Points of the log grid.

    Returns
    -------
    KSuggestion
    """
    gains = TheoremGains.from_values(Kps, Kds, B, 1.0, robot.n_slaves)
    samples = TheoremSamples.from_robot(robot, t, theta, theta_dot, qdd_m, qd_m)
    return _suggest_K(samples, gains, reading, k_range, n_grid)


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


# ------------------------------------------------------------------ along a run
RHO_SOURCES = ("model", "errors")


@dataclass(frozen=True)
class RunStability:
    """The Lyapunov analysis along a simulated PDSC run.

    Samples where ``|qd_m| < qd_m_min`` (the position domain is singular) are NaN.

    Attributes
    ----------
    t, q_m, qd_m, qdd_m : (N,) arrays
        Actual master motion.
    e_s, de_s, dde_s : (N, n) arrays
        Tracking error (8) and its first and second relative derivatives.
    rho : (N, n) array
        Lumped disturbance, from ``rho_from``.
    V : (N,) array
        Eq. (28).
    dV_dqm : (N,) array
        The identity (34) with this rho.
    dV_dqm_numeric : (N,) array
        ``(dV/dt) / qd_m`` by central differences of V in time.
    dV_dqm_bound : (N,) array
        Right-hand side of the bound (34) with the margins of ``report``.
    bound_e, bound_de : (N,) arrays
        Eq. (39) with the pointwise margins and ||rho(t)|| (a diagnostic).
    bound_e_uniform, bound_de_uniform : float
        Eq. (39) with the infimum of the margins and the supremum of ||rho|| over
        the evaluated samples: the theorem's ultimate bounds.
    report : StabilityReport
        The conditions at the actual states.
    rho_from : str
    qd_m_min : float
    """

    t: np.ndarray
    q_m: np.ndarray
    qd_m: np.ndarray
    qdd_m: np.ndarray
    e_s: np.ndarray
    de_s: np.ndarray
    dde_s: np.ndarray
    rho: np.ndarray
    V: np.ndarray
    dV_dqm: np.ndarray
    dV_dqm_numeric: np.ndarray
    dV_dqm_bound: np.ndarray
    bound_e: np.ndarray
    bound_de: np.ndarray
    bound_e_uniform: float
    bound_de_uniform: float
    report: StabilityReport = field(repr=False)
    rho_from: str = "model"
    qd_m_min: float = 1e-3

    @property
    def e_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e_s, axis=1)

    @property
    def de_norm(self) -> np.ndarray:
        return np.linalg.norm(self.de_s, axis=1)

    @property
    def rho_norm(self) -> np.ndarray:
        return np.linalg.norm(self.rho, axis=1)

    @property
    def evaluated(self) -> np.ndarray:
        """Mask of the samples where |qd_m| >= qd_m_min."""
        return np.abs(self.qd_m) >= self.qd_m_min

    @property
    def within_bounds(self) -> dict:
        """Whether the measured ||e_s||, ||e_s'|| stay within the uniform bounds (evaluated samples)."""
        m = self.evaluated
        return {"e_s": bool(np.all(self.e_norm[m] <= self.bound_e_uniform)),
                "de_s": bool(np.all(self.de_norm[m] <= self.bound_de_uniform))}

    def to_frame(self):
        """A pandas DataFrame, one row per sample."""
        import pandas as pd

        cols = {"t": self.t, "q_m": self.q_m, "qd_m": self.qd_m, "qdd_m": self.qdd_m,
                "e_norm": self.e_norm, "de_norm": self.de_norm, "rho_norm": self.rho_norm,
                "bound_e": self.bound_e, "bound_de": self.bound_de, "V": self.V, "dV_dqm": self.dV_dqm,
                "dV_dqm_numeric": self.dV_dqm_numeric, "dV_dqm_bound": self.dV_dqm_bound,
                "rho_e": self.report.rho_e, "rho_de": self.report.rho_de}
        for i in range(self.e_s.shape[1]):
            cols[f"e_s{i}"] = self.e_s[:, i]
            cols[f"de_s{i}"] = self.de_s[:, i]
            cols[f"rho{i}"] = self.rho[:, i]
        return pd.DataFrame(cols)

    def to_dict(self, arrays=True) -> dict:
        m = self.evaluated
        out = {
            "rho_from": self.rho_from,
            "qd_m_min": self.qd_m_min,
            "samples_evaluated": int(m.sum()),
            "samples_total": int(m.size),
            "bound_e_uniform": _finite_or_none(self.bound_e_uniform),
            "bound_de_uniform": _finite_or_none(self.bound_de_uniform),
            "max_e_norm": float(np.nanmax(self.e_norm[m])) if m.any() else None,
            "max_de_norm": float(np.nanmax(self.de_norm[m])) if m.any() else None,
            "max_rho_norm": float(np.nanmax(self.rho_norm[m])) if m.any() else None,
            "within_bounds": self.within_bounds,
            "conditions": self.report.to_dict(arrays=False),
        }
        if arrays:
            out["samples"] = {k: _json_list(v) for k, v in self.to_frame().items()}
        return out

    def to_json(self, path=None, arrays=True) -> str:
        """JSON text of :meth:`to_dict`; written to ``path`` if given."""
        return _json_text(self.to_dict(arrays), path)

    def plot(self, title=None):
        """Measured errors beside the bounds (39), V, dV/dq_m and ||rho|| over time."""
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9), constrained_layout=True)
        for ax, norm, pw, uni, name in ((axes[0], self.e_norm, self.bound_e, self.bound_e_uniform, "||e_s|| [rad]"),
                                        (axes[1], self.de_norm, self.bound_de, self.bound_de_uniform,
                                         "||e_s'|| [-]")):
            ax.semilogy(self.t, norm, label="measured")
            ax.semilogy(self.t, pw, lw=0.8, label="Eq. (39), pointwise")
            if np.isfinite(uni):
                ax.axhline(uni, color="tab:red", lw=0.8, label="Eq. (39), uniform")
            ax.set_ylabel(name)
            ax.legend(fontsize=7)
        axes[2].plot(self.t, self.V)
        axes[2].set_ylabel("V, Eq. (28)")
        axes[3].plot(self.t, self.dV_dqm, label="dV/dq_m, Eq. (34) identity")
        axes[3].plot(self.t, self.dV_dqm_numeric, "--", lw=0.8, label="(dV/dt)/qd_m, numeric")
        axes[3].plot(self.t, self.dV_dqm_bound, lw=0.8, label="bound (34)")
        axes[3].set_ylabel("dV/dq_m")
        axes[3].legend(fontsize=7)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(title or f"Lyapunov analysis along the run (rho from {self.rho_from})", fontsize=10)
        return fig

    def summary_text(self) -> str:
        d = self.to_dict(arrays=False)

        def f(v):
            return "inf" if v is None else f"{v:.4g}"

        lines = [self.report.summary_text(),
                 f"rho from {self.rho_from}; {d['samples_evaluated']} of {d['samples_total']} samples evaluated "
                 f"(|qd_m| >= {self.qd_m_min:g} rad/s)",
                 f"max ||rho|| = {f(d['max_rho_norm'])} N m",
                 f"||e_s||:  measured max {f(d['max_e_norm'])} rad, Eq. (39) uniform bound {f(d['bound_e_uniform'])}",
                 f"||e_s'||: measured max {f(d['max_de_norm'])}, Eq. (39) uniform bound {f(d['bound_de_uniform'])}"]
        return "\n".join(lines)


def _finite_or_none(v):
    return float(v) if np.isfinite(v) else None


def analyse_run(robot, t, theta, theta_dot, theta_ddot, q_sd, dq_sd, ddq_sd, Kps, Kds, B, K, *,
                friction_s=None, rho_from="model", reading="derived", qd_m_min=1e-3) -> RunStability:
    """V, dV/dq_m, rho and the bounds of Eq. (39) along a logged PDSC run.

    Parameters
    ----------
    robot : pdsc.robot.Robot
    t : (N,) array
    theta, theta_dot, theta_ddot : (N, nv) arrays
        Actual joint angles, velocities and accelerations. ``theta_ddot`` may be
        None: it is then taken by central differences of ``theta_dot`` in time
        (less accurate than the accelerations of the plant's right-hand side).
    q_sd, dq_sd, ddq_sd : (N, n) arrays
        Desired slave angles and their first and second relative derivatives,
        evaluated at the measured master angle (what the controller looks up).
    Kps, Kds, B, K :
        As in :func:`check_stability`.
    friction_s : (N, n) array or 0
        Slave friction torques F_s at the actual velocities; required for
        ``rho_from="model"`` (pass 0 for a frictionless plant).
    rho_from : {"model", "errors"}
        ``"model"``: rho by its definition (27) (independent of the control law);
        ``"errors"``: the left-hand side of (26) from e_s, e_s', e_s'' (equal to it
        only where the applied law is exactly (12)). **Reading**: the run is
        analysed with the true relative derivatives ``qd_s / qd_m``, not the
        regularised ones of the controller.
    reading : {"derived", "printed"}
        Form of conditions 2, 4, 5 and hence of the margins in Eq. (39).
    qd_m_min : float
        Samples with ``|qd_m| < qd_m_min`` (rad/s) are excluded (NaN): there the
        relative derivatives are singular.

    Returns
    -------
    RunStability
    """
    if rho_from not in RHO_SOURCES:
        raise PdscError(f"unknown rho_from {rho_from!r}; choose one of {', '.join(RHO_SOURCES)}")
    if rho_from == "model" and friction_s is None:
        raise PdscError("rho_from='model' needs the slaves' friction torques friction_s "
                        "(pass 0 for a frictionless plant)")
    _check_reading(reading)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    N, nv, n = t.shape[0], robot.nv, robot.n_slaves
    theta = np.asarray(theta, dtype=float)
    theta_dot = np.asarray(theta_dot, dtype=float)
    if theta_ddot is None:
        theta_ddot = np.gradient(theta_dot, t, axis=0)
    theta_ddot = np.asarray(theta_ddot, dtype=float)
    for name, arr in (("theta", theta), ("theta_dot", theta_dot), ("theta_ddot", theta_ddot)):
        if arr.shape != (N, nv):
            raise PdscError(f"{name}: expected shape ({N}, {nv}) (samples x joints of {robot.name}), got {arr.shape}")
    desired = []
    for name, arr in (("q_sd", q_sd), ("dq_sd", dq_sd), ("ddq_sd", ddq_sd)):
        arr = np.asarray(arr, dtype=float)
        if arr.shape != (N, n):
            raise PdscError(f"{name}: expected shape ({N}, {n}) (samples x slaves), got {arr.shape}")
        desired.append(arr)
    q_sd, dq_sd, ddq_sd = desired
    gains = TheoremGains.from_values(Kps, Kds, B, K, n)
    m, s = robot.master, robot.slaves
    qd_m, qdd_m = theta_dot[:, m], theta_ddot[:, m]
    ok = np.abs(qd_m) >= qd_m_min

    M_ss = np.full((N, n, n), np.nan)
    C_ss = np.full((N, n, n), np.nan)
    M_sm = np.full((N, n), np.nan)
    C_sm = np.full((N, n), np.nan)
    G_s = np.full((N, n), np.nan)
    M, C, G = stacked_terms(robot, theta[ok], theta_dot[ok], gravity_too=True)
    ss = np.ix_(s, s)
    M_ss[ok], C_ss[ok] = M[:, ss[0], ss[1]], C[:, ss[0], ss[1]]
    M_sm[ok], C_sm[ok], G_s[ok] = M[:, s, m], C[:, s, m], G[:, s]

    nan = np.where(ok, 1.0, np.nan)[:, None]
    safe_qd = np.where(ok, qd_m, 1.0)
    dq_s, ddq_s = to_relative(safe_qd[:, None], qdd_m[:, None], theta_dot[:, s], theta_ddot[:, s])
    e = (q_sd - theta[:, s]) * nan
    de = (dq_sd - dq_s) * nan
    dde = (ddq_sd - ddq_s) * nan
    if rho_from == "model":
        F_s = np.broadcast_to(np.asarray(friction_s, dtype=float), (N, n))
        rho = disturbance_from_model(qd_m, qdd_m, M_ss, C_ss, M_sm, C_sm, G_s, F_s, dq_sd, ddq_sd)
    else:
        rho = disturbance_from_errors(e, de, dde, qd_m, qdd_m, M_ss, C_ss, gains)

    report = theorem_margins(t, qd_m, qdd_m, M_ss, C_ss, gains, reading)
    V = lyapunov(e, de, qd_m, M_ss, gains)
    dV = lyapunov_derivative(e, de, rho, qd_m, qdd_m, M_ss, C_ss, gains)
    dV_numeric = np.gradient(V, t) / safe_qd * nan[:, 0]
    e_norm, de_norm, rho_norm = (np.linalg.norm(x, axis=1) for x in (e, de, rho))
    bound = lyapunov_derivative_bound(e_norm, de_norm, rho_norm, report.rho_e, report.rho_de)
    bound_e, bound_de = ultimate_bounds(report.rho_e, report.rho_de, rho_norm)
    if ok.any():
        bu_e, bu_de = ultimate_bounds(np.nanmin(report.rho_e), np.nanmin(report.rho_de), np.nanmax(rho_norm))
    else:
        bu_e = bu_de = np.inf
    bound_e = np.where(ok, bound_e, np.nan)
    bound_de = np.where(ok, bound_de, np.nan)
    return RunStability(_readonly(t), _readonly(theta[:, m]), _readonly(qd_m), _readonly(qdd_m), _readonly(e),
                        _readonly(de), _readonly(dde), _readonly(rho), _readonly(V), _readonly(dV),
                        _readonly(dV_numeric), _readonly(bound), _readonly(bound_e), _readonly(bound_de),
                        float(bu_e), float(bu_de), report, rho_from, float(qd_m_min))


# ------------------------------------------------------------------ on the study's objects
def conditions_along(trajectory, gains, K="auto", reading="derived", rate=1000.0):
    """The theorem's conditions along a :class:`~pdsc.trajectory.JointTrajectory`.

    Parameters
    ----------
    trajectory : JointTrajectory
        The desired motion, sampled at ``rate`` Hz.
    gains : pdsc.controllers.Gains
        Full-arm gains; the slave entries give Kps, Kds, B.
    K : float or "auto"
        K = K I, or the K = k I that :func:`suggest_K` picks.

    Returns
    -------
    report : StabilityReport
    k : float
    suggestion : KSuggestion or None
    """
    robot = trajectory.robot
    gains.check_size(robot.nv)
    s = robot.slaves
    t = np.arange(0.0, trajectory.duration + 0.5 / rate, 1.0 / rate)
    t[-1] = min(t[-1], trajectory.duration)
    theta, theta_dot, theta_ddot = trajectory.sample(t)
    samples = TheoremSamples.from_robot(robot, t, theta, theta_dot, theta_ddot[:, robot.master])
    theorem_gains = TheoremGains.from_values(np.take(gains.Kp, s), np.take(gains.Kd, s), np.take(gains.B, s), 1.0,
                                             robot.n_slaves)
    if K == "auto":
        suggestion = samples.suggest_K(theorem_gains, reading)
        return suggestion.report, suggestion.k, suggestion
    return samples.check(theorem_gains.with_K(K), reading), float(K), None


def analyse_simulation(sim, trajectory, reference, gains, friction, K, reading="derived", qd_m_min=0.1):
    """:func:`analyse_run` on a logged :class:`~pdsc.simulation.SimulationResult` of PDSC.

    Accelerations are the plant's own (ABA at the logged torques and friction),
    the desired slave values are looked up at the measured master angle, and
    samples with ``|qd_m| < qd_m_min`` (rad/s) are excluded: near the master's
    stops the position domain is singular and the applied law is the regularised
    one, not Eq. (12) (see :class:`pdsc.controllers.MasterRateFloor`).
    """
    import pinocchio as pin

    robot = trajectory.robot
    s = robot.slaves
    F = friction.torque(sim.theta_dot)
    data = robot.model.createData()
    theta_ddot = np.array([pin.aba(robot.model, data, robot.configuration(th), v, tau - f)
                           for th, v, tau, f in zip(sim.theta, sim.theta_dot, sim.tau, F)])
    q_sd, dq_sd, ddq_sd, _ = reference.sample(sim.t, sim.theta[:, robot.master])
    return analyse_run(robot, sim.t, sim.theta, sim.theta_dot, theta_ddot, q_sd, dq_sd, ddq_sd,
                       np.take(gains.Kp, s), np.take(gains.Kd, s), np.take(gains.B, s), K,
                       friction_s=F[:, s], reading=reading, qd_m_min=qd_m_min)
