"""experiments: the snmap command-line entry points."""
