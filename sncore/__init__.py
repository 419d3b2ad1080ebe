"""sncore: the SocialNav-Map method as pure, jit- and vmap-able JAX functions."""

__version__ = "0.1.0"
