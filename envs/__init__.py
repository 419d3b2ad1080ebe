"""envs: the synthetic social-navigation simulator (JAX, jit/vmap)."""

# The simulator's numerics version: raise it with any change that alters an episode's results
# (the scenes, the humans, the sensors, the metrics, the episode pool). Points computed under
# another version are never loaded as results (experiments.points); tests/test_numerics.py
# fails when the committed reference episodes change while it stands.
NUMERICS = 1
