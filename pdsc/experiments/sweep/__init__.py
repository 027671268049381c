"""Parameter sweeps over the closed loop: the spec, the store, the driver, and one run's execution."""

__all__: list[str] = []
