import jax


jax.config.update("jax_enable_x64", True)  # every check runs in float64
jax.config.update("jax_numpy_rank_promotion", "raise")
