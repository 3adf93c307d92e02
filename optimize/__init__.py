"""hexaflex design optimisation (optax loops over `mechanism` measures); computes no physics.

Modules:
    parametrization   unconstrained vectors <-> designs within stated bounds (`Parametrization`)

The measures, optimisers and the Pareto sweep are the optimisation issue's next steps.
"""

import jax


jax.config.update("jax_enable_x64", True)

from .parametrization import BOUNDS as BOUNDS, Parametrization as Parametrization  # noqa: E402
