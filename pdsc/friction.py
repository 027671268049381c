"""Joint friction, Eq. (42): the Stribeck model of Armstrong-Helouvry et al.

    F(qd) = [ f_c + (f_s - f_c) exp(-(|qd| / f_t)^d) ] sgn(qd) + b qd        (42)

**Reading** (``psc-law.md``): Table 2's values f_c = 3, f_t = 100, f_s = 5,
b = 1.5, d = 2 are the default, with f_t read as the Stribeck *velocity*
(rad/s); at the speeds of the study the Stribeck dip is then absent and F is
close to 5 sgn(qd) + 1.5 qd.

**Reading**: sgn is discontinuous, which an ODE solver cannot integrate
through; it is replaced by ``tanh(qd / v_smooth)``, with ``v_smooth`` (rad/s) a
parameter. The smoothed model has no true sticking: below ``v_smooth`` it acts
as a steep viscous law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import PdscError


@dataclass(frozen=True)
class StribeckFriction:
    """Eq. (42) on every joint, with a smoothed sign (see the module docstring).

    Each parameter is a scalar (the same on every joint, as in the paper) or a
    per-joint tuple.
    """

    f_c: float | tuple = 3.0
    f_s: float | tuple = 5.0
    f_t: float | tuple = 100.0
    b: float | tuple = 1.5
    d: float = 2.0
    v_smooth: float = 1e-3

    def __post_init__(self):
        for name in ("f_c", "f_s", "b"):
            if np.any(np.asarray(getattr(self, name)) < 0):
                raise PdscError(f"friction parameter {name} = {getattr(self, name)} must be >= 0")
        for name in ("f_t", "d", "v_smooth"):
            if np.any(np.asarray(getattr(self, name)) <= 0):
                raise PdscError(f"friction parameter {name} = {getattr(self, name)} must be > 0")

    def torque(self, v):
        """Friction torque F(qd) for joint velocities ``v``."""
        v = np.asarray(v, dtype=float)
        stribeck = self.f_c + (np.asarray(self.f_s) - self.f_c) * np.exp(-(np.abs(v) / self.f_t) ** self.d)
        return stribeck * np.tanh(v / self.v_smooth) + np.asarray(self.b) * v

    def derivative(self, v):
        """dF/dqd, per joint (F is diagonal: each joint's friction depends on its own velocity)."""
        v = np.asarray(v, dtype=float)
        a = np.abs(v) / self.f_t
        ex = np.exp(-(a ** self.d))
        stribeck = self.f_c + (np.asarray(self.f_s) - self.f_c) * ex
        # For d < 1, a^(d-1) is infinite at rest, where its product with tanh vanishes: keep it finite there.
        a_pow = np.where(a > 0, a, 1.0) ** (self.d - 1)
        dstribeck = (np.asarray(self.f_s) - self.f_c) * ex * (-self.d) * a_pow * np.sign(v) / self.f_t
        th = np.tanh(v / self.v_smooth)
        return dstribeck * th + stribeck * (1 - th * th) / self.v_smooth + np.asarray(self.b)

    def describe(self) -> dict:
        return {"model": "Stribeck, Eq. (42)", "f_c": self.f_c, "f_s": self.f_s, "f_t": self.f_t, "b": self.b,
                "d": self.d, "sign_smoothing": f"tanh(qd / {self.v_smooth})"}


@dataclass(frozen=True)
class NoFriction:
    """F = 0 (for energy checks and for separating friction's share of the error)."""

    def torque(self, v):
        return np.zeros_like(np.asarray(v, dtype=float))

    def derivative(self, v):
        return np.zeros_like(np.asarray(v, dtype=float))

    def describe(self) -> dict:
        return {"model": "none"}
