"""Putting a contour into an arm's workspace: scaling it, placing its plane, checking the placement, searching for one.

The modules, in the order the data flows through them:

- :mod:`~pdsc.motion.placement.scaling`: a contour scaled about its centre;
- :mod:`~pdsc.motion.placement.workspace`: the arm's geometry (home angles,
  joint axes, the default plane, reach, effective joint limits);
- :mod:`~pdsc.motion.placement.checks`: the checks a placed contour must pass;
- :mod:`~pdsc.motion.placement.candidates`: the planes, centres, tools and
  elbows the search tries;
- :mod:`~pdsc.motion.placement.report`: the report of a search that found nothing;
- :mod:`~pdsc.motion.placement.search`: the search itself
  (:func:`~pdsc.motion.placement.search.place_contour`), the check of a given
  placement and their settings and result.

The package itself exports nothing: import each name from the module that defines it.
"""

__all__: list[str] = []
