"""Utilities every stage may use: the compiled module's loader, value checks, progress bars, stacked linear algebra."""

__all__: list[str] = []
