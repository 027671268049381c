"""A study's settings by one name each: the keywords of :func:`pdsc.run` and :func:`pdsc.compare`,
which are the long options of ``pdsc study`` and ``pdsc view``.

:class:`~pdsc.experiments.config.StudyConfig` groups its settings in objects
(``solver=SolverOptions(rtol=...)``, ``floor=MasterRateFloor(v_min=...)``). The
keywords here name one setting each, as its option does on the command line
(``rtol=1e-8`` is ``--rtol 1e-8``, ``v_min=0.02`` is ``--v-min 0.02``):
:func:`study_config` sets them in the group they belong to and builds the
configuration. The command line builds its configuration with it too, from the
options' values under their keyword names, so that an option and its keyword are
one setting by construction; ``tests/test_cli_keywords.py`` checks that every
option is spelled as its keyword.

Keywords beside the fields of :class:`~pdsc.experiments.config.StudyConfig`:

``rtol``, ``atol``, ``method``, ``engine``, ``rate``
    :class:`~pdsc.sim.engine.SolverOptions` ``rtol``, ``atol``, ``method``, ``engine``,
    ``zoh_rate`` (the controller sampled at ``rate`` Hz behind a zero-order hold).
``v_min``
    :class:`~pdsc.control.laws.MasterRateFloor` ``v_min`` (rad/s).
``elbow``, ``ik_engine``
    :class:`~pdsc.motion.trajectory.IKOptions` ``elbow`` (+1 or -1) and ``engine``.
``friction_smoothing``, ``stribeck_form``
    :class:`~pdsc.model.friction.StribeckFriction` ``v_smooth`` and ``stribeck_form``;
    ``friction=False`` is a plant without friction.
``scale``, ``max_scale``, ``min_scale``, ``duration_power``
    :class:`~pdsc.motion.placement.search.PlacementSearch` fields of the same names.
``origin``, ``plane_x``, ``plane_y``
    The contour's plane: its origin and the world directions of its x and y axes
    (``plane_y`` is made orthogonal to ``plane_x``); with ``placement="given"`` the
    plane used as it is.
``omega_n``, ``zeta``, ``max_static_error``, ``sync_gain``, ``ks_ratio``
    :class:`~pdsc.control.gain_rule.GainRule` ``omega_n``, ``zeta``,
    ``max_static_error`` (0 or None: no floor), ``B`` and ``ks_ratio``.
``gain_source``
    Also ``"tuned"`` or ``"tuned:FILE"``: the gains of a file of ``pdsc tune``
    (default file :data:`DEFAULT_TUNED`), checked for every run before the first.
"""

from __future__ import annotations

from dataclasses import MISSING, fields, replace

import numpy as np

from pdsc.errors import PdscError, keyword, setting
from pdsc.experiments.config import StudyConfig
from pdsc.model.friction import NoFriction, StribeckFriction
from pdsc.model.kinematics import Placement, Task
from pdsc.util.validation import options_of

__all__ = ["DEFAULT_TUNED", "NESTED", "PLANE", "KEYWORDS", "study_config"]

#: The file of ``gain_source="tuned"`` (``--gain-source tuned``).
DEFAULT_TUNED = "results/tune/gains.json"

#: keyword -> (field of StudyConfig, field of that field's settings object).
NESTED = {
    "method": ("solver", "method"), "rtol": ("solver", "rtol"), "atol": ("solver", "atol"),
    "engine": ("solver", "engine"), "rate": ("solver", "zoh_rate"),
    "v_min": ("floor", "v_min"),
    "elbow": ("ik", "elbow"), "ik_engine": ("ik", "engine"),
    "friction_smoothing": ("friction", "v_smooth"), "stribeck_form": ("friction", "stribeck_form"),
    "scale": ("placement_search", "scale"), "max_scale": ("placement_search", "max_scale"),
    "min_scale": ("placement_search", "min_scale"), "duration_power": ("placement_search", "duration_power"),
    "omega_n": ("gain_rule", "omega_n"), "zeta": ("gain_rule", "zeta"),
    "max_static_error": ("gain_rule", "max_static_error"), "sync_gain": ("gain_rule", "B"),
    "ks_ratio": ("gain_rule", "ks_ratio"),
}

#: The keywords of the contour's plane.
PLANE = ("origin", "plane_x", "plane_y")

_FIELDS = {f.name: f for f in fields(StudyConfig)}

#: Every keyword :func:`study_config` takes: the fields of StudyConfig, :data:`NESTED` and :data:`PLANE`.
KEYWORDS = tuple(sorted(set(_FIELDS) | set(NESTED) | set(PLANE)))


def _default(name):
    f = _FIELDS[name]
    return f.default if f.default is not MISSING else f.default_factory()


def _rotation(plane_x, plane_y):
    """The rotation whose columns are the plane's x, y (orthogonalised) and normal directions."""
    e1, e2 = (np.asarray(v, dtype=float).reshape(-1) for v in (plane_x, plane_y))
    if e1.shape != (3,) or e2.shape != (3,) or not (np.all(np.isfinite(e1)) and np.all(np.isfinite(e2))):
        raise PdscError(f"{keyword('plane_x')} and {keyword('plane_y')} are finite 3-vectors, got "
                        f"{list(np.ravel(plane_x))} and {list(np.ravel(plane_y))}")
    if np.linalg.norm(e1) == 0 or np.linalg.norm(e2) == 0:
        raise PdscError(f"{keyword('plane_x')} and {keyword('plane_y')} must be non-zero vectors")
    e1 = e1 / np.linalg.norm(e1)
    e2 = e2 - (e2 @ e1) * e1
    if np.linalg.norm(e2) < 1e-9:
        raise PdscError(f"{keyword('plane_y')} {list(plane_y)} is parallel to {keyword('plane_x')} {list(plane_x)}")
    e2 = e2 / np.linalg.norm(e2)
    return tuple(map(tuple, np.column_stack([e1, e2, np.cross(e1, e2)]).tolist()))


def _friction(options):
    """``friction=True/False`` as the plant's friction, then its own keywords set in it."""
    friction = options.get("friction", _default("friction"))
    if friction is True:
        friction = _default("friction")
    elif friction is False or friction is None:
        friction = NoFriction()
    for key in ("friction_smoothing", "stribeck_form"):
        if key not in options:
            continue
        value = options.pop(key)
        attr = NESTED[key][1]
        if isinstance(friction, NoFriction):
            if value != getattr(StribeckFriction, attr):
                raise PdscError(f"{keyword(key, value)} sets the friction of a plant without friction "
                                f"({setting('friction=False', '--no-friction')}); give one or the other")
            continue
        friction = replace(options_of("friction", friction, StribeckFriction), **{attr: value})
    options["friction"] = friction


def _plane(options):
    """``origin``, ``plane_x``, ``plane_y`` into the placement search (and, with a given placement, its task)."""
    origin, plane_x, plane_y = (options.pop(k, None) for k in PLANE)
    if (plane_x is None) != (plane_y is None):
        raise PdscError(f"give both {keyword('plane_x')} and {keyword('plane_y')} (or neither)")
    rotation = _rotation(plane_x, plane_y) if plane_x is not None else None
    origin = None if origin is None else tuple(float(v) for v in origin)
    if rotation is None and origin is None:
        return
    search = options_of("placement_search", options.get("placement_search", _default("placement_search")),
                        type(_default("placement_search")))
    options["placement_search"] = replace(search, rotation=rotation or search.rotation,
                                          origin=origin or search.origin)
    if options.get("placement") == "given":
        if "task" in options:
            raise PdscError(f"the plane is given twice: by {keyword('task')} and by {keyword('origin')} / "
                            f"{keyword('plane_x')} / {keyword('plane_y')}; give one")
        default = Placement()
        options["task"] = Task("planar", Placement(origin or default.origin, rotation or default.rotation))


def _tuned(options):
    """``gain_source="tuned[:FILE]"``: the tuned gains of FILE, which replace every other source."""
    source = options.get("gain_source")
    if not (isinstance(source, str) and (source == "tuned" or source.startswith("tuned:"))):
        return
    from pdsc.experiments.tune.files import TunedGains
    path = source[len("tuned:"):] if ":" in source else DEFAULT_TUNED
    if not path:
        raise PdscError(f"{keyword('gain_source', 'tuned:')} needs a file after the colon (or plain 'tuned')")
    options["tuned"], options["gain_source"] = TunedGains.load(path), "auto"


def study_config(**settings) -> StudyConfig:
    """The :class:`~pdsc.experiments.config.StudyConfig` of ``settings``: its fields and the flat settings.

    Parameters
    ----------
    **settings
        Fields of StudyConfig and the keywords of this module (:data:`KEYWORDS`); a
        flat keyword replaces its field in the settings object given (or the default one).

    Raises
    ------
    PdscError
        For an unknown keyword or a bad value, naming it as the caller spells it.

    Examples
    --------
    >>> config = study_config(rtol=1e-8, v_min=0.02, scale=0.5)
    >>> config.solver.rtol, config.floor.v_min, config.placement_search.scale
    (1e-08, 0.02, 0.5)
    """
    options = dict(settings)
    unknown = sorted(set(options) - set(KEYWORDS))
    if unknown:
        raise PdscError(f"unknown option(s) {', '.join(unknown)}; choose from {', '.join(KEYWORDS)}")
    if options.get("max_static_error") == 0:
        options["max_static_error"] = None       # no floor on the static error
    _friction(options)
    _plane(options)
    _tuned(options)
    for key, (name, attr) in NESTED.items():
        if key in options:
            value = options.pop(key)
            base = options.get(name, _default(name))
            options[name] = replace(options_of(name, base, type(_default(name))), **{attr: value})
    config = StudyConfig(**options)
    if config.tuned is not None:  # every run's entry checked before the first run
        from pdsc.motion.contours import paper_contour
        for controller in (c for c in config.controllers if isinstance(c, str)):
            for kind in dict.fromkeys((paper_contour(c) if isinstance(c, str) else c).kind for c in config.contours):
                config.tuned.lookup(controller, kind, config.execution_name)
    return config
