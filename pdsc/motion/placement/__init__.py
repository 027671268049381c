"""Putting a contour into an arm's workspace: the search (:mod:`pdsc.motion.placement.search`) and the checks a placed contour must pass (:mod:`pdsc.motion.placement.checks`)."""
