"""The paper's reported results, the reproduction beside them, and its report."""

__all__: list[str] = []
