"""The baselines, one module each: ``astar`` (the benchmark's human-blind A* on the true map),
``orca`` (RVO2's construction with oracle humans), ``orca_falcon`` (the benchmark's own ORCA),
``ppo`` (brax PPO policies). Each module's ``make(env) -> envs.policy.Policy`` builds it; the
registry of every method snmap runs is ``experiments.methods``.
"""

# Each baseline's numerics version: raise a module's with any change that alters what it does
# (a helper it shares with another, such as astar's path target, raises both). Points computed
# under another version are never loaded as results; tests/test_numerics.py fails when the
# committed reference episodes change while it stands.
NUMERICS = {"astar": 1, "orca": 1, "orca_falcon": 1, "ppo": 1}
