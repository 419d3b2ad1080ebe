"""The discrete action space shared by the method and the simulator (Habitat's codes).

The one definition of the four actions: ``sncore.planner`` returns them, ``envs.env`` steps them,
the baselines and the NumPy reference use them. ``envs`` imports from ``sncore`` only this module,
the solver (``sncore.eikonal``), the shared field rules (``sncore.fields``) and the camera's
defaults (``sncore.camera``).
"""

STOP, FORWARD, LEFT, RIGHT = 0, 1, 2, 3
N_ACTIONS = 4

__all__ = ["FORWARD", "LEFT", "N_ACTIONS", "RIGHT", "STOP"]
