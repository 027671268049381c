"""The report of a placement search that found nothing: the checks that failed, the closest candidates, what to try.

:func:`placement_error` tallies the :class:`~pdsc.motion.placement.checks.Failure`
of every candidate the search (:func:`pdsc.motion.placement.search.place_contour`)
checked by reason and returns the :class:`~pdsc.errors.PlacementError` it raises.
"""

from __future__ import annotations

from pdsc.errors import PlacementError

__all__ = ["placement_error"]

_FEWER = {"pose": "position", "planar": "planar_position"}


def _hint(reason, kind):
    """What to try when the check ``reason`` fails."""
    fewer = f"the {_FEWER[kind]!r} task (--task {_FEWER[kind]})" if kind in _FEWER else None
    if reason.startswith(("beyond the reach", "full trajectory")):
        return "a smaller contour (--max-scale)"
    if reason.startswith("IK failed"):
        return "a plane of your own (--placement given --origin X Y Z --plane-x ... --plane-y ...)"
    if reason.startswith("joint limit"):
        return fewer or "a plane of your own (--placement given --origin X Y Z ...)"
    if reason.startswith("near a singularity"):
        return fewer or "another plane (--plane-x ... --plane-y ...)"
    return "another master joint (--master)"


def placement_error(robot, contour, kind, tried, failures, scales) -> PlacementError:
    """The report of a search that found nothing: checks most often failed, closest candidates, what to try."""
    tally = {}
    for f in failures:
        tally.setdefault(f.reason, []).append(f)
    ranked = sorted(tally.items(), key=lambda kv: -len(kv[1]))
    table = [{"reason": r, "count": len(fs), "example": str(fs[0]), "example_option": fs[0].option}
             for r, fs in ranked]
    closest, seen = [], set()
    for f in sorted(failures, key=lambda f: -f.progress):
        if f.reason not in seen and len(closest) < 3 and f.progress > 0:
            seen.add(f.reason)
            closest.append({"progress": round(float(f.progress), 3), "option": f.option, "reason": f.reason,
                            "message": str(f)})
    tips = list(dict.fromkeys(_hint(r, kind) for r in [c["reason"] for c in closest] + [t["reason"] for t in table]))
    lines = [(f"no placement of contour {contour.name!r} on {robot.name} ({kind} task, master "
              f"{robot.joint_names[robot.master]!r}): {tried} candidates failed, scales {min(scales):.3g}.."
              f"{max(scales):.3g}"), "checks failed most often (candidates), with an example:"]
    lines += [f"  {t['reason']} ({t['count']}): {t['example']}" for t in table[:4]]
    if len(table) > 4:
        lines.append("  also " + ", ".join(f"{t['reason']} ({t['count']})" for t in table[4:]))
    if closest:
        lines.append("closest candidates (share of the path that passed the checks):")
        lines += [f"  {c['progress']:.0%}: {c['option']} -> {c['message']}" for c in closest]
    lines.append("try " + "; or ".join(tips))
    return PlacementError("\n".join(lines), contour.name, robot.name, tried, table, closest, tips)
