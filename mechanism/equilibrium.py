"""The loaded mechanism's nonlinear equilibrium: forward and inverse solves, platform stiffness.

Forward: slider inputs and a platform load -> the platform pose. Inverse: a target pose and load
-> the slider inputs that put the loaded, compliant platform exactly there, and their "corrected
values" against rigid IK (the paper's inverse problem). Both run the Newton driver
(`newton.newton`) on the limbs' interior nodes and the platform (forward) or the slider inputs
(inverse), the tangent condensed limb by limb (`condensation`), rotations updated
multiplicatively (R <- exp(dphi) R). Residuals are out-of-balance forces in N and moments in
N*mm. Batches run through `batching` as two programs: Newton on values (`_settle_one`), then the
differentiable outputs at the settled state (`_equilibrium_one`, implicit derivatives).
"""


import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import batching, condensation, implicit, limb as limb_mod, pytree
from .beam import BeamModel
from .design import N_LIMBS, Design
from .kinematics import fk_one, ik_one, stroke_flag
from .newton import SolverConfig, all_finite, newton
from .rotation import euler_to_matrix, exp_so3, matrix_to_euler
from .solution import Result, Solution, combine, flag


@pytree.dataclass
class Equilibrium(Solution):
    """A solved equilibrium of the loaded mechanism (batched like the poses or inputs).

    The statistics of `solution.Solution`: `converged`, `result`, `iterations`, `residual` (max
    out-of-balance force in N or moment in N*mm at the returned state). Result codes
    (`solution.Result`, a bit set): MAX_ITERATIONS, NONFINITE, LINE_SEARCH_STALLED (not solved;
    derivatives zero), and on a solved equilibrium UNREACHABLE (rigid IK has no real solution at
    the pose: `corrected` is then against the closest-to-reach rigid input), OUTSIDE_STROKE (an
    input beyond the design's strokes) and OVER_STRESS (an element above its material's yield).

    Attributes:
        pose: Platform pose [x, y, z in mm from home, rx, ry, rz in rad], (6,).
        inputs: Slider inputs in mm, (6,).
        corrected: inputs - rigid_ik(pose), mm (6,): the paper's "corrected values".
        hinge_stress: Peak von Mises stress of the base and platform hinge of each limb, (6, 2) MPa.
        strut_stress: Peak von Mises stress of each strut, (6,) MPa.
        actuator_forces: Force each slider exerts along its direction a_i, (6,) N.
        limbs: Interior node state (`limb.LimbState`).
        centre: Platform centre in the base frame, mm (3,).
        rotation: Platform rotation matrix (3, 3).
        model: The element theory it was solved with (static; `stiffness_at` reuses it).
    """

    pose: jax.Array
    inputs: jax.Array
    corrected: jax.Array
    hinge_stress: jax.Array
    strut_stress: jax.Array
    actuator_forces: jax.Array
    limbs: limb_mod.LimbState
    centre: jax.Array
    rotation: jax.Array
    model: BeamModel = pytree.static_field(BeamModel())


def _retract(state, delta, lam=1.0):
    """The state moved by lam times the increments (dq, ds, dp) (rotations multiplicatively,
    spatial)."""
    limbs, inputs, centre, rotation = state
    dq, ds, dp = delta
    rot = jax.vmap(jax.vmap(exp_so3))(lam * dq[..., 3:])
    limbs = limb_mod.LimbState(limbs.positions + lam * dq[..., :3], rot @ limbs.rotations)
    return limbs, inputs + lam * ds, centre + lam * dp[:3], exp_so3(lam * dp[3:]) @ rotation


def _condense_at(mesh, state, kinematics, exact):
    """The six limbs' condensed tangent at `state`: exact (autodiff) or closed form (from the
    state's `limb.element_kinematics`)."""
    if exact:
        h = limb_mod.exact_tangents(mesh, *state)[1]
    else:
        h = limb_mod.closed_form_tangents(mesh, kinematics)
    return jax.vmap(condensation.condense)(h, mesh.slider_directions)


def _balance(element_forces, load):
    """Out-of-balance forces of the interior nodes (6, n_e - 1, 6) and of the platform (6,)."""
    nodal = limb_mod.nodal_forces(element_forces)
    return nodal[:, 1:-1], jnp.sum(nodal[:, -1], axis=0) - load


def _newton(forward, mesh, start, load, config):
    """The driver on the mechanism: unknown platform (forward) or slider inputs (inverse)."""
    load_stiffness = condensation.moment_stiffness(load)
    exact = config.tangent == "exact"

    def residual(state):
        kinematics = limb_mod.element_kinematics(mesh, *state)
        g, natural = limb_mod.closed_form_forces(mesh, kinematics)
        return _balance(g, load), (g, natural, kinematics)

    def linearise(state, aux):
        return _condense_at(mesh, state, aux[2], exact)

    def solve(cond, r, aux):
        nodal = limb_mod.nodal_forces(aux[0])[:, 1:]
        return condensation.increment(forward, cond, nodal, -load, load_stiffness)

    return newton(residual, linearise, solve, _retract, start, config)


def _implicit_state(forward, mesh, target, load, base, converged, forces):
    """The converged state `base` (finite) carrying implicit derivatives with respect to the
    design (through its limb `mesh`), the target (inputs for forward, pose for inverse) and the
    load, and its element and natural forces `forces` (known) with theirs.

    Unknowns are increments from `base`: of the interior nodes and of the platform (forward) or
    the slider inputs (inverse); the residual is the exact out-of-balance force. The tangent
    system is solved through the per-limb condensation of the closed-form tangent at `base`,
    refined against the exact linearisation (`implicit.refined_solve`); it is traced only where
    the solve is differentiated.

    Returns:
        (mesh, state, (element forces, natural forces)).
    """
    base = jax.lax.stop_gradient(base)
    # Zero increments built from the base state, so that under vmap they are batched like it
    # (an unbatched root with batched derivatives trips JAX's linearisation of jit).
    zero = (0.0 * jnp.concatenate([base[0].positions, base[0].positions], axis=-1),
            0.0 * base[1])
    args = (mesh, target, load, base)
    delta, forces = implicit.implicit_root(
        functools.partial(_increment_residual, forward), zero,
        functools.partial(_increment_solve, forward), args, converged, aux=forces)
    return (*_state_at(forward, args, delta), forces)


def _state_at(forward, args, delta):
    """The mesh and state at increments `delta` = (interior dq, platform or slider dx) from the
    base state in `args` = (mesh, target, load, base)."""
    mesh, target, _, base = args
    limbs_b, inputs_b, centre_b, rotation_b = base
    dq, dx = delta
    limbs = _retract(base, (dq, jnp.zeros(6), jnp.zeros(6)))[0]
    if forward:
        return mesh, (limbs, target, centre_b + dx[:3], exp_so3(dx[3:]) @ rotation_b)
    centre = target[:3] + jnp.array([0.0, 0.0, 1.0]) * mesh.home_height
    return mesh, (limbs, inputs_b + dx, centre, euler_to_matrix(target[3:]))


def _increment_residual(forward, delta, args):
    mesh, state = _state_at(forward, args, delta)
    forces = limb_mod.element_forces(mesh, *state)
    return _balance(forces[0], args[2]), forces


def _increment_solve(forward, g, y, args):
    mesh, _, load, base = args
    cond = _condense_at(mesh, base, limb_mod.element_kinematics(mesh, *base), False)
    load_stiffness = condensation.moment_stiffness(load)

    def approximate_solve(y):
        y_interior, y_platform = y
        nodal = jnp.concatenate([y_interior, jnp.zeros((N_LIMBS, 1, 6))], axis=1)
        dq, ds, dp = condensation.increment(forward, cond, nodal, y_platform, load_stiffness)
        return -dq, -(dp if forward else ds)

    return implicit.refined_solve(g, y, approximate_solve, steps=3)


@pytree.serializable
class Settled(NamedTuple):
    """What the values-only Newton program hands to the differentiable one: the state it
    settled in (`base`, finite: the start where the last iterate was not), the element and
    natural forces of its last iterate, and the driver's statistics (`newton.Iterate`)."""

    base: tuple
    forces: jax.Array
    natural: jax.Array
    converged: jax.Array
    result: jax.Array
    iterations: jax.Array
    residual: jax.Array


def _settle_one(forward, design, target, load, config, model) -> Settled:
    """Newton from the bent start, on values only: never differentiated, so that its program is
    compiled once and shared by plain solves and gradients (under `jax.grad` it runs on the
    concrete, stop-gradient inputs)."""
    mesh = limb_mod.limb_mesh(design, model)
    if forward:
        inputs = target
        pose = fk_one(design, inputs, jnp.zeros(6)).pose
    else:
        pose = target
        inputs = ik_one(design, pose)[0]
    centre = pose[:3] + jnp.array([0.0, 0.0, 1.0]) * mesh.home_height
    rotation = euler_to_matrix(pose[3:])
    limbs = limb_mod.bent_state(mesh, inputs, centre, rotation, design.elements_per_hinge)
    start = (limbs, inputs, centre, rotation)
    it = _newton(forward, mesh, start, load, config)
    finite = jnp.isfinite(it.residual) & all_finite(it.x)
    base = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), it.x, start)
    return Settled(base, it.aux[0], it.aux[1], it.converged, it.result, it.iterations,
                   it.residual)


def _equilibrium_one(forward, design, target, load, settled, config, model):
    """The settled state with implicit derivatives with respect to design, target and load,
    then the outputs (derivatives zero where not converged)."""
    design_mesh = limb_mod.limb_mesh(design, model)
    mesh, state, (force, natural) = _implicit_state(
        forward, design_mesh, target, load, settled.base, settled.converged,
        (settled.forces, settled.natural))
    eq = _finish(design, mesh, state, force, natural, settled, model)
    return implicit.zero_derivatives_unless(eq.converged, eq)


def _finish(design, mesh, state, force, natural, it, model):
    limbs, inputs, centre, rotation = state
    pose = jnp.concatenate([centre - jnp.array([0.0, 0.0, 1.0]) * mesh.home_height,
                            matrix_to_euler(rotation)])
    rigid, real, _ = ik_one(design, pose)
    n_hinge = design.elements_per_hinge
    stress = limb_mod.element_stresses(mesh, natural)                  # (6, n_e) MPa
    hinge = jnp.stack([stress[:, :n_hinge].max(axis=1), stress[:, -n_hinge:].max(axis=1)], axis=1)
    strut = stress[:, n_hinge:-n_hinge].max(axis=1)
    actuator = jnp.sum(force[:, 0, :3] * mesh.slider_directions, axis=1)  # element 0, node 0
    converged = it.converged & jnp.all(jnp.isfinite(pose)) & jnp.all(jnp.isfinite(inputs))
    nonfinite = flag(it.converged & ~converged, Result.NONFINITE)
    physics = combine(stroke_flag(design, inputs),
                      flag(jnp.any(stress > mesh.yield_strength[None, :]), Result.OVER_STRESS))
    result = combine(it.result, nonfinite, flag(~jnp.all(real), Result.UNREACHABLE),
                     jnp.where(converged, physics, 0))
    return Equilibrium(converged, result, it.iterations, it.residual, pose, inputs,
                       inputs - rigid, hinge, strut, actuator, limbs, centre, rotation, model)


def _settle_forward(design, inputs, load, config, model):
    return _settle_one(True, design, inputs, load, config, model)


def _settle_inverse(design, pose, load, config, model):
    return _settle_one(False, design, pose, load, config, model)


def _forward_equilibrium(design, inputs, load, settled, config, model):
    return _equilibrium_one(True, design, inputs, load, settled, config, model)


def _inverse_equilibrium(design, pose, load, settled, config, model):
    return _equilibrium_one(False, design, pose, load, settled, config, model)


_SOLVES = {True: batching.batched_pair(_settle_forward, _forward_equilibrium),
           False: batching.batched_pair(_settle_inverse, _inverse_equilibrium)}


def batch_with_load(name: str, x, load):
    """A (..., 6) input and a wrench broadcast to it, as flat (n, 6) batches and the leading
    shape; checks shapes and finiteness (concrete values) and raises ValueError."""
    flat, lead = batching.as_batch(name, x)
    load = np.zeros(6) if load is None else load
    xnp = jnp if batching.is_traced(load) else np
    if xnp.shape(load)[-1:] != (6,):
        raise ValueError("load must be a wrench [Fx, Fy, Fz N, Mx, My, Mz N*mm], got shape "
                         f"{xnp.shape(load)}")
    return flat, batching.broadcast_batch("load", load, lead), lead


def solve_forward(design: Design, inputs, load=None, config: SolverConfig = SolverConfig(),
                  model: BeamModel = BeamModel()) -> Equilibrium:
    """Platform equilibrium for given slider inputs under a platform load.

    Args:
        design: The mechanism; its mesh sizes set the limb discretisation.
        inputs: Slider inputs in mm, (6,) or (..., 6).
        load: Wrench [Fx, Fy, Fz in N, Mx, My, Mz in N*mm] at the platform centre, base axes
            (forces dead, moments about fixed axes); zero by default.
        config: Newton numerics (`newton.SolverConfig`): tangent, refresh, tolerance (N, N*mm),
            caps.
        model: The element theory (`beam.BeamModel`: shear, bowing); carried by the result.

    Returns:
        Equilibrium with `.pose`, `.converged`, `.result` (codes: see `Equilibrium`),
        `.iterations`, `.residual`, stresses, state. Differentiable (jax.grad, jvp, vmap, jit) in
        design, inputs and load by implicit differentiation at the converged state; where not
        converged the derivatives are zero, and where the last iterate is not finite the state
        returned is the starting one.
    """
    flat, load, lead = batch_with_load("inputs", inputs, load)
    return _SOLVES[True](design, (flat, load), (config, model), lead)


def solve_inverse(design: Design, pose, load=None, config: SolverConfig = SolverConfig(),
                  model: BeamModel = BeamModel()) -> Equilibrium:
    """Slider inputs that put the loaded, compliant platform exactly on a target pose.

    Args:
        design: The mechanism.
        pose: Target [x, y, z in mm from home, rx, ry, rz in rad], (6,) or (..., 6).
        load: Platform wrench [N, N*mm] as in `solve_forward`.
        config, model: As in `solve_forward`.

    Returns:
        Equilibrium with `.inputs`, `.corrected` (= inputs - rigid_ik(pose), mm), `.converged`,
        `.result` (codes: see `Equilibrium`), `.iterations`, `.residual`, stresses, state;
        differentiable as in `solve_forward`.
    """
    flat, load, lead = batch_with_load("pose", pose, load)
    return _SOLVES[False](design, (flat, load), (config, model), lead)


def _stiffness_of(design, eq):
    mesh = limb_mod.limb_mesh(design, eq.model)
    _, h = limb_mod.exact_tangents(mesh, eq.limbs, eq.inputs, eq.centre, eq.rotation)
    k = jnp.sum(jax.vmap(condensation.condense)(h, mesh.slider_directions).k_pp, axis=0)
    return implicit.zero_derivatives_unless(eq.converged, k)


def stiffness_at(design: Design, eq: Equilibrium):
    """The platform's 6x6 stiffness (as `platform_stiffness`, sliders held) at an equilibrium
    already solved by `solve_forward` or `solve_inverse` with the same design, in the element
    theory it was solved with (`eq.model`); batched like `eq`, differentiable through its
    implicit derivatives.

    Returns:
        (..., 6, 6) stiffness: N/mm, N/rad, N*mm/mm, N*mm/rad blocks. Check `eq.converged`.
    """
    lead = jnp.shape(eq.converged)
    flat = jax.tree_util.tree_map(lambda a: jnp.reshape(a, (-1,) + jnp.shape(a)[len(lead):]), eq)
    return _stiffness_flat(design, flat).reshape(lead + (6, 6))


@batching.jit
def _stiffness_flat(design, eq):
    return jax.vmap(_stiffness_of, in_axes=(None, 0))(design, eq)


def platform_stiffness(design: Design, inputs=None, load=None,
                       config: SolverConfig = SolverConfig(), model: BeamModel = BeamModel()):
    """The platform's 6x6 stiffness at the equilibrium for `inputs` (default zero: home) and
    `load`, from the exact tangent with the interior limb nodes condensed and the sliders held.

    Rows/columns: platform centre translation (mm) and spatial rotation increment (rad); blocks
    N/mm, N/rad, N*mm/mm, N*mm/rad. The compliance is its inverse.

    Returns:
        (stiffness (..., 6, 6), converged (...)).
    """
    inputs = np.zeros(6) if inputs is None else inputs
    eq = solve_forward(design, inputs, load, config, model)
    return stiffness_at(design, eq), eq.converged
