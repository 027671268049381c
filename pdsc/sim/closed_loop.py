"""The closed loop as a first-order system: plant (Pinocchio + friction) driven by any controller.

    x = [theta, theta_dot, z],    theta_ddot = ABA(q, theta_dot, tau(t, x) - F(theta_dot))

with ``z`` the controller's internal states. :class:`ClosedLoop` gives the right-hand side
and its analytic Jacobian (Pinocchio's ``computeABADerivatives`` plus the controller's and
the friction's own partial derivatives), with the torque computed or held (zero-order
hold). :func:`pdsc.sim.engine.simulate` integrates it; its C++ twin, which the native
engine integrates, is ``src/pdsc/sim/closed_loop.hpp``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pdsc.model.friction import StribeckFriction

__all__ = ["ClosedLoop"]


class ClosedLoop:
    """Plant + controller as a first-order system x = [theta, theta_dot, z]."""

    def __init__(self, robot, controller, friction=StribeckFriction()):
        self.robot = robot
        self.controller = controller
        self.friction = friction
        self.model = robot.model
        self.data = robot.model.createData()
        self.nv = robot.nv
        self.nz = controller.n_internal
        self.nfev = 0
        self.njev = 0

    def split(self, x):
        nv = self.nv
        return x[:nv], x[nv:2 * nv], x[2 * nv:]

    def acceleration(self, t, x, tau=None):
        th, thd, z = self.split(x)
        if tau is None:
            tau = self.controller.torque(t, th, thd, z)
        q = pin.integrate(self.model, self.robot.q0, th)
        return pin.aba(self.model, self.data, q, thd, tau - self.friction.torque(thd)), tau

    def rhs(self, t, x, tau=None):
        self.nfev += 1
        th, thd, z = self.split(x)
        a, _ = self.acceleration(t, x, tau)
        if self.nz:
            return np.concatenate([thd, a, self.controller.internal_rate(t, th, thd, z)[0]])
        return np.concatenate([thd, a])

    def jacobian(self, t, x, tau=None):
        """Analytic d(rhs)/dx; with ``tau`` given (ZOH) the controller is held, not differentiated."""
        self.njev += 1
        nv, nz = self.nv, self.nz
        th, thd, z = self.split(x)
        held = tau is not None
        if not held:
            tau = self.controller.torque(t, th, thd, z)
        q = pin.integrate(self.model, self.robot.q0, th)
        ddq_dq, ddq_dv, Minv = pin.computeABADerivatives(self.model, self.data, q, thd,
                                                         tau - self.friction.torque(thd))
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        J = np.zeros((2 * nv + nz, 2 * nv + nz))
        J[:nv, nv:2 * nv] = np.eye(nv)
        dv = ddq_dv - Minv * self.friction.derivative(thd)[None, :]
        if held:
            J[nv:2 * nv, :nv] = ddq_dq
            J[nv:2 * nv, nv:2 * nv] = dv
        else:
            A, D, Z = self.controller.partials(t, th, thd, z)
            J[nv:2 * nv, :nv] = ddq_dq + Minv @ A
            J[nv:2 * nv, nv:2 * nv] = dv + Minv @ D
            if nz:
                J[nv:2 * nv, 2 * nv:] = Minv @ Z
        if nz:
            _, zq, zv, zz = self.controller.internal_rate(t, th, thd, z)
            J[2 * nv:, :nv], J[2 * nv:, nv:2 * nv], J[2 * nv:, 2 * nv:] = zq, zv, zz
        return J

    def settle(self, t, theta):
        """Start a solver run at ``t``: fix the controller's scheduled mode and advance it past
        every switching surface already crossed; the remaining surface's g (None if none is left)."""
        controller = self.controller
        controller.start(t)
        g = controller.switching_surface(t, theta)
        while g is not None and g >= 0:
            controller.switch(t)
            g = controller.switching_surface(t, theta)
        return g
