"""Process setup shared by the command-line entry points (train.py, eval.py, the collector, the study runner,
the server): logging that reaches the console, and JAX's persistent compilation cache.

The cache keeps compiled programs on disk, so a second run of a command (a resumed study, an evaluation after
training, a restarted server) skips most compilation: the kitchen's MJX programs take 30-60 s each to compile on
a CPU. It lives in `$POINTMAP_CACHE/xla` (default `~/.cache/pointmap_jax/xla`); an explicit
`JAX_COMPILATION_CACHE_DIR` wins.
"""

import logging
import os
import pathlib


def setup(level: int = logging.INFO) -> None:
    # force: imported libraries (absl, TFDS) may have installed a root handler already, which would make a plain
    # basicConfig a no-op and drop every INFO line
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s", force=True)
    # INFO from this project only: JAX, orbax and TFDS (through absl) log at INFO on every backend probe,
    # checkpoint and dataset open, which would bury the progress lines; their warnings still show
    for name in ("pointmap_jax", "configs", "benchmarks", "__main__"):
        logging.getLogger(name).setLevel(level)
    import jax

    if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        root = pathlib.Path(os.environ.get("POINTMAP_CACHE", pathlib.Path.home() / ".cache" / "pointmap_jax"))
        jax.config.update("jax_compilation_cache_dir", str(root / "xla"))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
