"""The report of a placement search that found nothing: the checks that failed, the closest candidates, what to try.

:func:`placement_error` tallies the :class:`~pdsc.motion.placement.checks.Failure`
of every candidate the search (:func:`pdsc.motion.placement.search.place_contour`)
checked by reason and returns the :class:`~pdsc.errors.PlacementError` it raises.
"""

from __future__ import annotations

from pdsc.errors import PlacementError, keyword, setting

__all__ = ["placement_error"]

_FEWER = {"pose": "position", "planar": "planar_position"}


def _hint(reason, kind, fixed_scale=False):
    """What to try when the check ``reason`` fails, in the caller's spelling (:func:`pdsc.errors.keyword`)."""
    fewer = None
    if kind in _FEWER:
        fewer = f"the {_FEWER[kind]!r} task ({keyword('task_kind', _FEWER[kind])})"
    plane = setting("plane_x=(x, y, z), plane_y=(x, y, z)", "--plane-x X Y Z --plane-y X Y Z")
    sep = setting(", ", " ")
    own_plane = (f"a plane of your own ({keyword('placement', 'given')}{sep}"
                 f"{keyword('origin', 'X Y Z', python_value='(x, y, z)')}{sep}{plane})")
    if reason.startswith(("beyond the reach", "full trajectory")):
        if fixed_scale:
            return (f"a smaller scale ({keyword('scale', 'S', python_value='...')}) or the search of the largest that "
                    f"fits ({setting('scale=None', 'without --scale')})")
        return f"a smaller contour ({keyword('max_scale', 'S', python_value='...')})"
    if reason.startswith("IK failed"):
        return own_plane
    if reason.startswith("joint limit"):
        return fewer or own_plane
    if reason.startswith("near a singularity"):
        return fewer or f"another plane ({plane})"
    return f"another master joint ({keyword('master', 'J', python_value='...')})"


def placement_error(robot, contour, kind, tried, failures, scales, fixed_scale=False, budget=None) -> PlacementError:
    """The report of a search that found nothing: checks most often failed, closest candidates, what to try.

    ``budget``: the search's budget of IK start guesses, where it stopped there (said after the first line).
    """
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
    tips = list(dict.fromkeys(_hint(r, kind, fixed_scale) for r in [c["reason"] for c in closest] + [t["reason"] for t in table]))
    lines = [(f"no placement of contour {contour.name!r} on {robot.name} ({kind} task, master "
              f"{robot.joint_names[robot.master]!r}): {tried} candidates failed, scales {min(scales):.3g}.."
              f"{max(scales):.3g}")]
    if budget is not None:
        lines.append(f"the search stopped at its budget of {budget} IK start guesses (PlacementSearch.max_guesses)")
    lines.append("checks failed most often (candidates), with an example:")
    lines += [f"  {t['reason']} ({t['count']}): {t['example']}" for t in table[:4]]
    if len(table) > 4:
        lines.append("  also " + ", ".join(f"{t['reason']} ({t['count']})" for t in table[4:]))
    if closest:
        lines.append("closest candidates (share of the path that passed the checks):")
        lines += [f"  {c['progress']:.0%}: {c['option']} -> {c['message']}" for c in closest]
    lines.append("try " + "; or ".join(tips))
    return PlacementError("\n".join(lines), contour.name, robot.name, tried, table, closest, tips)
