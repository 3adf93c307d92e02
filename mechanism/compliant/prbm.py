"""The micro stage's pseudo-rigid-body model (PRBM): the platform as a 6-SPS with spring joints.

Each limb is a rigid chain: the slider's half hinge (fixed to the slider), a spherical joint at
the centre of the base hinge, the link (the other half of each hinge and the strut: rigid in
bending, elastic along its axis, of rest length l_s + l_f + e_i with e_i the strut's PZT
extension), a spherical joint at the centre of the platform hinge, and the platform's half hinge
(fixed to the platform). Each joint is a set of springs on the rotation vector phi of its
relative rotation (zero in the straight home limb), in the hinge's axes (axial first):

    U_joint = (K_t phi_x^2 + K_b phi_y^2 + K_b phi_z^2) / 2,   K_b = E I / l_f,  K_t = G J / l_f,

and the link an axial spring of stiffness k_a = 1 / (2 l_f / (E_h A_h) + l_s / (E_s A_s)) (both
hinges and the strut in series). The link's twist about its own axis is a free coordinate per
limb (it sets how the torsion is shared between the two joints).

Source: the small-length flexural pivot of Howell (L. L. Howell, "Compliant Mechanisms", Wiley,
2001, sec. 5.2): a flexible segment of length l much shorter than the rigid segment beside it is
a pin at the segment's centre with torsional stiffness K = E I / l. Howell asks for the rigid
segment to be about ten times longer (L >= 10 l); the paper's hinges have l_f = 12 mm against a
76 mm strut (6.3 times), and its hinge radius (0.9 mm) makes the hinge far more compliant in
bending than axially, which the model needs. The comparison with the beam model
(`experiments.micro_stage`, experiments/README.md) measures what this costs.

Poses are [x, y, z in mm from home, rx, ry, rz in rad] as everywhere; loads [N, N*mm] at the
platform centre: the force dead, the moment doing the work M . log(R) (exact for small rotations,
which is what the micro stage sees).
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import geometry
from ..beams.section import circular
from ..core import batching, implicit, pytree
from ..core.newton import SolverConfig, newton
from ..core.rotation import align, euler_to_matrix, exp_so3, log_so3, matrix_to_euler
from ..core.solution import Result, Solution, combine, flag
from ..design import Design
from ..kinematics import extension_flag, fk_one, ik_one, rigid_ik, stroke_flag
from . import limb as limb_mod
from .equilibrium import solve_forward, solve_micro, stiffness_at


PRBM_CONFIG = SolverConfig(tol=1e-9, max_iterations=30, refresh="always")
"""The PRBM's Newton numerics: residual in N and N*mm (generalised forces), full Newton."""


class Springs(NamedTuple):
    """The PRBM's spring rates: bending K_b and torsion K_t of each joint (N*mm/rad), the link's
    axial stiffness k_a (N/mm)."""

    bending: jax.Array
    torsion: jax.Array
    axial: jax.Array


def springs(design: Design) -> Springs:
    """The joints' and links' spring rates from the hinge and strut geometry and materials (see
    the module docstring): K_b = E I / l_f, K_t = G J / l_f (N*mm/rad), k_a (N/mm)."""
    hinge = circular(design.hinge_radius, design.hinge_material.poisson_ratio)
    strut = circular(design.strut_radius, design.strut_material.poisson_ratio)
    e_h, g_h = design.hinge_material.youngs_modulus, design.hinge_material.shear_modulus
    l_f = design.hinge_length
    axial = 1.0 / (2.0 * l_f / (e_h * hinge.area)
                   + design.strut_length / (design.strut_material.youngs_modulus * strut.area))
    return Springs(e_h * hinge.inertia_y / l_f, g_h * hinge.torsion / l_f, axial)


@pytree.dataclass
class PRBMSolution(Solution):
    """A PRBM equilibrium (batched like its inputs): the statistics of `solution.Solution`
    (residual: max generalised force, N or N*mm; result: the solver bits, OUTSIDE_STROKE,
    OUTSIDE_EXTENSION), and

    Attributes:
        pose: Platform pose [mm, mm, mm, rad, rad, rad], (6,).
        inputs: Slider inputs, mm (6,).
        extensions: Strut PZT extensions, mm (6,).
        twists: Each link's twist about its axis from its untwisted alignment, rad (6,).
    """

    pose: jax.Array
    inputs: jax.Array
    extensions: jax.Array
    twists: jax.Array


def _geometry(design):
    """Per limb: the base clamp's triad, the platform clamp's (platform frame), the base and
    platform points (mm) and the strut's length error (mm; None for a drawing); and the home
    height z0 (mm)."""
    mesh = limb_mod.limb_mesh(design)
    if mesh.platform_axes is None:
        return (mesh.axes, mesh.axes, mesh.base_points, mesh.slider_directions,
                mesh.platform_points, None, mesh.home_height)
    return (mesh.axes, mesh.platform_axes, mesh.base_points, mesh.slider_directions,
            mesh.platform_points, mesh.length_errors, mesh.home_height)


def _energy(design, state, inputs, load):
    """Total potential (N*mm) of the PRBM at state = (centre (3) mm, rotation (3, 3), twists (6)
    rad, extensions (6) mm) with the sliders at `inputs` (mm)."""
    centre, rotation, twists, extensions = state
    axes, platform_axes, base, dirs, plat, length_errors, z0 = _geometry(design)
    k = springs(design)
    half = 0.5 * design.hinge_length
    rest = design.strut_length + design.hinge_length
    stiff = jnp.stack([k.torsion, k.bending, k.bending])

    def limb(e, ep, b, a, m, s, psi, ext):
        x = e[:, 0]
        p1 = b + s * a + half * x
        p2 = centre + rotation @ m - half * (rotation @ ep[:, 0])
        chord = p2 - p1
        length = jnp.linalg.norm(chord)
        u = chord / length
        link = exp_so3(psi * u) @ align(x, u) @ e
        phi1 = log_so3(e.T @ link)
        phi2 = log_so3(link.T @ rotation @ ep)
        return (0.5 * k.axial * (length - rest - ext) ** 2
                + 0.5 * phi1 @ (stiff * phi1) + 0.5 * phi2 @ (stiff * phi2))

    if length_errors is not None:
        extensions = extensions + length_errors
    energy = jnp.sum(jax.vmap(limb)(axes, platform_axes, base, dirs, plat, inputs, twists,
                                    extensions))
    home = jnp.array([0.0, 0.0, 1.0]) * z0
    return energy - load[:3] @ (centre - home) - load[3:] @ log_so3(rotation)


def _retract(mode, state, delta, lam=1.0):
    """The state moved by lam * delta: forward delta = [dc (3), dphi (3, spatial), dtwist (6)],
    micro delta = [dtwist (6), dextension (6)]."""
    centre, rotation, twists, extensions = state
    delta = lam * delta
    if mode == "forward":
        return centre + delta[:3], exp_so3(delta[3:6]) @ rotation, twists + delta[6:], extensions
    return centre, rotation, twists + delta[:6], extensions + delta[6:]


def _residual(mode, design, state, inputs, load):
    """Generalised forces (12,): d(energy)/d[dc, dphi, dtwist] at `state` (N, N*mm, N*mm); zero at
    an equilibrium (the micro solve balances the same forces with the extensions unknown)."""
    zero = jnp.zeros(12)
    return jax.grad(lambda d: _energy(design, _retract("forward", state, d), inputs, load))(zero)


def _solve_one(mode, design, target, given, load, config):
    """One PRBM solve on values (Newton), then its implicit derivatives. forward: target = slider
    inputs, given = extensions, unknown pose and twists; micro: target = pose, given = slider
    inputs, unknown twists and extensions."""
    fixed = jax.lax.stop_gradient((design, target, given, load))
    d, tgt, giv, ld = fixed
    if mode == "forward":
        inputs, extensions = tgt, giv
        pose = fk_one(d, inputs, jnp.zeros(6)).pose
    else:
        pose, inputs = tgt, giv
        extensions = jnp.zeros(6)
    home = jnp.array([0.0, 0.0, 1.0]) * geometry.home_height(d)
    start = (pose[:3] + home, euler_to_matrix(pose[3:]), jnp.zeros(6), extensions)

    def residual(state):
        return _residual(mode, d, state, inputs, ld), None

    def linearise(state, _):
        return jax.jacfwd(lambda delta: _residual(mode, d, _retract(mode, state, delta), inputs,
                                                  ld))(jnp.zeros(12))

    it = newton(residual, linearise, lambda jac, r, _: -jnp.linalg.solve(jac, r),
                lambda x, dx, lam: _retract(mode, x, dx, lam), start, config)
    finite = jnp.isfinite(it.residual) & jnp.all(jnp.stack(
        [jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(it.x)]))
    base = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), it.x, start)

    def root(delta, args):
        design_, target_, given_, load_, base_ = args
        inputs_ = target_ if mode == "forward" else given_
        state = _retract(mode, _with_known(mode, base_, target_, given_, design_), delta)
        return _residual(mode, design_, state, inputs_, load_)

    base = jax.lax.stop_gradient(base)
    # zero increments batched like the base state under vmap (see `equilibrium._implicit_state`)
    zero = 0.0 * jnp.concatenate([base[2], base[3]])
    delta = implicit.implicit_root(root, zero, implicit.dense_tangent_solve,
                                   (design, target, given, load, base), it.converged)
    state = _retract(mode, _with_known(mode, base, target, given, design), delta)
    centre, rotation, twists, extensions = state
    inputs = target if mode == "forward" else given
    pose = jnp.concatenate([centre - home, matrix_to_euler(rotation)])
    converged = it.converged & finite
    physics = combine(stroke_flag(design, inputs), extension_flag(design, extensions),
                      flag(~jnp.all(ik_one(design, pose)[1]), Result.UNREACHABLE))
    result = combine(it.result, jnp.where(converged, physics, 0))
    out = PRBMSolution(converged, result, it.iterations, it.residual, pose, inputs, extensions,
                       twists)
    return implicit.zero_derivatives_unless(converged, out)


def _with_known(mode, base, target, given, design):
    """The base state with what is given put back (carrying its derivatives): the extensions
    (forward), or the pose (micro)."""
    centre, rotation, twists, extensions = base
    if mode == "forward":
        return centre, rotation, twists, given
    home = jnp.array([0.0, 0.0, 1.0]) * geometry.home_height(design)
    return target[:3] + home, euler_to_matrix(target[3:]), twists, extensions


_FORWARD = batching.batched(functools.partial(_solve_one, "forward"), "prbm.forward")
_MICRO = batching.batched(functools.partial(_solve_one, "micro"), "prbm.micro")


def prbm_forward(design: Design, inputs, extensions=None, load=None,
                 config: SolverConfig = PRBM_CONFIG) -> PRBMSolution:
    """The PRBM's platform pose for slider inputs (mm) and strut extensions (mm, default zero)
    under a platform wrench (N, N*mm, default zero), (6,) or (..., 6); differentiable in all of
    them and the design (implicit derivatives)."""
    flat, load, lead = batching.batch_with_load("inputs", inputs, load)
    return _FORWARD(design, (flat, batching.extensions_batch(extensions, lead), load), (config,), lead)


def prbm_inverse(design: Design, pose, inputs, load=None,
                 config: SolverConfig = PRBM_CONFIG) -> PRBMSolution:
    """The PRBM's strut extensions (mm) that put the platform on `pose` with the sliders at
    `inputs` (mm) under a platform wrench (N, N*mm); differentiable."""
    flat, load, lead = batching.batch_with_load("pose", pose, load)
    inputs = batching.broadcast_batch("inputs", inputs, lead)
    return _MICRO(design, (flat, inputs, load), (config,), lead)


def prbm_jacobian(design: Design, inputs, extensions=None, load=None):
    """d(pose)/d(extensions) of the PRBM at one set of slider inputs (mm), (6, 6): columns per
    strut, rows [mm/mm, rad/mm] (Euler angles, as the pose)."""
    e0 = jnp.zeros(6) if extensions is None else jnp.asarray(extensions, jnp.float64)
    return jax.jacfwd(lambda e: prbm_forward(design, inputs, e, load).pose)(e0)


def prbm_stiffness(design: Design, inputs, extensions=None, load=None):
    """The platform's 6x6 stiffness that the PRBM predicts at the equilibrium for one set of
    slider inputs and extensions (mm), actuators held, in `equilibrium.platform_stiffness`'s
    coordinates (centre translation mm, spatial rotation rad; N/mm, N, N*mm/rad blocks): the
    springs' Hessian with the links' twists condensed (the load's own stiffness left out)."""
    return _condensed_hessian(design, prbm_forward(design, inputs, extensions, load))


@batching.jit
def _condensed_hessian(design, sol):
    home = jnp.array([0.0, 0.0, 1.0]) * geometry.home_height(design)
    state = (sol.pose[:3] + home, euler_to_matrix(sol.pose[3:]), sol.twists, sol.extensions)
    h = jax.hessian(lambda d: _energy(design, _retract("forward", state, d), sol.inputs,
                                      jnp.zeros(6)))(jnp.zeros(12))
    return h[:6, :6] - h[:6, 6:] @ jnp.linalg.solve(h[6:, 6:], h[6:, :6])


GOOD_ENOUGH = 0.01
"""The PRBM is good enough where its extensions over a sample of micro motions are within 1 % of
the beam model's, relative to the largest beam extension of the sample (`compare_with_beam`'s
`extension_error`): over the sample's 32-40 um of extensions at the paper's poses that is
0.3-0.4 um, below the macro stage's micrometre accuracy."""

MICRO_TRANSLATION = 0.020
"""The micro range of the comparison with the beam model, mm: +-20 um in each direction."""
MICRO_ROTATION = 1e-3
"""... and rad: +-1 mrad about each axis."""


def micro_motions(n: int, seed: int = 0):
    """n random micro motions (n, 6) [mm, rad], uniform within +-`MICRO_TRANSLATION` and
    +-`MICRO_ROTATION` (numpy; the comparison's samples)."""
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(-MICRO_TRANSLATION, MICRO_TRANSLATION, (n, 3)),
                           rng.uniform(-MICRO_ROTATION, MICRO_ROTATION, (n, 3))], axis=1)


def compare_with_beam(design: Design, macro_pose, offsets, load=None) -> dict:
    """The PRBM measured against the beam model at a macro pose (sliders at its rigid IK): the
    extensions each model needs to move its own loaded platform by the micro offsets, and the
    platform stiffness.

    Args:
        design: The mechanism.
        macro_pose: [x, y, z mm from home, rx, ry, rz rad] (6,).
        offsets: (n, 6) micro motions [mm, rad] added to each model's loaded pose.
        load: Platform wrench [N, N*mm]; zero by default.

    Returns:
        {"extension_error": max |e_PRBM - e_beam| / max |e_beam| (dimensionless),
        "max_extension_um": max |e_beam| (um), "stiffness_error": the largest relative error
        of the PRBM's stiffness diagonal, "converged": every solve converged}.
    """
    inputs = jnp.asarray(rigid_ik(design, macro_pose)[0])
    offsets = jnp.asarray(offsets, jnp.float64)
    beam_base = solve_forward(design, inputs, load=load)
    prbm_base = prbm_forward(design, inputs, load=load)
    beam = solve_micro(design, beam_base.pose[None, :] + offsets, inputs, load)
    rigid = prbm_inverse(design, prbm_base.pose[None, :] + offsets, inputs, load)
    e_beam, e_prbm = beam.extensions, rigid.extensions
    ok = bool(jnp.all(beam.converged) & jnp.all(rigid.converged) & beam_base.converged
              & prbm_base.converged)
    k_beam = jnp.diag(stiffness_at(design, beam_base))
    k_prbm = jnp.diag(prbm_stiffness(design, inputs, load=load))
    error = jnp.max(jnp.abs(e_prbm - e_beam)) / jnp.max(jnp.abs(e_beam))
    return {"extension_error": float(error),
            "max_extension_um": float(1e3 * jnp.max(jnp.abs(e_beam))),
            "stiffness_error": float(jnp.max(jnp.abs(k_prbm / k_beam - 1.0))),
            "converged": ok}
