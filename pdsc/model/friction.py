"""Joint friction, Eq. (42): the Stribeck model of Armstrong-Helouvry et al.

    F(qd) = [ f_c + (f_s - f_c) exp(-(|qd| / f_t)^d) ] sgn(qd) + b qd        (42)

**Reading** (``docs/readings.md#friction-values``): Table 2's values f_c = 3, f_t = 100, f_s = 5,
b = 1.5, d = 2 are the default, with f_t read as the Stribeck *velocity*
(rad/s); at the speeds of the study the Stribeck dip is then absent and F is
close to 5 sgn(qd) + 1.5 qd.

**Reading** (``docs/readings.md#friction-sign-smoothing``): sgn is
discontinuous, which an ODE solver cannot integrate
through; it is replaced by ``tanh(qd / v_smooth)``, with ``v_smooth`` (rad/s) a
parameter. The smoothed model has no true sticking: below ``v_smooth`` it acts
as a steep viscous law.

**Reading**: the paper calls f_t "the magnitude of the Stribeck friction"
without a unit. Read as the Stribeck velocity (``stribeck_form="velocity"``,
the default) it divides |qd| in the exponent; read as a multiplier
(``stribeck_form="multiplier"``) the exponent is -(f_t |qd|)^d, and with
f_t = 100 the dip from f_s to f_c is over by 0.01 rad/s, so that F is close to
3 sgn(qd) + 1.5 qd at the speeds of the study.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdsc.errors import PdscError

__all__ = ["StribeckFriction", "NoFriction"]


@dataclass(frozen=True)
class StribeckFriction:
    """Eq. (42) on every joint, with a smoothed sign (see the module docstring).

    Each parameter is a scalar (the same on every joint, as in the paper) or a
    per-joint tuple.

    Parameters
    ----------
    f_c, f_s, f_t, b, d : float or tuple
        Coulomb, static, Stribeck, viscous coefficients and the exponent of Eq. (42).
    v_smooth : float
        Width (rad/s) of the smoothed sign ``tanh(qd / v_smooth)``.
    stribeck_form : {"velocity", "multiplier"}
        How f_t enters the exponent: ``|qd| / f_t`` or ``f_t |qd|`` (module docstring).
    """

    f_c: float | tuple = 3.0
    f_s: float | tuple = 5.0
    f_t: float | tuple = 100.0
    b: float | tuple = 1.5
    d: float = 2.0
    v_smooth: float = 1e-3
    stribeck_form: str = "velocity"

    def __post_init__(self):
        if self.stribeck_form not in ("velocity", "multiplier"):
            raise PdscError(f"friction stribeck_form {self.stribeck_form!r} must be 'velocity' or 'multiplier'")
        for name in ("f_c", "f_s", "b"):
            v = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(v) & (v >= 0)):
                raise PdscError(f"friction parameter {name} = {getattr(self, name)} must be finite and >= 0")
        for name in ("f_t", "d", "v_smooth"):
            v = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(v) & (v > 0)):
                raise PdscError(f"friction parameter {name} = {getattr(self, name)} must be finite and > 0")

    def _rate(self):
        """da/d|qd| of the exponent's base a (module docstring: 1 / f_t or f_t)."""
        f_t = np.asarray(self.f_t, dtype=float)
        return 1.0 / f_t if self.stribeck_form == "velocity" else f_t

    def torque(self, v):
        """Friction torque F(qd) for joint velocities ``v``."""
        v = np.asarray(v, dtype=float)
        stribeck = self.f_c + (np.asarray(self.f_s) - self.f_c) * np.exp(-(np.abs(v) * self._rate()) ** self.d)
        return stribeck * np.tanh(v / self.v_smooth) + np.asarray(self.b) * v

    def derivative(self, v):
        """dF/dqd, per joint (F is diagonal: each joint's friction depends on its own velocity)."""
        v = np.asarray(v, dtype=float)
        rate = self._rate()
        a = np.abs(v) * rate
        ex = np.exp(-(a ** self.d))
        stribeck = self.f_c + (np.asarray(self.f_s) - self.f_c) * ex
        # For d < 1, a^(d-1) is infinite at rest, where its product with tanh vanishes: keep it finite there.
        a_pow = np.where(a > 0, a, 1.0) ** (self.d - 1)
        dstribeck = (np.asarray(self.f_s) - self.f_c) * ex * (-self.d) * a_pow * np.sign(v) * rate
        th = np.tanh(v / self.v_smooth)
        return dstribeck * th + stribeck * (1 - th * th) / self.v_smooth + np.asarray(self.b)

    def describe(self) -> dict:
        return {"model": "Stribeck, Eq. (42)", "f_c": self.f_c, "f_s": self.f_s, "f_t": self.f_t, "b": self.b,
                "d": self.d, "sign_smoothing": f"tanh(qd / {self.v_smooth})",
                "stribeck_form": "|qd| / f_t" if self.stribeck_form == "velocity" else "f_t * |qd|"}


@dataclass(frozen=True)
class NoFriction:
    """F = 0 (for energy checks and for separating friction's share of the error)."""

    def torque(self, v):
        return np.zeros_like(np.asarray(v, dtype=float))

    def derivative(self, v):
        return np.zeros_like(np.asarray(v, dtype=float))

    def describe(self) -> dict:
        return {"model": "none"}
