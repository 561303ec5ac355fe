"""ecs: extrinsic contact servoing on the robot PC.

Importing this package pulls in nothing heavy; in particular no module outside ecs_runtime.sim imports mujoco or
torch, so the robot PC runs with the base install only.
"""

__version__ = "0.1.0"
