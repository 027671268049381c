"""Argument types shared by several ``pdsc`` commands."""


def master_joint(text):
    """``--master``: an integer is an index into the joint velocities, anything else a joint name."""
    try:
        return int(text)
    except ValueError:
        return text
