"""ecs: extrinsic contact servoing on the robot PC.

Importing this package pulls in nothing heavy: it imports neither the twin (ecs_twin, mujoco) nor training
(ecs_train, torch), so the robot PC runs with the base install only (the import contracts in setup.cfg).
"""

__version__ = "0.1.0"
