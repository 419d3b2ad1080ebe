"""The robot's depth camera as the method and the simulator both assume it unless told otherwise:
the released code's camera at half its resolution (80 x 60 keeps a 256-episode step fast; the
released code renders 160 x 120), level, 0.88 m above the floor, returns up to 5 m."""

WIDTH = 80  # pixels
HEIGHT = 60
HFOV_DEG = 79.0
HEIGHT_M = 0.88
TILT_DEG = 0.0  # downward tilt
MAX_DEPTH_M = 5.0
