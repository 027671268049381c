"""Properties P1-P3 of the joint-space dynamics, checked by sampling.

The stability argument of Ouyang & Pano rests on three properties of Eq. (6)
with C in the Christoffel form, for the full matrices and for the slave blocks:

- P1: M is symmetric positive definite; so is M_ss.
- P2: dM/dt - 2C is skew-symmetric; so is dM_ss/dt - 2C_ss.
- P3: dM/dt = C + C^T; dM_ss/dt = C_ss + C_ss^T.

:func:`check_properties` samples states and measures each of them. dM/dt is
computed independently of C (never as C + C^T): from Pinocchio's RNEA
derivatives or by central differences of M along the motion (see
:func:`mass_matrix_derivative`). C is a parameter, so that a factorisation other
than the Christoffel one can be checked and seen to fail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pdsc.model import dynamics

__all__ = [
    "DMDT_METHODS",
    "DEFAULT_FD_STEP",
    "DEFAULT_TOL",
    "mass_matrix_derivative",
    "rnea_mass_matrix",
    "PropertyResult",
    "PropertyReport",
    "check_properties",
]

#: dM/dt methods of :func:`mass_matrix_derivative`.
DMDT_METHODS = ("rnea", "central")

#: Displacement (rad) of the fastest joint over one central-difference step; near the
#: optimum (3 eps)^(1/3) ~ 1e-5 of a second-order difference in double precision.
DEFAULT_FD_STEP = 1e-5

#: Default tolerance on the relative errors, per dM/dt method. Worst relative errors
#: measured over 200 samples on every arm of the registry: 4e-14 with the RNEA
#: derivatives (round-off) and 4e-10 with central differences (truncation and round-off);
#: a non-Christoffel C gives errors of order 0.1-1.
DEFAULT_TOL = {"rnea": 1e-10, "central": 1e-8}


def mass_matrix_derivative(robot, theta, theta_dot, method="rnea", fd_step=DEFAULT_FD_STEP,
                           mass_matrix=dynamics.mass_matrix):
    """dM/dt along the motion, computed without C.

    Parameters
    ----------
    robot : Robot
    theta, theta_dot : (nv,) arrays
        Joint angles and velocities.
    method : {"rnea", "central"}
        ``"rnea"``: exact up to round-off. RNEA at zero velocity is
        ``tau(q, 0, a) = M(q) a + G(q)``, so its configuration derivative is
        ``dtau/dq(q, 0, a) = d(M a)/dq + dG/dq``; with ``a = e_j`` and the gravity
        part ``dtau/dq(q, 0, 0)`` removed, contracting with ``theta_dot`` gives
        column j of ``dM/dt = sum_k dM/dq_k qd_k`` (nv + 1 calls of
        ``computeRNEADerivatives``; the derivative is in the tangent space, so this
        holds for continuous joints too).
        ``"central"``: ``(M(q (+) h qd) - M(q (-) h qd)) / (2 h)``, ``(+)`` being
        ``pin.integrate``. ``h = fd_step / max|qd|`` so that the fastest joint moves
        ``fd_step`` rad; the truncation error ``h^2/6 d^3M/dt^3`` is then about
        ``fd_step^2/6 ~ 2e-11`` and the round-off ``eps/fd_step ~ 2e-11``, both
        relative to ``max|M| max|qd|``, times the size of the derivatives of M
        in units of M (measured: at most 4e-10 on the registry's arms).
    fd_step : float
        Central differences only: the displacement (rad) of the fastest joint.
    mass_matrix : callable(robot, theta) -> (nv, nv) array
        Central differences only: the M that is differentiated.

    Returns
    -------
    (nv, nv) array
    """
    theta = np.asarray(theta, dtype=float)
    theta_dot = np.asarray(theta_dot, dtype=float)
    model, data = robot.model, robot.data
    q = robot.configuration(theta)
    if method == "rnea":
        zero = np.zeros(robot.nv)
        dG_dq = pin.computeRNEADerivatives(model, data, q, zero, zero)[0].copy()
        dMdt = np.empty((robot.nv, robot.nv))
        for j in range(robot.nv):
            a = np.zeros(robot.nv)
            a[j] = 1.0
            dtau_dq = pin.computeRNEADerivatives(model, data, q, zero, a)[0]
            dMdt[:, j] = (dtau_dq - dG_dq) @ theta_dot
        return dMdt
    if method == "central":
        speed = np.max(np.abs(theta_dot)) if theta_dot.size else 0.0
        if speed == 0.0:
            return np.zeros((robot.nv, robot.nv))
        h = fd_step / speed
        plus = robot.angles(pin.integrate(model, q, h * theta_dot))
        minus = robot.angles(pin.integrate(model, q, -h * theta_dot))
        return (mass_matrix(robot, plus) - mass_matrix(robot, minus)) / (2.0 * h)
    raise ValueError(f"unknown dM/dt method {method!r}; choose one of {', '.join(DMDT_METHODS)}")


def rnea_mass_matrix(robot, theta):
    """M built column by column from RNEA, ``M e_j = RNEA(q, 0, e_j) - G(q)``.

    Unlike the CRBA matrix of :func:`pdsc.model.dynamics.mass_matrix` (CRBA computes one
    triangle, the other is its mirror image), this matrix is not symmetric by
    construction, so its agreement with M checks the symmetry of the mechanics.
    """
    q = robot.configuration(theta)
    zero = np.zeros(robot.nv)
    G = pin.rnea(robot.model, robot.data, q, zero, zero).copy()
    M = np.empty((robot.nv, robot.nv))
    for j in range(robot.nv):
        a = np.zeros(robot.nv)
        a[j] = 1.0
        M[:, j] = pin.rnea(robot.model, robot.data, q, zero, a) - G
    return M


@dataclass(frozen=True)
class PropertyResult:
    """One measured quantity of one property on one block, at every sample.

    Attributes
    ----------
    prop : str
        ``"P1"``, ``"P2"`` or ``"P3"``.
    quantity : str
        ``"symmetry"`` (max|M - M^T|), ``"rnea"`` (max|M - M_RNEA|, see
        :func:`rnea_mass_matrix`), ``"min_eigenvalue"`` (of the symmetric part
        of M), ``"skew"`` (P2: max|(dM/dt - 2C) + (dM/dt - 2C)^T|) or
        ``"identity"`` (P3: max|dM/dt - C - C^T|).
    block : str
        ``"full"`` or ``"slave"`` (the M_ss, C_ss block).
    absolute : (n_samples,) array
        The quantity (kg m^2 for P1, kg m^2/s for P2 and P3).
    relative : (n_samples,) array
        ``absolute`` divided by max|M| (P1) or by max|M| max|theta_dot| (P2, P3),
        the natural size of M and of C and dM/dt, of the full matrix at the sample.
    criterion : str
        ``"<="`` (passes if every relative value is at most ``tol``) or ``">"``
        (the smallest eigenvalue: passes if every relative value exceeds ``tol``).
    tol : float
    """

    prop: str
    quantity: str
    block: str
    absolute: np.ndarray
    relative: np.ndarray
    criterion: str
    tol: float

    @property
    def worst_index(self) -> int:
        """The sample with the worst relative value."""
        return int(np.argmax(self.relative) if self.criterion == "<=" else np.argmin(self.relative))

    @property
    def worst_absolute(self) -> float:
        return float(self.absolute[self.worst_index])

    @property
    def worst_relative(self) -> float:
        return float(self.relative[self.worst_index])

    @property
    def passed(self) -> bool:
        if self.criterion == "<=":
            return bool(np.all(self.relative <= self.tol))
        return bool(np.all(self.relative > self.tol))

    def to_dict(self) -> dict:
        return {
            "property": self.prop, "quantity": self.quantity, "block": self.block,
            "criterion": f"relative {self.criterion} {self.tol:g}", "passed": self.passed,
            "worst_sample": self.worst_index, "worst_absolute": self.worst_absolute,
            "worst_relative": self.worst_relative,
            "absolute": self.absolute.tolist(), "relative": self.relative.tolist(),
        }


_LABELS = {
    "symmetry": "max|M - M^T|",
    "rnea": "max|M - M_RNEA|",
    "min_eigenvalue": "min eig M",
    "skew": "max|(dM/dt-2C) + (dM/dt-2C)^T|",
    "identity": "max|dM/dt - C - C^T|",
}


@dataclass(frozen=True)
class PropertyReport:
    """Outcome of :func:`check_properties`.

    Attributes
    ----------
    robot, source : str
        The robot's name and where it was loaded from.
    joint_names : tuple of str
    master : int
    slaves : tuple of int
    seed : int or None
        Seed of the sampling.
    theta, theta_dot : (n_samples, nv) arrays
        The sampled states.
    speed : float
        theta_dot was sampled uniformly in [-speed, speed] rad/s per joint.
    dmdt_method : str
        How dM/dt was computed (see :func:`mass_matrix_derivative`).
    fd_step : float
    coriolis : str
        The C that was checked (qualified name of the function).
    tol : float
    results : tuple of PropertyResult
    """

    robot: str
    source: str
    joint_names: tuple
    master: int
    slaves: tuple
    seed: int | None
    theta: np.ndarray
    theta_dot: np.ndarray
    speed: float
    dmdt_method: str
    fd_step: float
    coriolis: str
    tol: float
    results: tuple

    @property
    def n_samples(self) -> int:
        return len(self.theta)

    @property
    def passed(self) -> bool:
        """True if every property holds within the tolerance on every block."""
        return all(r.passed for r in self.results)

    @property
    def failures(self) -> tuple:
        return tuple(r for r in self.results if not r.passed)

    def result(self, quantity, block="full") -> PropertyResult:
        """The result of one quantity (see :class:`PropertyResult`) on one block."""
        for r in self.results:
            if r.quantity == quantity and r.block == block:
                return r
        raise KeyError(f"no result for quantity {quantity!r} on block {block!r}")

    def to_dict(self) -> dict:
        """A JSON-serialisable form, with every sample."""
        return {
            "robot": self.robot, "source": self.source, "joint_names": list(self.joint_names),
            "master": self.master, "slaves": list(self.slaves), "n_samples": self.n_samples, "seed": self.seed,
            "speed": self.speed, "dmdt_method": self.dmdt_method, "fd_step": self.fd_step,
            "coriolis": self.coriolis, "tol": self.tol, "passed": self.passed,
            "results": [r.to_dict() for r in self.results],
            "samples": {"theta": self.theta.tolist(), "theta_dot": self.theta_dot.tolist()},
        }

    def __repr__(self):
        return self.to_text()

    def _repr_html_(self):
        import html
        return f"<pre>{html.escape(self.to_text())}</pre>"

    def to_text(self) -> str:
        """A human-readable table of the worst case of each quantity."""
        names = self.joint_names
        dmdt = ("RNEA derivatives" if self.dmdt_method == "rnea"
                else f"central differences of M, step {self.fd_step:g} rad")
        lines = [
            f"Properties P1-P3 of {self.robot} ({self.source})",
            f"{len(names)} joints; master {names[self.master]} (index {self.master}); "
            f"slaves {', '.join(names[i] for i in self.slaves) or '-'}",
            f"{self.n_samples} samples (seed {self.seed}): theta uniform within the joint limits (capped at +-pi rad), "
            f"theta_dot uniform in [-{self.speed:g}, {self.speed:g}] rad/s",
            f"C: {self.coriolis}; dM/dt: {dmdt} (independent of C)",
            f"relative = absolute / max|M| (P1) or / (max|M| max|theta_dot|) (P2, P3); tolerance {self.tol:g}",
            "",
            f"{'':4}{'quantity':32}{'block':7}{'worst abs':>12}{'worst rel':>12}  {'criterion':14}result",
        ]
        for r in self.results:
            lines.append(f"{r.prop:4}{_LABELS[r.quantity]:32}{r.block:7}{r.worst_absolute:12.3e}"
                         f"{r.worst_relative:12.3e}  {'rel ' + r.criterion + ' ' + format(r.tol, 'g'):14}"
                         f"{'pass' if r.passed else 'FAIL'}")
        lines.append("")
        if self.passed:
            lines.append("all properties hold within the tolerance")
        else:
            failed = sorted({f"{r.prop} ({r.quantity}, {r.block})" for r in self.failures})
            lines.append(f"FAILED: {'; '.join(failed)}")
        return "\n".join(lines)


def _qualname(func) -> str:
    module = getattr(func, "__module__", None)
    name = getattr(func, "__qualname__", None) or repr(func)
    return f"{module}.{name}" if module else name


def check_properties(robot, n_samples=200, seed=0, tol=None, speed=2.0, dmdt_method="rnea",
                     fd_step=DEFAULT_FD_STEP, coriolis=dynamics.coriolis_matrix,
                     mass_matrix=dynamics.mass_matrix) -> PropertyReport:
    """Check P1-P3 on the full matrices and on the slave blocks at random states.

    Parameters
    ----------
    robot : Robot
    n_samples : int
        Number of random states.
    seed : int or None
        Seed of ``numpy.random.default_rng`` (None: fresh entropy, not reproducible).
    tol : float, optional
        Tolerance on every relative error (see :class:`PropertyResult`); also the
        smallest relative eigenvalue ``lambda_min(M) / max|M|`` accepted as
        positive. Default ``DEFAULT_TOL[dmdt_method]``, 1e-10 for the RNEA
        derivatives and 1e-8 for central differences, set above the error level
        of each method (see :data:`DEFAULT_TOL`).
    speed : float
        Joint velocities are uniform in [-speed, speed] rad/s. P2 and P3 are
        linear in theta_dot, their errors are relative to max|theta_dot| and the
        central-difference step is scaled by it, so the reported relative errors
        do not depend on this scale.
    dmdt_method : {"rnea", "central"}
        How dM/dt is computed, see :func:`mass_matrix_derivative`.
    fd_step : float
        Central differences only: the displacement of the fastest joint (rad).
    coriolis : callable(robot, theta, theta_dot) -> (nv, nv) array
        The C to check; default the Christoffel form of Pinocchio.
    mass_matrix : callable(robot, theta) -> (nv, nv) array
        The M to check (P1) and, for central differences, to differentiate.

    Returns
    -------
    PropertyReport

    Notes
    -----
    Angles are drawn by ``robot.random_angles`` (uniform within the joint
    limits, capped at +-pi). The slave blocks are the rows and columns
    ``robot.slaves`` of M, dM/dt and C.
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be at least 1, got {n_samples}")
    if dmdt_method not in DMDT_METHODS:
        raise ValueError(f"unknown dM/dt method {dmdt_method!r}; choose one of {', '.join(DMDT_METHODS)}")
    tol = DEFAULT_TOL[dmdt_method] if tol is None else tol
    rng = np.random.default_rng(seed)
    thetas = np.array([robot.random_angles(rng) for _ in range(n_samples)])
    theta_dots = rng.uniform(-speed, speed, size=(n_samples, robot.nv))
    blocks = {"full": np.arange(robot.nv)}
    if robot.n_slaves:
        blocks["slave"] = np.asarray(robot.slaves)
    quantities = ("symmetry", "rnea", "min_eigenvalue", "skew", "identity")
    values = {(k, b): np.empty(n_samples) for k in quantities for b in blocks}
    p1_scale = np.empty(n_samples)
    p23_scale = np.empty(n_samples)
    for i, (theta, theta_dot) in enumerate(zip(thetas, theta_dots)):
        M = np.asarray(mass_matrix(robot, theta))
        M_rnea = rnea_mass_matrix(robot, theta)
        C = np.asarray(coriolis(robot, theta, theta_dot))
        dMdt = mass_matrix_derivative(robot, theta, theta_dot, dmdt_method, fd_step, mass_matrix)
        p1_scale[i] = np.max(np.abs(M))
        p23_scale[i] = p1_scale[i] * np.max(np.abs(theta_dot))
        for b, idx in blocks.items():
            sub = np.ix_(idx, idx)
            Mb, Cb, dMb = M[sub], C[sub], dMdt[sub]
            skew = dMb - 2.0 * Cb
            values["symmetry", b][i] = np.max(np.abs(Mb - Mb.T))
            values["rnea", b][i] = np.max(np.abs(Mb - M_rnea[sub]))
            # Of the symmetric part: an unsymmetric M is caught by the symmetry rows.
            values["min_eigenvalue", b][i] = np.linalg.eigvalsh(0.5 * (Mb + Mb.T))[0]
            values["skew", b][i] = np.max(np.abs(skew + skew.T))
            values["identity", b][i] = np.max(np.abs(dMb - Cb - Cb.T))
    prop = {"symmetry": "P1", "rnea": "P1", "min_eigenvalue": "P1", "skew": "P2", "identity": "P3"}
    results = []
    for k in quantities:
        scale = p1_scale if prop[k] == "P1" else p23_scale
        for b in blocks:
            absolute = values[k, b]
            # At theta_dot = 0 exactly, P2 and P3 read 0/0: a zero error counts as 0, any other as inf.
            relative = np.divide(absolute, scale, out=np.where(absolute == 0, 0.0, np.inf), where=scale > 0)
            results.append(PropertyResult(prop[k], k, b, absolute, relative,
                                          ">" if k == "min_eigenvalue" else "<=", float(tol)))
    return PropertyReport(
        robot=robot.name, source=robot.source, joint_names=tuple(robot.joint_names), master=int(robot.master),
        slaves=tuple(int(s) for s in robot.slaves), seed=None if seed is None else int(seed), theta=thetas,
        theta_dot=theta_dots, speed=float(speed), dmdt_method=dmdt_method, fd_step=float(fd_step),
        coriolis=_qualname(coriolis), tol=float(tol), results=tuple(results))
