"""Files of tuned gains, and the table comparing them with the starting (paper's) gains.

A tuned-gains file is what :func:`pdsc.experiments.tune.search.tune` writes and
``pdsc study --gain-source tuned:FILE`` (``StudyConfig.tuned``) reads: JSON
``{"format": "pdsc-tuned-gains", "version": 1, "entries": [...]}``, one entry per
tuning (controller, contour kinds, execution model), with the starting and best
gains and the runs of both trials. The entry of a Pareto tuning
(:mod:`pdsc.experiments.tune.front`) also has ``front``, its non-dominated trials;
``best`` is the front's lowest contour error, and a *point* names another
(:func:`parse_point`): ``FILE#trial=12`` (trial 12 of each tuning, which must be
on its front) or ``FILE#max_torque_rms=50`` (the lowest contour error with an RMS
joint torque of at most 50 N m).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from pdsc.control.laws import CONTROLLERS, Gains
from pdsc.errors import GainError, PdscError, setting
from pdsc.util.files import write_json

__all__ = ["TUNED_FORMAT", "POINT_KEYS", "parse_point", "TunedGains", "comparison_table"]

TUNED_FORMAT = "pdsc-tuned-gains"
POINT_KEYS = ("trial", "max_torque_rms")


def parse_point(text):
    """``FILE`` or ``FILE#KEY=VALUE`` as (FILE, point): point None, ``("trial", int)`` or
    ``("max_torque_rms", float)`` (N m).

    Raises
    ------
    PdscError
        For another key or a value that is not a number (a trial: an integer >= 0; a torque: > 0).
    """
    path, sep, point = str(text).partition("#")
    if not sep:
        return path, None
    key, eq, value = point.partition("=")
    if key not in POINT_KEYS or not eq:
        raise PdscError(f"{text}: name a point of the front as #trial=N or #max_torque_rms=NM, not #{point}")
    try:
        number = int(value) if key == "trial" else float(value)
    except ValueError:
        number = None
    if number is None or not (number >= 0 if key == "trial" else 0 < number < float("inf")):
        raise PdscError(f"{text}: {key} must be {'an integer >= 0' if key == 'trial' else 'a torque > 0 (N m)'}, "
                        f"not {value!r}")
    return path, (key, number)


@dataclass
class TunedGains:
    """Tuned gains per controller, contour kind and execution model: what ``pdsc study --gain-source tuned:FILE`` reads.

    The file is JSON: ``{"format": "pdsc-tuned-gains", "version": 1, "entries": [...]}``,
    each entry as :meth:`TuneResult.entry` writes it.
    """

    entries: list
    source: str = "<memory>"
    point: tuple | None = None

    @classmethod
    def load(cls, path) -> "TunedGains":
        """Read ``path``, which may name a point of Pareto fronts (``FILE#trial=N``, :func:`parse_point`)."""
        path, point = parse_point(path)
        path = Path(path)
        if not path.is_file():
            raise PdscError(f"tuned-gains file not found: {path} (write one with pdsc tune)")
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise PdscError(f"{path}: not valid JSON: {exc}") from None
        if not isinstance(doc, dict) or doc.get("format") != TUNED_FORMAT:
            raise PdscError(f"{path}: not a tuned-gains file (no \"format\": \"{TUNED_FORMAT}\")")
        entries = doc.get("entries")
        if not isinstance(entries, list):
            raise PdscError(f"{path}: \"entries\" must be a list")
        for i, e in enumerate(entries):
            _check_entry(path, i, e)
        return cls(entries, str(path), point)

    def save(self, path) -> Path:
        """The file, written whole or not at all (:mod:`pdsc.util.files`); returns its path."""
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return write_json(path, {"format": TUNED_FORMAT, "version": 1, "entries": self.entries}, indent=1,
                          default=str)

    def merged(self, other: "TunedGains") -> "TunedGains":
        keys = {(e["controller"], tuple(e["kinds"]), e["execution"]["name"]) for e in other.entries}
        kept = [e for e in self.entries
                if (e["controller"], tuple(e["kinds"]), e["execution"]["name"]) not in keys]
        return TunedGains(kept + list(other.entries), self.source)

    def lookup(self, controller, kind, execution="continuous"):
        """(Gains, v_min, entry) tuned for ``controller`` on ``kind`` contours in ``execution``.

        Raises
        ------
        GainError
            If the file has no such entry, or its tuning found no feasible gains.
        """
        for e in self.entries:
            if e["controller"] == controller and kind in e["kinds"] and e["execution"]["name"] == execution:
                if e["best"] is None:
                    raise GainError(f"{self.source}: the tuning of {controller} on {kind} contours ({execution}) "
                                    "found no feasible gains")
                if self.point is not None:
                    e = {**e, "best": self._front_point(e)}
                return Gains(**e["best"]["gains"]), e["best"].get("v_min"), e
        have = sorted({f"{e['controller']}/{'+'.join(e['kinds'])}/{e['execution']['name']}" for e in self.entries})
        raise GainError(f"{self.source} has no tuned gains for {controller} on {kind} contours ({execution}); "
                        f"it has: {', '.join(have) or 'none'}")


    def _front_point(self, e) -> dict:
        """The point of ``e``'s front that :attr:`point` names."""
        key, value = self.point
        what = f"{self.source}: the tuning of {e['controller']} on {'+'.join(e['kinds'])} contours " \
               f"({e['execution']['name']})"
        if "front" not in e:
            pareto = setting("objective='pareto'", "--pareto")
            raise GainError(f"{what} has no Pareto front (tuned without {pareto}): #{key}= names a point of one")
        if key == "trial":
            match = [p for p in e["front"] if p["trial"] == value]
            if not match:
                raise GainError(f"{what} has no trial {value} on its front; its front's trials: "
                                f"{', '.join(str(p['trial']) for p in e['front'])}")
            return match[0]
        under = [p for p in e["front"] if p["torque_rms_Nm"] <= value]
        if not under:
            lowest = min(p["torque_rms_Nm"] for p in e["front"])
            raise GainError(f"{what} has no point of its front with an RMS torque <= {value:g} N m (the lowest "
                            f"is {lowest:.4g} N m)")
        return min(under, key=lambda p: (p["contour_error_mean_m"], p["trial"]))


def _check_entry(path, i, e):
    """An entry of a tuned-gains file, checked for the shape :meth:`TunedGains.lookup` reads (one error line)."""
    where = f"{path}: entries[{i}]"
    if not isinstance(e, dict):
        raise PdscError(f"{where} must be an object, got {type(e).__name__}")
    for key in ("controller", "kinds", "execution", "best"):
        if key not in e:
            raise PdscError(f"{where} has no {key!r}")
    if e["controller"] not in CONTROLLERS:
        raise PdscError(f"{where}: controller must be one of {', '.join(CONTROLLERS)}, got {e['controller']!r}")
    if not (isinstance(e["kinds"], list) and all(isinstance(k, str) for k in e["kinds"])):
        raise PdscError(f"{where}: kinds must be a list of contour kinds, got {e['kinds']!r}")
    if not (isinstance(e["execution"], dict) and isinstance(e["execution"].get("name"), str)):
        raise PdscError(f"{where}: execution must be an object with a \"name\", got {e['execution']!r}")
    best = e["best"]
    if best is None:
        return
    if not (isinstance(best, dict) and isinstance(best.get("gains"), dict)):
        raise PdscError(f"{where}: best must be null or an object with \"gains\", got {best!r}")
    try:
        Gains(**best["gains"])
    except (GainError, TypeError) as exc:
        raise PdscError(f"{where}: best.gains: {exc}") from None
    v_min = best.get("v_min")
    if v_min is not None and (isinstance(v_min, bool) or not isinstance(v_min, (int, float))):
        raise PdscError(f"{where}: best.v_min must be a number or null, got {v_min!r}")


def _cell(runs, contour) -> str:
    """A run's mean contour error (mm), or why it has none."""
    run = (runs or {}).get(contour)
    if run is None:
        return "-"
    if run.get("status") == "diverged":
        return f"div. {run['t_reached']:.3f} s"
    if run.get("status") not in ("ok", None):
        return str(run["status"])
    value = f"{run['contour_error_mean']:.4f}" if "contour_error_mean" in run else "-"
    return value


def comparison_table(entries, budget, seed, sampler) -> str:
    """Markdown: mean contour error (mm) per contour and controller, starting vs tuned gains, per execution
    model, with the lowest tuned value of each contour marked; then the gains themselves.

    A tuned cell is the best feasible trial's run; a starting cell is trial 0 (the
    starting gains), shown whether or not it was feasible.
    """
    executions = list(dict.fromkeys(e["execution"]["name"] for e in entries))
    contours = list(dict.fromkeys(c for e in entries for c in e["contours"]))
    by = {(e["controller"], c, e["execution"]["name"]): e for e in entries for c in e["contours"]}
    lines = [f"Mean contour error (mm); each controller tuned with {sampler.upper()}, {budget} trials per "
             f"(controller, contour kind, execution model), seed {seed}; **bold**: the lowest tuned value of the "
             "contour in that execution model. start = the paper's gains (trial 0); div. = diverged at that time.",
             "", "| contour | controller | " + " | ".join(f"{x}: start | {x}: tuned" for x in executions) + " |",
             "|---|---|" + "---|---|" * len(executions)]
    best = {}
    for c in contours:
        for x in executions:
            vals = [(by[(k, c, x)]["best"]["runs"][c]["contour_error_mean"], k) for k in CONTROLLERS
                    if (k, c, x) in by and by[(k, c, x)]["best"]]
            best[(c, x)] = min(vals)[1] if vals else None
    for c in contours:
        for k in CONTROLLERS:
            cells = []
            for x in executions:
                e = by.get((k, c, x))
                if e is None:
                    cells += ["-", "-"]
                    continue
                tuned = _cell(e["best"]["runs"], c) if e["best"] else "no feasible trial"
                cells += [_cell(e["start"]["runs"], c), f"**{tuned}**" if best[(c, x)] == k else tuned]
            lines.append(f"| {c} | {k} | " + " | ".join(cells) + " |")
    lines += ["", "Lowest tuned contour error: " + "; ".join(
        f"{x}: " + ", ".join(f"{c} {best[(c, x)] or 'none'}" for c in contours) for x in executions) + ".", ""]
    lines += ["Gains: start (the paper's) -> tuned.", "",
              "| controller | contours | execution | Kp | Kd | B | Ks | v_min |", "|---|---|---|---|---|---|---|---|"]

    def vec(v):
        return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
    for e in entries:
        s, b = e["start"], e["best"]
        cells = []
        for name in ("Kp", "Kd", "B", "Ks"):
            relevant = name in ("Kp", "Kd") or (name == "B" and e["controller"] in ("PSC", "PDSC")) or (
                name == "Ks" and e["controller"] == "PSC")
            cells.append(f"{vec(s['gains'][name])} -> {vec(b['gains'][name]) if b else '-'}" if relevant else "-")
        v_min = (f"{s['v_min']:.3g} -> {b['v_min']:.3g}" if b and e["controller"] in ("PDC-PD", "PDSC")
                 else "-")
        lines.append(f"| {e['controller']} | {'+'.join(e['contours'])} | {e['execution']['name']} | "
                     + " | ".join(cells) + f" | {v_min} |")
    return "\n".join(lines) + "\n"
