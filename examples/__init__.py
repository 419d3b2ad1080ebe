"""Examples of methods of one's own, evaluated with ``snmap evaluate --methods package.module:factory``
(docs/own_method.md)."""
