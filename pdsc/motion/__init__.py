"""The desired motion: contours, their placement in the arm's workspace, joint trajectories and position-domain references."""

__all__: list[str] = []
