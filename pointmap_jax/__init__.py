"""pointmap_jax: VLA policies on RGB + robot-centric pointmaps, in JAX."""

__version__ = "0.1.0"
