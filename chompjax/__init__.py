"""chompjax: JAX CHOMP planner for inserting elastic rings onto cylinders."""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
