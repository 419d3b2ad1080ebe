"""The baselines, one module each: ``astar`` (the benchmark's human-blind A* on the true map),
``orca`` (RVO2's construction with oracle humans), ``orca_falcon`` (the benchmark's own ORCA),
``ppo`` (brax PPO policies). Each module's ``make(env) -> envs.policy.Policy`` builds it; the
registry of every method snmap runs is ``experiments.methods``.
"""
