"""pdsc: position domain synchronization control (Ouyang & Pano, ASME JDSMC 2014) on Pinocchio.

The public API, in a flat namespace (see :mod:`pdsc.api`)::

    import pdsc
    arm = pdsc.load_robot("planar_3r")          # a registry name, a URDF path or a pinocchio.Model
    run = pdsc.run(arm, "zigzag", "PDSC")       # one closed-loop run -> pdsc.Run
    study = pdsc.compare(arm)                   # contours x controllers -> pdsc.Study
    pdsc.check(arm)                             # properties P1-P3 of the dynamics
    best = pdsc.tune("PDSC", ["zigzag"])        # gains searched with Optuna -> pdsc.experiments.tune.search.TuneResult

The modules of the package (``pdsc.model.robot``, ``pdsc.control.laws``, ``pdsc.experiments.study``,
``pdsc.viz``, ...) are its documented submodules, one per step of the data flow;
``docs/layout.md`` lists them. Importing ``pdsc`` loads none of them: the names below are
imported on first use.
"""

from __future__ import annotations

__all__ = ["load_robot", "run", "compare", "check", "Run", "Study", "Contour", "Controller", "read_contour_csv"]
# The gain search (pdsc.experiments.tune.search), imported on first use like the rest.
_GAIN_SEARCH = ("tune", "TuneResult", "ExecutionModel", "Objective", "SearchSpace", "ZohLimits")


def __getattr__(name):
    # Pinocchio, SciPy and the rest load on first use, so that `import pdsc` stays fast.
    if name in __all__:
        from pdsc import api
        return getattr(api, name)
    if name in _GAIN_SEARCH:
        from pdsc.experiments.tune import search as gain_search
        return getattr(gain_search, name)
    if name == "__version__":
        import importlib.metadata
        try:
            return importlib.metadata.version("pdsc")
        except importlib.metadata.PackageNotFoundError:   # a checkout on sys.path, not installed
            return "unknown"
    raise AttributeError(f"module 'pdsc' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(_GAIN_SEARCH))
