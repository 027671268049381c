"""The conditions of the theorem, Eq. (15), at given samples, and their report (:mod:`pdsc.control.stability`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pdsc.errors import GainError, PdscError
from pdsc.control.stability._common import (CONDITIONS, SHARP, SYMMETRIC_PART_NOTE, _check_reading, _finite_or_none, _json_list,
                      _json_text, _readonly, _skw, _sym)
from pdsc.control.stability.gains import TheoremGains

__all__ = ["Condition", "StabilityReport", "theorem_margins", "k_dependent_objective"]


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
        derived here from Eqs. (26) and (28); ``"printed"`` is the paper's form
        (``docs/readings.md#stability-theorem``).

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


def k_dependent_objective(t, qd_m, qdd_m, M_ss, C_ss, gains: TheoremGains, ks, reading="derived",
                          chunk=20000) -> np.ndarray:
    """For each k of ``ks``: the smallest margin of C2, C4 and C5 over the samples with K = k I.

    The numbers of ``min(nanmin(theorem_margins(..., gains.with_K(k I), reading)[c].margin)
    for c in ("C2", "C4", "C5"))`` (the same operations in the same order, so the same
    floating-point results), for every k at once: what the search for K
    (:func:`pdsc.control.stability.suggest_K`) scans. NaN where no sample is valid. ``chunk``
    bounds the matrices stacked at once (number of k times samples).
    """
    _check_reading(reading)
    t, qd_m, qdd_m, M_ss, C_ss = _check_samples(t, qd_m, qdd_m, M_ss, C_ss)
    ks = np.atleast_1d(np.asarray(ks, dtype=float))
    valid = (np.isfinite(qd_m) & np.isfinite(qdd_m) & np.all(np.isfinite(M_ss), axis=(1, 2))
             & np.all(np.isfinite(C_ss), axis=(1, 2)))
    out = np.full(ks.shape, np.nan)
    if not valid.any():
        return out
    n = gains.n
    Kp_s, Kd_s = _sym(gains.Kps_bar), _sym(gains.Kds_bar)
    lam_Kp = float(np.linalg.eigvalsh(Kp_s).min())
    a, ad, M, C = qd_m[valid], qdd_m[valid], M_ss[valid], C_ss[valid]
    a2 = a[:, None, None] ** 2
    de_block = Kd_s - a2 * M if reading == "derived" else Kd_s + (ad[:, None, None] - a2) * M
    de_min = np.linalg.eigvalsh(de_block)[:, 0]
    CT = np.swapaxes(C, -1, -2)
    a3, ad3 = a[:, None, None], ad[:, None, None]
    step = max(1, chunk // len(a))
    for lo in range(0, len(ks), step):
        K = ks[lo:lo + step, None, None, None] * np.eye(n)
        # As in _cross_matrix, term by term from the left.
        if reading == "derived":
            A = K + a3 * CT + ad3 * M + _skw(gains.Kps_bar) - _skw(gains.Kds_bar)
        else:
            A = K + a3 * CT - ad3 * M
        A = A.reshape(-1, n, n)
        eig = np.linalg.eigvalsh(_sym(A))
        bound = np.linalg.norm(A, ord=2, axis=(1, 2)) if reading == "derived" else eig[:, -1]
        eig, bound = eig.reshape(-1, len(a), n), bound.reshape(-1, len(a))
        out[lo:lo + step] = np.minimum(np.minimum(eig[:, :, 0].min(axis=1), (lam_Kp - 0.5 * bound).min(axis=1)),
                                       (de_min - 0.5 * bound).min(axis=1))
    return out


def _sharp_margin(gains, qd_m, qdd_m, M_ss, C_ss):
    A = _cross_matrix(gains, qd_m, qdd_m, M_ss, C_ss, "derived")
    N = qd_m[:, None, None] ** 2 * M_ss
    Kp_s = np.broadcast_to(_sym(gains.Kps_bar), A.shape)
    Q = np.block([[Kp_s, -0.5 * A], [-0.5 * np.swapaxes(A, -1, -2), _sym(gains.Kds_bar) - N]])
    return np.linalg.eigvalsh(Q)[:, 0]
