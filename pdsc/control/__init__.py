"""The controllers: the four laws, the gain rule for other arms, the sampled-PD stability limits, and the stability theorem."""

__all__: list[str] = []
