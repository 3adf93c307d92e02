"""hexaflex design optimisation (optax loops over `mechanism` measures), its figures and an
interactive design explorer. No model of its own: every solve, stress and workspace is
`mechanism`'s; this package builds objectives, loops, figures and the widget on them.

Module map (module: the concept it holds):
    parametrization   unconstrained vectors <-> designs within stated bounds (`Parametrization`)
    objectives        a design's measures: stress-limited workspace, correction magnitude, the
                      constraints (stress, stiffness, deflection, conditioning, clearances,
                      margins), the loop and fine estimators
    optimizer         the augmented Lagrangian driven from the host: optax L-BFGS (weak Wolfe
                      line search) / Adam, history, checkpoints and resume, failed solves
                      rejected
    certification     constraints over the whole claimed workspace: worst poses by projected
                      ascent, the exchange method's active set, certificates of designs
                      (`certify`, `certified_limits`)
    pareto            the epsilon-constraint sweep, the non-dominated filter, the hypervolume
    baselines         NSGA-II (pymoo) and CMA-ES (cma) on the same evaluator (optional extra)
    plot              the optimiser's figures: a run's history, workspace-correction fronts
    study             the full study's committed design and front (`committed_study`)
    explorer          the design explorer widget: controls -> redrawn mechanism, section,
                      correction map, hinge stresses (`widget()`: ipywidgets, the notebooks extra)
"""

import mechanism  # noqa: F401  (turns on float64 in JAX: its one place)

from . import certification, objectives, optimizer, pareto  # noqa: E402, F401
from .certification import certified_limits as certified_limits, certify as certify  # noqa: E402
from .optimizer import Problem as Problem, Settings as Settings, optimize as optimize  # noqa: E402
from .parametrization import BOUNDS as BOUNDS, Parametrization as Parametrization  # noqa: E402
