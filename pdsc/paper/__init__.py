"""The paper's reported results, the reproduction beside them, and its report."""
