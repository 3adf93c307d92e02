"""The loaded mechanism's nonlinear equilibrium: forward, inverse and micro solves, stiffness.

Forward: slider inputs, strut (PZT) extensions and a platform load -> the platform pose. Inverse:
a target pose and load -> the slider inputs that put the loaded, compliant platform exactly
there, and their "corrected values" against rigid IK (the paper's inverse problem). Micro: a
target pose, slider inputs and load -> the strut extensions that put it there (the micro stage).
All run the Newton driver (`newton.newton`) on the limbs' interior nodes and the platform
(forward), the slider inputs (inverse) or the extensions (micro), the tangent condensed limb by
limb (`condensation`), rotations updated multiplicatively (R <- exp(dphi) R). Residuals are
out-of-balance forces in N and moments in N*mm. Batches run through `batching` as two programs:
Newton on values (`_settle_one`), then the differentiable outputs at the settled state
(`_equilibrium_one`, implicit derivatives).
"""


import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..beams.beam import BeamModel
from ..core import batching, implicit, pytree
from ..core.newton import SolverConfig, all_finite, newton
from ..core.rotation import euler_to_matrix, exp_so3, matrix_to_euler
from ..core.solution import Result, Solution, combine, flag
from ..design import N_LIMBS, Design
from ..kinematics import extension_flag, fk_one, ik_one, limb_length_error, stroke_flag
from . import condensation, limb as limb_mod


@pytree.dataclass
class Equilibrium(Solution):
    """A solved equilibrium of the loaded mechanism (batched like the poses or inputs).

    The statistics of `solution.Solution`: `converged`, `result`, `iterations`, `residual` (max
    out-of-balance force in N or moment in N*mm at the returned state). Result codes
    (`solution.Result`, a bit set): MAX_ITERATIONS, NONFINITE, LINE_SEARCH_STALLED (not solved;
    derivatives zero), and on a solved equilibrium UNREACHABLE (rigid IK has no real solution at
    the pose: `corrected` is then against the closest-to-reach rigid input), OUTSIDE_STROKE (an
    input beyond the design's strokes), OUTSIDE_EXTENSION (a strut extension beyond the PZT
    stroke) and OVER_STRESS (an element above its material's yield).

    Attributes:
        pose: Platform pose [x, y, z in mm from home, rx, ry, rz in rad], (6,).
        inputs: Slider inputs in mm, (6,).
        extensions: Strut (PZT) extensions in mm, (6,).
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
    extensions: jax.Array
    corrected: jax.Array
    hinge_stress: jax.Array
    strut_stress: jax.Array
    actuator_forces: jax.Array
    limbs: limb_mod.LimbState
    centre: jax.Array
    rotation: jax.Array
    model: BeamModel = pytree.static_field(BeamModel())


MODES = ("forward", "inverse", "micro")
"""What a solve's Newton finds beside the limbs' interior nodes, with what it is given:
    forward: the platform pose, given slider inputs and strut extensions;
    inverse: the slider inputs, given the pose and the extensions;
    micro:   the strut extensions, given the pose and the slider inputs."""


def _retract(mode, state, delta, lam=1.0):
    """The state moved by lam times the increments (dq, da, dp) (rotations multiplicatively,
    spatial); da moves the slider inputs ("inverse") or the extensions ("micro")."""
    limbs, inputs, centre, rotation, extensions = state
    dq, da, dp = delta
    rot = jax.vmap(jax.vmap(exp_so3))(lam * dq[..., 3:])
    limbs = limb_mod.LimbState(limbs.positions + lam * dq[..., :3], rot @ limbs.rotations)
    if mode == "micro":
        extensions = extensions + lam * da
    else:
        inputs = inputs + lam * da
    return limbs, inputs, centre + lam * dp[:3], exp_so3(lam * dp[3:]) @ rotation, extensions


def _condense_at(mode, mesh, state, kinematics, exact):
    """The six limbs' condensed tangent at `state`, onto the sliders or (mode "micro") the strut
    extensions: exact (autodiff) or closed form (from the state's `limb.element_kinematics`)."""
    if exact:
        h = limb_mod.exact_tangents(mesh, *state)[1]
    else:
        h = limb_mod.closed_form_tangents(mesh, kinematics)
    if mode == "micro":
        columns = limb_mod.extension_forces(mesh, kinematics)
    else:
        columns = jax.vmap(condensation.slider_column)(h, mesh.slider_directions)
    return jax.vmap(condensation.condense)(h, columns)


def _balance(element_forces, load):
    """Out-of-balance forces of the interior nodes (6, n_e - 1, 6) and of the platform (6,)."""
    nodal = limb_mod.nodal_forces(element_forces)
    return nodal[:, 1:-1], jnp.sum(nodal[:, -1], axis=0) - load


def mesh_newton(mode, mesh, start, load, config):
    """The Newton driver on the mechanism's limb meshes (`limb.LimbMesh`, any geometry, e.g. a
    turned one), values only: unknown platform (forward), slider inputs (inverse) or strut
    extensions (micro), from `start` = (limbs, inputs, centre, rotation, extensions) under the
    wrench `load` [N, N*mm]. Returns `newton.Iterate`; the solves call it through
    `solve_forward`, `solve_inverse` and `solve_micro`."""
    load_stiffness = condensation.moment_stiffness(load)
    exact = config.tangent == "exact"

    def residual(state):
        kinematics = limb_mod.element_kinematics(mesh, *state)
        g, natural = limb_mod.closed_form_forces(mesh, kinematics)
        return _balance(g, load), (g, natural, kinematics)

    def linearise(state, aux):
        return _condense_at(mode, mesh, state, aux[2], exact)

    def solve(cond, r, aux):
        nodal = limb_mod.nodal_forces(aux[0])[:, 1:]
        return condensation.increment(mode == "forward", cond, nodal, -load, load_stiffness)

    return newton(residual, linearise, solve, functools.partial(_retract, mode), start, config)


def _implicit_state(mode, mesh, known, load, base, converged, forces):
    """The converged state `base` (finite) carrying implicit derivatives with respect to the
    design (through its limb `mesh`), the given pair `known` (see `MODES`) and the load, and its
    element and natural forces `forces` (known) with theirs.

    Unknowns are increments from `base`: of the interior nodes and of the platform (forward),
    the slider inputs (inverse) or the extensions (micro); the residual is the exact
    out-of-balance force. The tangent system is solved through the per-limb condensation of the
    closed-form tangent at `base`, refined against the exact linearisation
    (`implicit.refined_solve`); it is traced only where the solve is differentiated.

    Returns:
        (mesh, state, (element forces, natural forces)).
    """
    base = jax.lax.stop_gradient(base)
    # Zero increments built from the base state, so that under vmap they are batched like it
    # (an unbatched root with batched derivatives trips JAX's linearisation of jit).
    zero = (0.0 * jnp.concatenate([base[0].positions, base[0].positions], axis=-1),
            0.0 * base[1])
    args = (mesh, known, load, base)
    delta, forces = implicit.implicit_root(
        functools.partial(_increment_residual, mode), zero,
        functools.partial(_increment_solve, mode), args, converged, aux=forces)
    return (*_state_at(mode, args, delta), forces)


def _state_at(mode, args, delta):
    """The mesh and state at increments `delta` = (interior dq, platform, slider or extension
    dx) from the base state in `args` = (mesh, known, load, base)."""
    mesh, known, _, base = args
    limbs_b, inputs_b, centre_b, rotation_b, extensions_b = base
    dq, dx = delta
    limbs = _retract(mode, base, (dq, jnp.zeros(6), jnp.zeros(6)))[0]
    if mode == "forward":
        inputs, extensions = known
        return mesh, (limbs, inputs, centre_b + dx[:3], exp_so3(dx[3:]) @ rotation_b, extensions)
    pose = known[0]
    centre = pose[:3] + jnp.array([0.0, 0.0, 1.0]) * mesh.home_height
    rotation = euler_to_matrix(pose[3:])
    if mode == "inverse":
        return mesh, (limbs, inputs_b + dx, centre, rotation, known[1])
    return mesh, (limbs, known[1], centre, rotation, extensions_b + dx)


def _increment_residual(mode, delta, args):
    mesh, state = _state_at(mode, args, delta)
    forces = limb_mod.element_forces(mesh, *state)
    return _balance(forces[0], args[2]), forces


def _increment_solve(mode, g, y, args):
    mesh, _, load, base = args
    forward = mode == "forward"
    cond = _condense_at(mode, mesh, base, limb_mod.element_kinematics(mesh, *base), False)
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


def _settle_one(mode, design, known, load, config, model) -> Settled:
    """Newton from the bent start, on values only: never differentiated, so that its program is
    compiled once and shared by plain solves and gradients (under `jax.grad` it runs on the
    concrete, stop-gradient inputs). The micro solve starts from the rigid 6-SPS extensions
    (each limb's length error at the given inputs and pose)."""
    mesh = limb_mod.limb_mesh(design, model)
    start = _start(mode, design, mesh, known)
    it = mesh_newton(mode, mesh, start, load, config)
    finite = jnp.isfinite(it.residual) & all_finite(it.x)
    base = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), it.x, start)
    return Settled(base, it.aux[0], it.aux[1], it.converged, it.result, it.iterations,
                   it.residual)


def _start(mode, design, mesh, known):
    """Newton's starting state: the rigid pose, inputs or extensions and the bent limbs."""
    if mode == "forward":
        inputs, extensions = known
        pose = fk_one(design, inputs, jnp.zeros(6)).pose
    elif mode == "inverse":
        pose, extensions = known
        inputs = ik_one(design, pose)[0]
    else:
        pose, inputs = known
        extensions = limb_length_error(design, inputs, pose)
    centre = pose[:3] + jnp.array([0.0, 0.0, 1.0]) * mesh.home_height
    rotation = euler_to_matrix(pose[3:])
    limbs = limb_mod.bent_state(mesh, inputs, centre, rotation, design.elements_per_hinge)
    return (limbs, inputs, centre, rotation, extensions)


@functools.partial(batching.jit, static_argnames=("mode", "config", "model"))
def _history_one(mode, design, known, load, config, model):
    mesh = limb_mod.limb_mesh(design, model)
    it = mesh_newton(mode, mesh, _start(mode, design, mesh, known), load, config)
    return it.history, it.iterations, it.result


def newton_history(design: Design, mode: str, given, load=None, extensions=None,
                   config: SolverConfig = SolverConfig(), model: BeamModel = BeamModel()):
    """The convergence history of one forward, inverse or micro solve: Newton's max abs
    residual (N or N*mm) at the start and after each iteration (`plot.plot_newton_history`).

    Args:
        design: The mechanism.
        mode: "forward" (`given`: slider inputs, mm (6,)), "inverse" (`given`: target pose
            [mm, rad] (6,)) or "micro" (`given`: (pose, inputs)).
        load: Platform wrench [N, N*mm]; zero by default.
        extensions: Strut extensions (mm) held in "forward" and "inverse"; zero by default.
        config, model: As in `solve_forward`.

    Returns:
        (residuals, result): numpy (iterations + 1,) N or N*mm, and the solve's solver bits
        (`solution.Result`; 0 where converged to `config.tol`).
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    load = jnp.zeros(6) if load is None else jnp.asarray(load, jnp.float64)
    ext = jnp.zeros(N_LIMBS) if extensions is None else jnp.asarray(extensions, jnp.float64)
    if mode == "micro":
        known = tuple(jnp.asarray(g, jnp.float64) for g in given)
    else:
        known = (jnp.asarray(given, jnp.float64), ext)
    if any(k.shape != (6,) for k in known) or load.shape != (6,):
        raise ValueError("newton_history takes one solve: given, extensions and load of shape "
                         "(6,)")
    history, iterations, result = _history_one(mode, design, known, load, config, model)
    return np.asarray(history)[:int(iterations) + 1], int(result)


def _equilibrium_one(mode, design, known, load, settled, config, model):
    """The settled state with implicit derivatives with respect to design, the given pair and
    load, then the outputs (derivatives zero where not converged)."""
    design_mesh = limb_mod.limb_mesh(design, model)
    mesh, state, (force, natural) = _implicit_state(
        mode, design_mesh, known, load, settled.base, settled.converged,
        (settled.forces, settled.natural))
    eq = _finish(design, mesh, state, force, natural, settled, model)
    return implicit.zero_derivatives_unless(eq.converged, eq)


def _finish(design, mesh, state, force, natural, it, model):
    limbs, inputs, centre, rotation, extensions = state
    pose = jnp.concatenate([centre - jnp.array([0.0, 0.0, 1.0]) * mesh.home_height,
                            matrix_to_euler(rotation)])
    rigid, real, _ = ik_one(design, pose)
    n_hinge = design.elements_per_hinge
    stress = limb_mod.element_stresses(mesh, natural)                  # (6, n_e) MPa
    hinge = jnp.stack([stress[:, :n_hinge].max(axis=1), stress[:, -n_hinge:].max(axis=1)], axis=1)
    strut = stress[:, n_hinge:-n_hinge].max(axis=1)
    actuator = jnp.sum(force[:, 0, :3] * mesh.slider_directions, axis=1)  # element 0, node 0
    converged = (it.converged & jnp.all(jnp.isfinite(pose)) & jnp.all(jnp.isfinite(inputs))
                 & jnp.all(jnp.isfinite(extensions)))
    nonfinite = flag(it.converged & ~converged, Result.NONFINITE)
    physics = combine(stroke_flag(design, inputs), extension_flag(design, extensions),
                      flag(jnp.any(stress > mesh.yield_strength[None, :]), Result.OVER_STRESS))
    result = combine(it.result, nonfinite, flag(~jnp.all(real), Result.UNREACHABLE),
                     jnp.where(converged, physics, 0))
    return Equilibrium(converged, result, it.iterations, it.residual, pose, inputs, extensions,
                       inputs - rigid, hinge, strut, actuator, limbs, centre, rotation, model)


_SOLVES = {mode: batching.batched_pair(
    functools.partial(_settle_one, mode), functools.partial(_equilibrium_one, mode),
    (f"equilibrium.settle_{mode}", f"equilibrium.{mode}")) for mode in ("forward", "inverse",
                                                                       "micro")}


def solve_forward(design: Design, inputs, load=None, extensions=None,
                  config: SolverConfig = SolverConfig(),
                  model: BeamModel = BeamModel()) -> Equilibrium:
    """Platform equilibrium for given slider inputs and strut extensions under a platform load.

    Args:
        design: The mechanism; its mesh sizes set the limb discretisation.
        inputs: Slider inputs in mm, (6,) or (..., 6).
        load: Wrench [Fx, Fy, Fz in N, Mx, My, Mz in N*mm] at the platform centre, base axes
            (forces dead, moments about fixed axes); zero by default.
        extensions: Strut (PZT) extensions in mm, (6,) or broadcast to the inputs; zero by
            default (the plain macro model). Each is imposed on its strut's elements as a free
            stretch (`limb`); beyond `design.extension_min` .. `extension_max` the result says
            OUTSIDE_EXTENSION.
        config: Newton numerics (`newton.SolverConfig`): tangent, refresh, tolerance (N, N*mm),
            caps.
        model: The element theory (`beam.BeamModel`: shear, bowing); carried by the result.

    Returns:
        Equilibrium with `.pose`, `.converged`, `.result` (codes: see `Equilibrium`),
        `.iterations`, `.residual`, stresses, state. Differentiable (jax.grad, jvp, vmap, jit) in
        design, inputs, extensions and load by implicit differentiation at the converged state;
        where not converged the derivatives are zero, and where the last iterate is not finite
        the state returned is the starting one.
    """
    flat, load, lead = batching.batch_with_load("inputs", inputs, load)
    return _SOLVES["forward"](design, ((flat, batching.extensions_batch(extensions, lead)), load),
                              (config, model), lead)


def solve_inverse(design: Design, pose, load=None, extensions=None,
                  config: SolverConfig = SolverConfig(),
                  model: BeamModel = BeamModel()) -> Equilibrium:
    """Slider inputs that put the loaded, compliant platform exactly on a target pose.

    Args:
        design: The mechanism.
        pose: Target [x, y, z in mm from home, rx, ry, rz in rad], (6,) or (..., 6).
        load: Platform wrench [N, N*mm] as in `solve_forward`.
        extensions: Strut extensions held while the sliders are solved for, mm; zero by default.
        config, model: As in `solve_forward`.

    Returns:
        Equilibrium with `.inputs`, `.corrected` (= inputs - rigid_ik(pose), mm), `.converged`,
        `.result` (codes: see `Equilibrium`), `.iterations`, `.residual`, stresses, state;
        differentiable as in `solve_forward`.
    """
    flat, load, lead = batching.batch_with_load("pose", pose, load)
    return _SOLVES["inverse"](design, ((flat, batching.extensions_batch(extensions, lead)), load),
                              (config, model), lead)


def solve_micro(design: Design, pose, inputs, load=None, config: SolverConfig = SolverConfig(),
                model: BeamModel = BeamModel()) -> Equilibrium:
    """Strut (PZT) extensions that put the loaded, compliant platform exactly on a target pose
    with the sliders held at given inputs: the micro stage's inverse problem in the full
    nonlinear beam model.

    Args:
        design: The mechanism.
        pose: Target [x, y, z in mm from home, rx, ry, rz in rad], (6,) or (..., 6).
        inputs: Slider inputs in mm, (6,) or broadcast to the poses.
        load: Platform wrench [N, N*mm] as in `solve_forward`.
        config, model: As in `solve_forward`.

    Returns:
        Equilibrium with `.extensions` (mm), `.inputs` (as given), `.pose` (the target),
        statistics and result codes (OUTSIDE_EXTENSION where an extension is beyond the PZT
        stroke, UNREACHABLE where rigid IK has no real solution at the pose); differentiable in
        design, pose, inputs and load as in `solve_forward`.
    """
    flat, load, lead = batching.batch_with_load("pose", pose, load)
    inputs = batching.broadcast_batch("inputs", inputs, lead)
    return _SOLVES["micro"](design, ((flat, inputs), load), (config, model), lead)


class LimbShapes(NamedTuple):
    """The deformed limbs of a solved equilibrium, for drawing (`plot.plot_mechanism`).

    Attributes:
        nodes: Node positions of each limb, slider end to platform end, (..., 6, n_e + 1, 3) mm
            in the base frame.
        element_stress: Peak von Mises stress of every element, (..., 6, n_e) MPa.
        n_hinge: Elements per hinge (the first and last n_hinge of each limb).
    """

    nodes: np.ndarray
    element_stress: np.ndarray
    n_hinge: int


@functools.partial(batching.jit, static_argnames=("model",))
def _shape_one(design, limbs, inputs, centre, rotation, extensions, model):
    mesh = limb_mod.limb_mesh(design, model)
    _, natural = limb_mod.element_forces(mesh, limbs, inputs, centre, rotation, extensions)
    nodes = jnp.concatenate([limb_mod.slider_end(mesh, inputs)[:, None], limbs.positions,
                             limb_mod.platform_end(mesh, centre, rotation)[:, None]], axis=1)
    return nodes, limb_mod.element_stresses(mesh, natural)


def limb_shapes(design: Design, eq: Equilibrium) -> LimbShapes:
    """The limbs' node positions (mm) and element stresses (MPa) at a solved equilibrium (one or
    a batch, as `eq`)."""
    lead = eq.pose.shape[:-1]
    flat = jax.tree_util.tree_map(lambda a: jnp.reshape(a, (-1,) + a.shape[len(lead):]),
                                  (eq.limbs, eq.inputs, eq.centre, eq.rotation, eq.extensions))
    nodes, stress = jax.vmap(_shape_one, in_axes=(None, 0, 0, 0, 0, 0, None))(
        design, *flat, eq.model)
    return LimbShapes(np.asarray(nodes).reshape(lead + nodes.shape[1:]),
                      np.asarray(stress).reshape(lead + stress.shape[1:]),
                      design.elements_per_hinge)


def _stiffness_of(design, eq):
    mesh = limb_mod.limb_mesh(design, eq.model)
    _, h = limb_mod.exact_tangents(mesh, eq.limbs, eq.inputs, eq.centre, eq.rotation,
                                   eq.extensions)
    columns = jax.vmap(condensation.slider_column)(h, mesh.slider_directions)
    k = jnp.sum(jax.vmap(condensation.condense)(h, columns).k_pp, axis=0)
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


def _energy_of(design, eq):
    mesh = limb_mod.limb_mesh(design, eq.model)
    e = limb_mod.element_energies(mesh, eq.limbs, eq.inputs, eq.centre, eq.rotation,
                                  eq.extensions)
    return implicit.zero_derivatives_unless(eq.converged, jnp.sum(e))


@batching.jit
def _energy_flat(design, eq):
    return jax.vmap(_energy_of, in_axes=(None, 0))(design, eq)


def energy(design: Design, eq: Equilibrium):
    """The strain energy stored in the six limbs at an equilibrium solved by `solve_forward`,
    `solve_inverse` or `solve_micro` with the same design, in N*mm (the element theory it was
    solved with; strut extensions as imposed stretches, so zero for a limb only stretched by its
    PZT). Batched like `eq`, differentiable through its implicit derivatives; check
    `eq.converged`."""
    lead = jnp.shape(eq.converged)
    flat = jax.tree_util.tree_map(lambda a: jnp.reshape(a, (-1,) + jnp.shape(a)[len(lead):]), eq)
    return _energy_flat(design, flat).reshape(lead)


def platform_stiffness(design: Design, inputs=None, load=None, extensions=None,
                       config: SolverConfig = SolverConfig(), model: BeamModel = BeamModel()):
    """The platform's 6x6 stiffness at the equilibrium for `inputs` (default zero: home) and
    `load` (and strut `extensions`, mm), from the exact tangent with the interior limb nodes
    condensed and the sliders and extensions held.

    Rows/columns: platform centre translation (mm) and spatial rotation increment (rad); blocks
    N/mm, N/rad, N*mm/mm, N*mm/rad. The compliance is its inverse.

    Returns:
        (stiffness (..., 6, 6), converged (...)).
    """
    inputs = np.zeros(6) if inputs is None else inputs
    eq = solve_forward(design, inputs, load, extensions, config, model)
    return stiffness_at(design, eq), eq.converged
