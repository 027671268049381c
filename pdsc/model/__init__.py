"""The arm: URDF checks and generation, the Pinocchio robot, its kinematics, dynamics, friction and properties P1-P3."""

__all__: list[str] = []
