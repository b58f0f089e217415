"""chompjax: JAX CHOMP planner for inserting elastic rings onto cylinders.

Importing chompjax switches on float64 (``jax_enable_x64``) and, unless the user has
chosen one, JAX's persistent compilation cache in ``$CHOMPJAX_CACHE_DIR`` (default
``~/.cache/chompjax/xla``), so a second ``chompjax plan`` or ``chompjax sweep`` starts
without recompiling the step planner.
"""

import os

import jax

jax.config.update("jax_enable_x64", True)
if not jax.config.jax_compilation_cache_dir and os.environ.get("CHOMPJAX_CACHE_DIR") != "":
    _cache = os.environ.get("CHOMPJAX_CACHE_DIR") or os.path.join(
        os.path.expanduser("~"), ".cache", "chompjax", "xla")
    try:
        os.makedirs(_cache, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", _cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    except OSError:  # a read-only home: run without the cache
        pass

__version__ = "0.1.0"
