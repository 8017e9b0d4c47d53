"""The physics: the UR5e from primitives, tools, the desk scenes and their parameters.

The tasks' environments, which add the control stack, are in `core.envs`.
"""
