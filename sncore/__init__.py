"""sncore: the SocialNav-Map method as pure, jit- and vmap-able JAX functions."""

__version__ = "0.1.0"

# SocialNav-Map's numerics version (every variant, SocialNav-Map+ included): raise it with any
# change that alters what the policy does. Points computed under another version are never
# loaded as results (experiments.points); tests/test_numerics.py fails when the committed
# reference episodes change while it stands.
NUMERICS = 1
