"""hexaflex mechanism models: design data, rigid kinematics, workspace.

Importing this package turns on float64 in JAX (`jax_enable_x64`): every model here is float64.
"""

import jax


jax.config.update("jax_enable_x64", True)

from . import (  # noqa: E402
    beam, design, equilibrium, frame, geometry, kinematics, limb, linalg, newton, reference,
    rotation, section, units, workspace,
)
from .design import Design as Design, Material as Material  # noqa: E402
from .design import paper_design as paper_design, stack_designs as stack_designs  # noqa: E402
from .kinematics import (  # noqa: E402
    ForwardKinematics as ForwardKinematics,
    condition_number as condition_number,
    jacobian as jacobian,
    rigid_fk as rigid_fk,
    rigid_ik as rigid_ik,
    within_stroke as within_stroke,
)
from .newton import NewtonConfig as NewtonConfig  # noqa: E402
from .units import pose_from_degrees as pose_from_degrees, pose_to_degrees as pose_to_degrees  # noqa: E402
from .workspace import (  # noqa: E402
    Workspace as Workspace,
    workspace_volume as workspace_volume,
    workspace_volume_monte_carlo as workspace_volume_monte_carlo,
)
from .equilibrium import (  # noqa: E402
    Equilibrium as Equilibrium,
    SolverConfig as SolverConfig,
    linear_forward as linear_forward,
    linear_inverse as linear_inverse,
    platform_stiffness as platform_stiffness,
    stiffness_at as stiffness_at,
    solve_forward as solve_forward,
    solve_inverse as solve_inverse,
)
