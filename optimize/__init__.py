"""hexaflex design optimisation (optax loops over `mechanism` measures).

Nothing is exported yet: the optimisation issues build this package on top of `mechanism`.
"""

import jax


jax.config.update("jax_enable_x64", True)
