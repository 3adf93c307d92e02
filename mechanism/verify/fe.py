"""The mechanism in independent finite-element codes, OpenSees and CalculiX: export, solve, read.

Both models mesh each limb as `limb.limb_mesh` does (straight at home, `Design` mesh sizes), clamp
it to its slider and join its platform end to a centre node by a stiff spoke (the rigid platform:
exact for finite rotations, unlike OpenSees' rigidLink); the sliders are imposed displacements
along a_i, the platform wrench a load on the centre node, and the analysis is static with
geometric nonlinearity. The pose is read back from node positions: the centre node's and a
rotation fitted to the six platform ends (Kabsch), never from accumulated rotation dofs.

- OpenSees (`openseespy`; Debian libblas3 and liblapack3): elasticBeamColumn elements with
  Corotational transformations, Euler-Bernoulli and with a linear local strain (compare with our
  `model=beam.PLAIN_COROTATIONAL`). `opensees_script` writes the model as a runnable Python script.
  `opensees_modes`: the eigenvalue (modal) analysis of that model's tangent at its static
  equilibrium, with the limbs' consistent masses and the platform as a rigid disc.
- CalculiX (`ccx`, Debian calculix-ccx): B32R beams of circular section, `*STATIC` with NLGEOM.
  CalculiX expands every beam into 20-node bricks (one quadratic face per circular section), which
  is not beam theory: `experiments.verify_fe` measures the gap on a single hinge. `calculix_deck`
  is a complete input deck (run it by hand with `ccx -i name`).

The FE-driven inverse (`fe_inverse`) iterates the six slider inputs on full FE solves.

This module gathers the three that hold them: `fe_model` (the mesh, the results, the inverse),
`opensees` and `calculix`.
"""

from .calculix import (  # noqa: F401
    CALCULIX_TIMEOUT_S as CALCULIX_TIMEOUT_S,
    STUB_LENGTH as STUB_LENGTH,
    calculix_available as calculix_available,
    calculix_deck as calculix_deck,
    calculix_forward as calculix_forward,
    calculix_hinge_gap as calculix_hinge_gap,
    read_dat_blocks as read_dat_blocks,
    run_ccx as run_ccx,
)
from .fe_model import (  # noqa: F401
    SPOKE_STIFFNESS as SPOKE_STIFFNESS,
    FEModes as FEModes,
    FESolution as FESolution,
    error_ratio as error_ratio,
    fe_inverse as fe_inverse,
)
from .opensees import (  # noqa: F401
    opensees_available as opensees_available,
    opensees_forward as opensees_forward,
    opensees_forward_many as opensees_forward_many,
    opensees_modes as opensees_modes,
    opensees_script as opensees_script,
)
