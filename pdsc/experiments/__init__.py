"""Experiments built on one case run: the study, parameter sweeps, gain tuning, the registry table, and their worker pools."""

__all__: list[str] = []
