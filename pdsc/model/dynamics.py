"""Joint-space dynamics from Pinocchio and the position-domain model.

    M(q) qdd + C(q, qd) qd + G(q) + F(qd) = tau                          (6)

M comes from CRBA, C from ``computeCoriolisMatrix`` (the Christoffel form, the
one for which properties P2 and P3 hold), G from ``computeGeneralizedGravity``.
Matrices are partitioned into master (m) and slave (s) blocks, and the slave
rows are rewritten with the master position as the independent variable,
Eq. (7).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pdsc.model.robot import model_text

from pdsc.util import compiled

__all__ = [
    "mass_matrix",
    "coriolis_matrix",
    "gravity",
    "inverse_dynamics",
    "Blocks",
    "DynamicsTerms",
    "dynamics_terms",
    "stacked_terms",
    "stacked_accelerations",
    "joint_space_dynamics",
    "to_relative",
    "to_time",
    "PositionDomainModel",
    "position_domain_model",
]

# The compiled stacks, or None (no compiled module): the loops below then do the work.
_JointSpaceDynamics = compiled.native.JointSpaceDynamics if compiled.has("JointSpaceDynamics") else None


def mass_matrix(robot, theta):
    """Joint-space inertia matrix M (CRBA).

    Pinocchio 4 returns the full matrix; earlier releases filled only the upper
    triangle, so it is symmetrised from that triangle (a no-op on 4.x).
    """
    M = pin.crba(robot.model, robot.data, robot.configuration(theta))
    return np.triu(M) + np.triu(M, 1).T


def coriolis_matrix(robot, theta, theta_dot):
    """Coriolis/centrifugal matrix C(q, qd) in the Christoffel form."""
    return pin.computeCoriolisMatrix(robot.model, robot.data, robot.configuration(theta),
                                     np.asarray(theta_dot, dtype=float)).copy()


def gravity(robot, theta):
    """Generalised gravity G(q)."""
    return pin.computeGeneralizedGravity(robot.model, robot.data, robot.configuration(theta)).copy()


def inverse_dynamics(robot, theta, theta_dot, theta_ddot):
    """tau = M qdd + C qd + G, by RNEA (no friction)."""
    return pin.rnea(robot.model, robot.data, robot.configuration(theta), np.asarray(theta_dot, float),
                    np.asarray(theta_ddot, float)).copy()


@dataclass(frozen=True)
class Blocks:
    """A matrix (or vector) split into master/slave blocks.

    For a matrix A: ``mm`` (scalar), ``ms`` (1 x n row), ``sm`` (n vector), ``ss``
    (n x n). For a vector: ``m`` (scalar) and ``s`` (n vector).
    """

    full: np.ndarray
    master: int
    slaves: np.ndarray

    @property
    def mm(self):
        return self.full[self.master, self.master]

    @property
    def ms(self):
        return self.full[self.master, self.slaves]

    @property
    def sm(self):
        return self.full[self.slaves, self.master]

    @property
    def ss(self):
        return self.full[np.ix_(self.slaves, self.slaves)]

    @property
    def m(self):
        return self.full[self.master]

    @property
    def s(self):
        return self.full[self.slaves]


@dataclass(frozen=True)
class DynamicsTerms:
    """M, C, G at one state, with their master/slave partitions.

    ``M.mm, M.ms, M.sm, M.ss`` are the paper's m_mm, M_ms, M_sm, M_ss;
    likewise ``C`` (c_mm, C_ms, C_sm, C_ss) and ``G.m``, ``G.s`` (g_m, G_s).
    """

    M: Blocks
    C: Blocks
    G: Blocks


def dynamics_terms(robot, theta, theta_dot) -> DynamicsTerms:
    """M, C, G of ``robot`` at (theta, theta_dot), partitioned at ``robot.master``."""
    split = dict(master=robot.master, slaves=robot.slaves)
    return DynamicsTerms(Blocks(mass_matrix(robot, theta), **split),
                         Blocks(coriolis_matrix(robot, theta, theta_dot), **split),
                         Blocks(gravity(robot, theta), **split))


def stacked_terms(robot, theta, theta_dot, gravity_too=False):
    """M and C (and G) of ``robot`` at N states, stacked: (N, nv, nv), (N, nv, nv) (, (N, nv)).

    The same Pinocchio calls as :func:`dynamics_terms`, without its per-state
    partitioning; index the stacks with ``np.ix_`` once for the blocks. Computed by the
    compiled module in one call (``src/native/dynamics.cpp``: the same algorithms at the
    same configurations, equal bit for bit), else by a Python loop over the states.
    """
    theta = np.asarray(theta, dtype=float)
    theta_dot = np.asarray(theta_dot, dtype=float)
    model, data = robot.model, robot.data
    N, nv = theta.shape[0], robot.nv
    if _JointSpaceDynamics is not None:
        M, C, G = joint_space_dynamics(robot).terms(theta, theta_dot, gravity_too)
        M, C = M.reshape(N, nv, nv), C.reshape(N, nv, nv)
        G = G if gravity_too else None
    else:
        M = np.empty((N, nv, nv))
        C = np.empty((N, nv, nv))
        G = np.empty((N, nv)) if gravity_too else None
        for k in range(N):
            q = robot.configuration(theta[k])
            M[k] = pin.crba(model, data, q)
            C[k] = pin.computeCoriolisMatrix(model, data, q, theta_dot[k])
            if gravity_too:
                G[k] = pin.computeGeneralizedGravity(model, data, q)
    # As mass_matrix: from the upper triangle (a no-op on Pinocchio 4.x).
    upper = np.triu(np.ones((nv, nv), dtype=bool))
    M = np.where(upper, M, np.swapaxes(M, 1, 2))
    return (M, C, G) if gravity_too else (M, C)


def stacked_accelerations(robot, theta, theta_dot, tau):
    """Joint accelerations (N, nv) of the forward dynamics (ABA, no friction) at N states and torques.

    Compiled in one call (``src/native/dynamics.cpp``, equal bit for bit), else a Python
    loop of ``pin.aba``.
    """
    theta, theta_dot, tau = (np.asarray(a, dtype=float) for a in (theta, theta_dot, tau))
    if _JointSpaceDynamics is not None:
        return joint_space_dynamics(robot).aba(theta, theta_dot, tau)
    data = robot.model.createData()
    return np.array([pin.aba(robot.model, data, robot.configuration(th), v, u)
                     for th, v, u in zip(theta, theta_dot, tau)])


def joint_space_dynamics(robot):
    """The compiled :class:`pdsc._native.JointSpaceDynamics` of ``robot``'s model."""
    return _joint_space_dynamics(model_text(robot.model))


@functools.lru_cache(maxsize=16)
def _joint_space_dynamics(text):
    # Keyed by the serialized model: a model changed in place gets a new one.
    return _JointSpaceDynamics(text)


# ---------------------------------------------------------------- relative derivatives
def to_relative(qd_m, qdd_m, qd_s, qdd_s):
    """Time derivatives -> relative derivatives with respect to the master, Eqs. (1)-(2).

    ``q_s' = qd_s / qd_m`` and, from Eq. (4), ``q_s'' = (qdd_s - qdd_m q_s') / qd_m**2``.
    Singular where ``qd_m = 0``.

    Returns
    -------
    (dq_s, ddq_s) : the first and second relative derivatives.
    """
    if np.any(np.asarray(qd_m) == 0):
        raise ZeroDivisionError("relative derivatives are undefined where the master is at rest (qd_m = 0)")
    dq_s = np.asarray(qd_s) / qd_m
    ddq_s = (np.asarray(qdd_s) - qdd_m * dq_s) / qd_m**2
    return dq_s, ddq_s


def to_time(qd_m, qdd_m, dq_s, ddq_s):
    """Relative derivatives -> time derivatives, Eqs. (3)-(4).

    ``qd_s = qd_m q_s'`` and ``qdd_s = q_s'' qd_m**2 + qdd_m q_s'``.
    """
    dq_s = np.asarray(dq_s)
    return qd_m * dq_s, np.asarray(ddq_s) * qd_m**2 + qdd_m * dq_s


@dataclass(frozen=True)
class PositionDomainModel:
    """The slave rows of the dynamics in the position domain, Eq. (7).

        qd_m^2 M_ss q_s'' + (qdd_m M_ss + qd_m C_ss) q_s'
            + qdd_m M_sm + qd_m C_sm + G_s + F_s = tau_s

    Attributes
    ----------
    inertia : (n, n) array, ``qd_m**2 M_ss``, the coefficient of q_s''.
    damping : (n, n) array, ``qdd_m M_ss + qd_m C_ss``, the coefficient of q_s'.
    coupling : (n,) array, ``qdd_m M_sm + qd_m C_sm + G_s + F_s``.
    tau_s : (n,) array, the slave torque for the given q_s', q_s''.
    """

    inertia: np.ndarray
    damping: np.ndarray
    coupling: np.ndarray
    tau_s: np.ndarray


def position_domain_model(robot, q_m, qd_m, qdd_m, q_s, dq_s, ddq_s, friction_s=None) -> PositionDomainModel:
    """Evaluate Eq. (7) at a position-domain state.

    Parameters
    ----------
    robot : Robot
    q_m, qd_m, qdd_m : float
        Master angle, velocity and acceleration.
    q_s, dq_s, ddq_s : (n,) arrays
        Slave angles and their first and second relative derivatives.
    friction_s : (n,) array, optional
        Slave friction torques F_s (default 0).
    """
    theta = np.empty(robot.nv)
    theta[robot.master] = q_m
    theta[robot.slaves] = q_s
    theta_dot = np.empty(robot.nv)
    theta_dot[robot.master] = qd_m
    theta_dot[robot.slaves] = to_time(qd_m, qdd_m, dq_s, ddq_s)[0]
    terms = dynamics_terms(robot, theta, theta_dot)
    M, C, G = terms.M, terms.C, terms.G
    F_s = np.zeros(robot.n_slaves) if friction_s is None else np.asarray(friction_s)
    inertia = qd_m**2 * M.ss
    damping = qdd_m * M.ss + qd_m * C.ss
    coupling = qdd_m * M.sm + qd_m * C.sm + G.s + F_s
    tau_s = inertia @ ddq_s + damping @ dq_s + coupling
    return PositionDomainModel(inertia, damping, coupling, tau_s)
