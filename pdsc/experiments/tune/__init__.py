"""Gain tuning with Optuna: the search space, the search and the files of tuned gains."""

__all__: list[str] = []
