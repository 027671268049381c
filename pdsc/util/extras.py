"""The optional dependencies of pdsc, grouped as the extras of ``pyproject.toml``.

pdsc itself needs Pinocchio, numpy, scipy, pandas and matplotlib. The rest is
optional and installed by an extra:

========== ============================ ==============================================
extra      modules                      needed by
========== ============================ ==============================================
``sweep``  ``dask.distributed``,        ``pdsc sweep`` (its ``results.parquet``;
           ``pyarrow``                  ``--scheduler`` needs dask)
``tune``   ``optuna``, ``cmaes``,       ``pdsc tune``, :func:`pdsc.tune`
           ``pyarrow``                  (``--sampler cmaes`` needs cmaes)
``viewer`` ``meshcat``, ``ipywidgets``  ``pdsc view``, ``pdsc study --meshcat/--html``,
                                        :meth:`pdsc.Run.show`
``all``    all of the above
========== ============================ ==============================================

:func:`require_extra` imports the modules a feature needs and, when one is missing,
raises :class:`~pdsc.errors.MissingExtraError` with the one line that says which
extra to install.
"""

from __future__ import annotations

import importlib

from pdsc.errors import MissingExtraError

__all__ = ["EXTRAS", "require_extra"]

#: The importable modules of each extra (the distributions of ``pyproject.toml``'s
#: ``[project.optional-dependencies]`` with the same name).
EXTRAS = {
    "sweep": ("dask.distributed", "pyarrow"),
    "tune": ("optuna", "cmaes", "pyarrow"),
    "viewer": ("meshcat", "ipywidgets"),
}


def require_extra(extra: str, *modules: str, feature: str | None = None) -> None:
    """Import ``modules`` (default: every module of ``extra``), or say which extra installs them.

    Parameters
    ----------
    extra : str
        A key of :data:`EXTRAS`.
    *modules : str
        The modules the feature imports; by default all of the extra's.
    feature : str, optional
        What needs them, for the message (default: ``"this feature"``).

    Raises
    ------
    MissingExtraError
        If one of the modules cannot be imported; its one-line message names the
        module and the ``pip install 'pdsc[EXTRA]'`` command.

    Examples
    --------
    >>> require_extra("tune", "optuna")   # installed: returns nothing
    """
    if extra not in EXTRAS:
        raise ValueError(f"unknown extra {extra!r}; the extras are {', '.join(EXTRAS)}")
    for name in modules or EXTRAS[extra]:
        try:
            importlib.import_module(name)
        except ImportError:
            raise MissingExtraError(f"{feature or 'this feature'} needs the optional dependency {name.split('.')[0]!r}, "
                                    f"which is not installed: pip install 'pdsc[{extra}]'") from None
