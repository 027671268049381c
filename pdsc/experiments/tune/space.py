"""The search space of :mod:`pdsc.experiments.tune.search`: which gains a tuning searches, over which ranges.

In continuous time each Kp_i, Kd_i is searched log-uniformly around its starting
value; at a sample rate, as a fraction of its zero-order-hold stability cap
(:mod:`pdsc.control.zoh_limits`), see :class:`SearchSpace`. B, Ks and v_min have fixed
absolute ranges. Trial parameters are named by gain and 1-based joint
(``Kp1``, ``B2``, ``Ks3``, ``v_min``; ``Kd2_rel`` for a fraction of a cap).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

import numpy as np

from pdsc.control.laws import Gains
from pdsc.errors import PdscError

__all__ = ["SAMPLED_BOXES", "STABILITY_CONTROLLERS", "SearchSpace", "gains_from_params", "params_from_gains"]

SAMPLED_BOXES = ("zoh", "start")
STABILITY_CONTROLLERS = ("PDC-PD", "PDSC")


@dataclass(frozen=True)
class SearchSpace:
    """Log-uniform ranges of the searched gains.

    Parameters
    ----------
    low_decades, high_decades : float
        Kp_i and Kd_i range from ``start * 10**-low_decades`` to ``start * 10**high_decades``.
    B_range : (float, float)
        Range of each searched B entry (PSC: every joint; PDSC: the slaves).
    Ks_range : (float, float)
        Range of each Ks entry (PSC).
    v_min_range : (float, float) or None
        Range of the master-rate floor v_min (rad/s) for PDC-PD and PDSC; None: not searched.
    sampled_box : {"zoh", "start"}
        Where Kp_i, Kd_i are searched when the controller is sampled (``ExecutionModel.rate``):
        ``zoh``: as fractions ``Kp<i>_rel``, ``Kd<i>_rel`` of the caps of :class:`pdsc.control.zoh_limits.ZohLimits`
        for the trial's own B and v_min, log-uniform from ``10**-zoh_decades`` to 1;
        ``start``: around the starting gains, as in continuous time.
        **Reading**: the paper's gains diverge at 1 kHz within milliseconds, and the
        stable gains lie one to three decades below them, where each joint's PD loop is
        stable under the hold; their caps depend on B (by 1 + 2 b_j) and on v_min, which
        are searched too, so a box fixed around the start would hold them only in a thin
        band. A fraction of the trial's cap keeps the search where stable gains are for
        every B and v_min. The starting gains still run as trial 0 (their fractions are
        outside the box). Continuous-time tunings do not use it.
    zoh_decades : (float, float)
        Decades below the cap searched for Kp and for Kd (``sampled_box="zoh"``).
    """

    low_decades: float = 3.0
    high_decades: float = 0.5
    B_range: tuple = (1e-2, 30.0)
    Ks_range: tuple = (1e-2, 3e3)
    v_min_range: tuple | None = None
    sampled_box: str = "zoh"
    zoh_decades: tuple = (3.0, 2.0)

    def __post_init__(self):
        if not (self.low_decades >= 0 and self.high_decades >= 0 and self.low_decades + self.high_decades > 0):
            raise PdscError(f"decades below/above the start ({self.low_decades}, {self.high_decades}) must be >= 0 "
                            "and not both 0")
        for name in ("B_range", "Ks_range", "v_min_range"):
            r = getattr(self, name)
            if r is None:
                continue
            r = tuple(float(x) for x in r)
            if len(r) != 2 or not (0 < r[0] < r[1]):
                raise PdscError(f"{name} {r} must be (low, high) with 0 < low < high")
            object.__setattr__(self, name, r)
        if self.sampled_box not in SAMPLED_BOXES:
            raise PdscError(f"unknown sampled box {self.sampled_box!r}; choose one of {', '.join(SAMPLED_BOXES)}")
        zd = tuple(float(x) for x in self.zoh_decades)
        if len(zd) != 2 or not all(np.isfinite(x) and x > 0 for x in zd):
            raise PdscError(f"zoh_decades {self.zoh_decades} must be two decades (Kp, Kd) > 0")
        object.__setattr__(self, "zoh_decades", zd)

    def distributions(self, controller: str, start: Gains, slaves, zoh=None) -> dict:
        """Optuna distributions by parameter name (joints 1-based: ``Kp1``, ``Kd1``, ``B2``, ``Ks1``, ``v_min``;
        with ``zoh`` (:class:`pdsc.control.zoh_limits.ZohLimits`) ``Kp1_rel``, ``Kd1_rel`` instead of ``Kp1``, ``Kd1``)."""
        from optuna.distributions import FloatDistribution
        lo, hi = 10.0 ** -self.low_decades, 10.0 ** self.high_decades
        out = {}
        for name, decades in zip(("Kp", "Kd"), self.zoh_decades):
            for j, v in enumerate(getattr(start, name)):
                if zoh is None:
                    out[f"{name}{j + 1}"] = FloatDistribution(v * lo, v * hi, log=True)
                else:
                    out[f"{name}{j + 1}_rel"] = FloatDistribution(10.0 ** -decades, 1.0, log=True)
        coupled = {"PSC": range(start.n), "PDSC": slaves}.get(controller, ())
        for j in coupled:
            out[f"B{j + 1}"] = FloatDistribution(*self.B_range, log=True)
        if controller == "PSC":
            for j in range(start.n):
                out[f"Ks{j + 1}"] = FloatDistribution(*self.Ks_range, log=True)
        if self.v_min_range is not None and controller in STABILITY_CONTROLLERS:
            out["v_min"] = FloatDistribution(*self.v_min_range, log=True)
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def _caps(params: dict, start: Gains, zoh) -> dict:
    """Kp and Kd caps of :class:`pdsc.control.zoh_limits.ZohLimits` for the trial's B and v_min."""
    B = [params.get(f"B{j + 1}", b) for j, b in enumerate(start.B)]
    return {"Kp": zoh.kp_limit(B), "Kd": zoh.kd_limit(B, params.get("v_min"))}


def gains_from_params(params: dict, start: Gains, zoh=None) -> Gains:
    """The trial's gains: searched entries from ``params``, the others as in ``start``; with ``zoh``,
    Kp and Kd are ``Kp<i>_rel``, ``Kd<i>_rel`` times their caps for the trial's B and v_min."""
    caps = _caps(params, start, zoh) if zoh is not None else {}
    values = {}
    for name in ("Kp", "Kd", "Ks", "B"):
        values[name] = tuple(float(params[f"{name}{j + 1}_rel"] * caps[name][j]) if name in caps
                             else params.get(f"{name}{j + 1}", v) for j, v in enumerate(getattr(start, name)))
    return Gains(**values)


def params_from_gains(gains: Gains, distributions: dict, v_min=None, zoh=None) -> dict:
    """``gains`` as trial parameters, each clipped into its range; with ``zoh`` Kp and Kd are fractions of
    their caps, not clipped (the starting gains run as they are, outside the sampled box)."""
    out = {}
    for key, dist in distributions.items():
        if key == "v_min":
            value = v_min
        else:
            name, joint, rel = re.fullmatch(r"(Kp|Kd|Ks|B)(\d+)(_rel)?", key).groups()
            value = getattr(gains, name)[int(joint) - 1]
            if rel:
                continue
        out[key] = float(np.clip(value, dist.low, dist.high))
    if zoh is not None:
        caps = _caps(out, gains, zoh)
        for name in ("Kp", "Kd"):
            for j, v in enumerate(getattr(gains, name)):
                out[f"{name}{j + 1}_rel"] = float(v / caps[name][j])
    return out
