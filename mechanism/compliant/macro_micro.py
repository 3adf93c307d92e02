"""Macro-micro positioning: the sliders set by a macro law, the strut PZTs for what is left.

The paper's platform is a dual mechanism: the sliders (6-PSS) move it by millimetres to within
micrometres, and a PZT in each strut (6-SPS) takes it the rest of the way. `solve_macro_micro`
sets the sliders by one of three macro laws, then solves the full nonlinear beam model with the
load for the six extensions that put the platform exactly on the target (`solve_micro`), and
checks what it reached by solving the loaded forward problem with both inputs
(`solve_forward`):

    rigid      rigid IK: the macro stage ignores the compliance, and the micro stage absorbs
               the paper's "corrected values" (the PZT stroke it needs is mapped by
               `experiments.micro_stage`);
    linear     rigid IK corrected for the load by the paper's linear stiffness model
               (`linear_model.linear_inverse`: its inputs under the load less its inputs
               without, a correction that the linear model makes the same at every pose): what
               is left is the compliance's dependence on the pose;
    compliant  the nonlinear compliant inverse (`solve_inverse`): in the model nothing is left
               (the extensions come out zero to the solver's tolerance), so the PZT stroke is
               free for what the model does not hold.
"""

import jax
import jax.numpy as jnp

from ..beams.beam import BeamModel
from ..core import batching, pytree
from ..core.newton import SolverConfig
from ..core.rotation import euler_to_matrix, log_so3
from ..core.solution import SOLVER_FAILURES, Solution
from ..design import Design
from ..kinematics import rigid_ik
from .equilibrium import solve_forward, solve_inverse, solve_micro
from .linear_model import linear_inverse


MACROS = ("rigid", "linear", "compliant")


@pytree.dataclass
class MacroMicro(Solution):
    """A macro-micro positioning (batched like the poses). The statistics of
    `solution.Solution` are the micro solve's (`residual` in N, N*mm), with the check's and the
    macro law's solver bits joined into `result` and `converged`; `result` carries
    OUTSIDE_EXTENSION where the PZTs cannot make the extensions, OUTSIDE_STROKE where the sliders
    cannot make the inputs and UNREACHABLE where rigid IK has no real solution at the target.

    Attributes:
        inputs: Slider inputs set by the macro law, mm (6,).
        extensions: Strut PZT extensions, mm (6,).
        pose: The pose the loaded forward solve reaches with both, [mm, rad] (6,).
        pose_error: Reached less target: centre translation (3,) mm and the rotation vector of
            R_target^T R_reached (3,) rad.
        macro: The macro law (static).
    """

    inputs: jax.Array
    extensions: jax.Array
    pose: jax.Array
    pose_error: jax.Array
    macro: str = pytree.static_field("rigid")

    @property
    def translation_error(self):
        """|pose_error[:3]|, mm."""
        return jnp.linalg.norm(self.pose_error[..., :3], axis=-1)

    @property
    def rotation_error(self):
        """|pose_error[3:]|, rad."""
        return jnp.linalg.norm(self.pose_error[..., 3:], axis=-1)


def pose_error(reached, target):
    """Reached less target pose, (..., 6): translation in mm and the rotation vector of
    R_target^T R_reached in rad."""
    reached, target = jnp.asarray(reached), jnp.asarray(target)
    flat = jnp.reshape(jnp.stack(jnp.broadcast_arrays(reached, target)), (2, -1, 6))
    rot = jax.vmap(lambda a, b: log_so3(euler_to_matrix(b[3:]).T @ euler_to_matrix(a[3:])))(
        flat[0], flat[1])
    out = jnp.concatenate([flat[0, :, :3] - flat[1, :, :3], rot], axis=-1)
    return jnp.reshape(out, jnp.shape(reached))


_pose_error = batching.jit(pose_error)


def macro_inputs(design: Design, pose, load=None, macro: str = "rigid",
                 config: SolverConfig = SolverConfig(), model: BeamModel = BeamModel()):
    """The slider inputs (mm, (..., 6)) that the macro law `macro` (`MACROS`) sets for `pose`
    under `load`, and its solver bits (int32, (...); zero but for the compliant inverse)."""
    if macro not in MACROS:
        raise ValueError(f"macro must be one of {MACROS}, got {macro!r}")
    if macro == "rigid":
        inputs = rigid_ik(design, pose)[0]
        return inputs, jnp.zeros(jnp.shape(inputs)[:-1], jnp.int32)
    if macro == "linear":
        loaded = linear_inverse(design, pose, load, model)[0]
        unloaded = linear_inverse(design, pose, None, model)[0]
        inputs = rigid_ik(design, pose)[0] + loaded - unloaded
        return inputs, jnp.zeros(jnp.shape(inputs)[:-1], jnp.int32)
    inv = solve_inverse(design, pose, load, config=config, model=model)
    return inv.inputs, inv.result & SOLVER_FAILURES


def solve_macro_micro(design: Design, pose, load=None, macro: str = "rigid",
                      config: SolverConfig = SolverConfig(),
                      model: BeamModel = BeamModel()) -> MacroMicro:
    """Sliders by the macro law, then the strut extensions that put the loaded platform exactly
    on `pose` (see the module docstring).

    Args:
        design: The mechanism; its PZT stroke is `design.extension_min` .. `extension_max` (mm).
        pose: Target [x, y, z in mm from home, rx, ry, rz in rad], (6,) or (..., 6).
        load: Platform wrench [N, N*mm], zero by default.
        macro: "rigid", "linear" or "compliant" (`MACROS`).
        config, model: Newton numerics and element theory of every beam solve.

    Returns:
        MacroMicro; differentiable (jax.grad, jvp) in design, pose and load through the implicit
        derivatives of each solve.

    Raises:
        ValueError: an unknown macro law, a non-finite or misshapen pose or load.
    """
    if macro not in MACROS:
        raise ValueError(f"macro must be one of {MACROS}, got {macro!r}")
    batching.batch_with_load("pose", pose, load)           # shapes and finiteness, before any solve
    inputs, macro_bits = macro_inputs(design, pose, load, macro, config, model)
    micro = solve_micro(design, pose, inputs, load, config, model)
    check = solve_forward(design, inputs, load, micro.extensions, config, model)
    failed = (check.result | macro_bits) & SOLVER_FAILURES
    converged = micro.converged & check.converged & (macro_bits == 0)
    return MacroMicro(converged, micro.result | failed, micro.iterations, micro.residual,
                      inputs, micro.extensions, check.pose,
                      _pose_error(check.pose, jnp.asarray(pose, jnp.float64)), macro)
