"""The one import of the compiled module :mod:`pdsc._native`, for the whole package.

``native`` is the module, or None where it cannot be imported (a broken install);
``import_error`` then holds why. Each user of the compiled code asks here and keeps
its own pure-Python path for that case, so that pdsc still runs, slower, without it.
"""

from __future__ import annotations

__all__ = ["native", "import_error", "has"]

try:
    import pdsc._native as native
    import_error = None
except ImportError as exc:  # pragma: no cover - a broken install
    native = None
    import_error = exc


def has(name: str) -> bool:
    """Whether the compiled module is there and defines ``name`` (a class or function)."""
    return native is not None and hasattr(native, name)
