"""The one import of the compiled module :mod:`pdsc._native`, for the whole package.

``native`` is the module, or None where it cannot be imported (a broken install);
``import_error`` then holds why. Each user of the compiled code asks here and keeps
its own pure-Python path for that case, so that pdsc still runs, slower, without it.
"""

from __future__ import annotations

import gc

__all__ = ["native", "import_error", "has", "leave_to_exit"]

try:
    import pdsc._native as native
    import_error = None
except ImportError as exc:  # pragma: no cover - a broken install
    native = None
    import_error = exc


def has(name: str) -> bool:
    """Whether the compiled module is there and defines ``name`` (a class or function)."""
    return native is not None and hasattr(native, name)


def leave_to_exit() -> None:
    """Leave every object of an ending process to the operating system (``gc.freeze``), quietly.

    A process that is about to end need not walk its objects in the interpreter's last
    garbage collections; frozen, the ones in reference cycles are never freed, and
    nanobind would report the compiled module's among them as leaked ("likely caused by a
    reference counting issue") although nothing is wrong. Its report is turned off first.
    """
    if native is not None and hasattr(native, "set_leak_warnings"):
        native.set_leak_warnings(False)
    gc.freeze()
