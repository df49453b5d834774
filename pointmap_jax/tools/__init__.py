"""Command-line tools: `python -m pointmap_jax.tools.<name> --help`."""
