"""The paper's reported results, shipped with pdsc, and its relative claims as checks.

``pdsc/paper/data/paper_contour_error.csv`` holds the mean and standard deviation of
the contour error (metres) of Tables 4, 5, 7 and 8 of Ouyang & Pano (2014), one
row per contour and controller; ``paper_claims.md`` the relative statements of
Sec. 5 without a table, and ``paper_README.md`` how both were read (Table 7's
cells are printed out of order in some copies). They are the paper's numbers, to
be shown beside ours: nothing in pdsc chooses a default by them.

:data:`CLAIMS` restates each statement of ``paper_claims.md``, and each contour
ranking of the tables, as a check on a study's summary (:func:`check_claims`).
**Reading** (``docs/readings.md#claims-measures``): "tracking error" without a
joint is the mean over the joints of
mean |e_i(t)|, with e(t) = q_d(t) - q(t) for every controller (the same measure
for the time- and the position-domain laws); "synchronization error" of joint j
is mean |eps_j|, eps = T e, over all joints for PSC and over the slaves, on
e_s(q_m), for PDSC. A claim "A is p % lower than B" holds when A < B; the
percentages are shown beside the paper's, not tested against them. "An order of
magnitude below" holds when the ratio is at most 10^-0.5.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources

import numpy as np

__all__ = [
    "TIME_DOMAIN",
    "POSITION_DOMAIN",
    "CONTROLLERS",
    "data_file",
    "contour_error_table",
    "claims_text",
    "Claim",
    "CLAIMS",
    "ClaimCheck",
    "check_claims",
]

TIME_DOMAIN = ("TDC-PD", "PSC")
POSITION_DOMAIN = ("PDC-PD", "PDSC")
CONTROLLERS = TIME_DOMAIN + POSITION_DOMAIN


def data_file(name: str):
    """Path-like of a file in ``pdsc/paper/data`` (``paper_contour_error.csv``, ``paper_claims.md``, ...)."""
    return resources.files("pdsc.paper") / "data" / name


def contour_error_table() -> list[dict]:
    """The paper's contour errors: rows with table, contour, controller, mean_m, sd_m (floats in metres)."""
    with data_file("paper_contour_error.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{"table": int(r["table"]), "contour": r["contour"], "controller": r["controller"],
             "mean_m": float(r["mean_m"]), "sd_m": float(r["sd_m"])} for r in rows]


def claims_text() -> str:
    """``paper_claims.md`` as shipped."""
    return data_file("paper_claims.md").read_text()


@dataclass(frozen=True)
class Claim:
    """One relative statement of the paper, as a check on a summary.

    Parameters
    ----------
    contour : str
    topic : {"tracking", "synchronization", "contour"}
    text : str
        The statement, as ``paper_claims.md`` words it (or the table it comes from).
    kind : {"lower", "all_lower", "order", "rank"}
        ``lower``: ``a[0]`` below ``b[0]`` (by ``paper_pct`` % in the paper);
        ``all_lower``: every controller of ``a`` below every one of ``b``;
        ``order``: ``all_lower`` by at least 10^0.5 (an order of magnitude);
        ``rank``: ``a[0]`` is the ``rank``-th lowest of the four.
    a, b : tuple of controller names
    quantity : {"tracking_error", "sync_error", "contour_error"}
    joint : int or None
        1-based joint; None for the contour error or the mean over the joints.
    stat : {"mean", "sd"}
    paper_pct : float or None
        The paper's percentage ("p % lower").
    rank : int or None
    """

    contour: str
    topic: str
    text: str
    kind: str
    a: tuple
    b: tuple = ()
    quantity: str = "contour_error"
    joint: int | None = None
    stat: str = "mean"
    paper_pct: float | None = None
    rank: int | None = None


def _c(contour, topic, text, kind, a, b=(), quantity=None, **kw):
    quantity = quantity or {"tracking": "tracking_error", "synchronization": "sync_error",
                            "contour": "contour_error"}[topic]
    return Claim(contour, topic, text, kind, tuple(a), tuple(b), quantity, **kw)


#: The statements of ``paper_claims.md`` (Sec. 5) and the paper's headline claim.
CLAIMS = (
    _c("zigzag", "tracking", "position-domain controllers have lower tracking errors than the time-domain ones",
       "all_lower", POSITION_DOMAIN, TIME_DOMAIN),
    _c("zigzag", "tracking", "PDSC about 30 % more accurate than PDC-PD", "lower", ["PDSC"], ["PDC-PD"],
       paper_pct=30),
    _c("zigzag", "synchronization", "PDSC 12.5 % lower than PSC (joint 2)", "lower", ["PDSC"], ["PSC"], joint=2,
       paper_pct=12.5),
    _c("zigzag", "synchronization", "PDSC 50 % lower than PSC (joint 3)", "lower", ["PDSC"], ["PSC"], joint=3,
       paper_pct=50),
    _c("zigzag", "contour", "PDC-PD 27 % lower than TDC-PD", "lower", ["PDC-PD"], ["TDC-PD"], paper_pct=27),
    _c("zigzag", "contour", "PDC-PD 52 % lower than PSC", "lower", ["PDC-PD"], ["PSC"], paper_pct=52),
    _c("zigzag", "contour", "PDSC 88.4 % lower than TDC-PD", "lower", ["PDSC"], ["TDC-PD"], paper_pct=88.4),
    _c("diamond", "tracking", "PDSC about 70 % less than PSC", "lower", ["PDSC"], ["PSC"], paper_pct=70),
    _c("diamond", "tracking", "PDSC about 32 % less than PDC-PD", "lower", ["PDSC"], ["PDC-PD"], paper_pct=32),
    _c("diamond", "synchronization", "PDSC 27.6 % lower than PSC (joint 2)", "lower", ["PDSC"], ["PSC"], joint=2,
       paper_pct=27.6),
    _c("diamond", "synchronization", "PDSC 18 % lower than PSC (joint 3)", "lower", ["PDSC"], ["PSC"], joint=3,
       paper_pct=18),
    _c("diamond", "contour", "position-domain controllers an order of magnitude below the time-domain ones",
       "order", POSITION_DOMAIN, TIME_DOMAIN),
    _c("diamond", "contour", "PDSC 25.6 % below PDC-PD", "lower", ["PDSC"], ["PDC-PD"], paper_pct=25.6),
    _c("diamond", "contour", "PDSC's SD 33.4 % lower than PDC-PD's", "lower", ["PDSC"], ["PDC-PD"], stat="sd",
       paper_pct=33.4),
    _c("circle", "tracking", "on joint 2 TDC-PD 49 % lower than PDSC", "lower", ["TDC-PD"], ["PDSC"], joint=2,
       paper_pct=49),
    _c("circle", "tracking", "on joint 3 PSC lowest", "rank", ["PSC"], joint=3, rank=1),
    _c("circle", "tracking", "on joint 3 PDSC second", "rank", ["PDSC"], joint=3, rank=2),
    _c("circle", "synchronization", "PDSC 4 % lower than PSC (joint 2)", "lower", ["PDSC"], ["PSC"], joint=2,
       paper_pct=4),
    _c("circle", "synchronization", "PDSC 47 % lower than PSC (joint 3)", "lower", ["PDSC"], ["PSC"], joint=3,
       paper_pct=47),
    _c("circle", "contour", "PSC and PDSC lowest", "all_lower", ["PSC", "PDSC"], ["TDC-PD", "PDC-PD"]),
    _c("circle", "contour", "PDSC 32 % below PSC", "lower", ["PDSC"], ["PSC"], paper_pct=32),
    _c("circle", "contour", "PDSC 68.5 % below PDC-PD", "lower", ["PDSC"], ["PDC-PD"], paper_pct=68.5),
    _c("circle", "contour", "PDC-PD worst", "rank", ["PDC-PD"], rank=4),
    _c("epitrochoid", "tracking", "TDC-PD 18 % lower than PDSC on joint 2", "lower", ["TDC-PD"], ["PDSC"], joint=2,
       paper_pct=18),
    _c("epitrochoid", "tracking", "PSC 14 % lower than PDSC on joint 3", "lower", ["PSC"], ["PDSC"], joint=3,
       paper_pct=14),
    _c("epitrochoid", "synchronization", "PDSC about 27 % lower than PSC (joint 2)", "lower", ["PDSC"], ["PSC"],
       joint=2, paper_pct=27),
    _c("epitrochoid", "synchronization", "PDSC about 56 % lower than PSC (joint 3)", "lower", ["PDSC"], ["PSC"],
       joint=3, paper_pct=56),
    _c("epitrochoid", "contour", "PDSC 52.4 % below PSC", "lower", ["PDSC"], ["PSC"], paper_pct=52.4),
    _c("epitrochoid", "contour", "PSC second best", "rank", ["PSC"], rank=2),
    _c("epitrochoid", "contour", "PDSC 70.6 % below PDC-PD", "lower", ["PDSC"], ["PDC-PD"], paper_pct=70.6),
) + tuple(
    _c(contour, "contour", "PDSC gives the lowest contour error (Sec. 5, on all four contours)", "rank", ["PDSC"],
       rank=1) for contour in ("zigzag", "diamond", "circle", "epitrochoid"))


def _value(summary, claim, controller):
    """The claim's statistic of one controller from ``summary[(contour, controller, quantity, joint)]``."""
    col = 0 if claim.stat == "mean" else 1
    if claim.joint is not None or claim.quantity == "contour_error":
        joint = "" if claim.joint is None else str(claim.joint)
        row = summary.get((claim.contour, controller, claim.quantity, joint))
        return np.nan if row is None else row[col]
    rows = [v for (c, k, q, _), v in summary.items() if (c, k, q) == (claim.contour, controller, claim.quantity)]
    return float(np.mean([r[col] for r in rows])) if rows else np.nan


@dataclass(frozen=True)
class ClaimCheck:
    """A claim and what our summary says of it: ``holds`` and ``ours``, our figure in words."""

    claim: Claim
    holds: bool | None
    ours: str
    values: dict

    def row(self) -> dict:
        c = self.claim
        return {"contour": c.contour, "topic": c.topic, "claim": c.text,
                "paper_pct": "" if c.paper_pct is None else c.paper_pct,
                "holds": {True: "holds", False: "does not hold", None: "not measured"}[self.holds],
                "ours": self.ours, **{f"value_{k}": f"{v:.6e}" for k, v in self.values.items()}}


def check_claims(summary, claims=CLAIMS) -> list[ClaimCheck]:
    """Each claim checked on ``summary``: {(contour, controller, quantity, joint): (mean, sd, ...)}.

    ``joint`` is the 1-based joint as a string, '' for the contour error (the keys of
    a study's ``summary.csv``). A claim whose values are missing (a run that did not
    finish) is "not measured".
    """
    out = []
    for claim in claims:
        names = CONTROLLERS if claim.kind == "rank" else claim.a + claim.b
        values = {k: _value(summary, claim, k) for k in names}
        if any(not np.isfinite(v) for v in values.values()):
            out.append(ClaimCheck(claim, None, "a run is missing", values))
            continue
        if claim.kind == "lower":
            a, b = values[claim.a[0]], values[claim.b[0]]
            pct = 100.0 * (1.0 - a / b)
            ours = f"{pct:.1f} % lower" if pct >= 0 else f"{-pct:.1f} % higher"
            out.append(ClaimCheck(claim, bool(a < b), ours, values))
        elif claim.kind in ("all_lower", "order"):
            worst, best = max(values[k] for k in claim.a), min(values[k] for k in claim.b)
            limit = 1.0 if claim.kind == "all_lower" else 10 ** -0.5
            ours = f"largest of {'/'.join(claim.a)} is {worst / best:.3g} x the smallest of {'/'.join(claim.b)}"
            out.append(ClaimCheck(claim, bool(worst / best < limit), ours, values))
        elif claim.kind == "rank":
            order = sorted(CONTROLLERS, key=lambda k: values[k])
            rank = order.index(claim.a[0]) + 1
            out.append(ClaimCheck(claim, rank == claim.rank, f"{claim.a[0]} ranks {rank} of 4 "
                                  f"(lowest first: {', '.join(order)})", values))
        else:
            raise ValueError(f"unknown claim kind {claim.kind!r}")
    return out
