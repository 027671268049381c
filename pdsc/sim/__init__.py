"""The closed loop: the plant with any controller, on the Python or the compiled engine, its perturbations and its error metrics."""

__all__: list[str] = []
