"""envs: the synthetic social-navigation simulator (JAX, jit/vmap)."""
