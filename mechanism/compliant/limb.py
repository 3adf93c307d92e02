"""The six flexure limbs as beam meshes: base hinge, strut, platform hinge, clamped at both ends.

Limb i is straight and stress-free when its slider sits at the rigid-IK input of home (zero for the
paper's designs) and the platform is at home. Its first node is clamped to the slider (moves along
a_i, does not rotate); its last node is clamped into the rigid platform, at the platform point
M_i: position c + R_p M_i and triad R_p E_i for platform centre c and rotation R_p, exact for finite
rotations. The interior nodes are free. Each strut carries a PZT: its extension e_i (mm) is
imposed on the strut's elements as a stretch, e_i / n_s each (`beam.ElementProperties.
imposed_stretch`); zero extensions are the plain macro model.

As built (`Design`'s error fields): the points are the as-built ones (`geometry`), home is the
as-built home (`kinematics.as_built_home`, rotation R_h: the platform clamp's triad is
E_i = R_h^T A_i for the straight limb's frame A_i), and a strut length error dL_i is a stretch
imposed on the strut like the PZT's: the strut is stress-free at l_s + dL_i and keeps the drawn
strut's stiffness (a relative error dL_i / l_s, 2.5e-4 at 0.02 mm, in a part some 100 times
stiffer axially than the hinges). An as-built mesh's properties are the limbs' own, (6, n_e, ...):
each hinge at its own radius (`Design.hinge_radius_errors`), each strut's axial stiffness
scaled (`Design.strut_stiffness_errors`); a drawing's are shared by the six limbs (n_e, ...).

Per limb and state this module gives the element forces and tangents assembled over the limb's
nodes; `equilibrium` condenses the interior nodes and solves for the platform or the sliders.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import geometry
from ..beams import beam
from ..beams.section import circular
from ..core import pytree
from ..core.rotation import align, euler_to_matrix, exp_so3, log_so3
from ..design import N_LIMBS, Design
from ..kinematics import as_built_home, home_inputs, platform_points_world


class LimbMesh(NamedTuple):
    """Reference data of the six limb meshes (leading axis: limb, where batched).

    Attributes:
        props: `beam.ElementProperties` of the elements of one limb (n_e,), shared by all limbs;
            as built, each limb's own (6, n_e, ...) but for `length` and `bowing`
            (`limb_axes`).
        fractions: (n_e + 1,) node positions along the limb as fractions of its length.
        axes: (6, 3, 3) reference limb frames, columns x (base to platform), y, z.
        platform_axes: (6, 3, 3) the platform clamps' triads in the platform frame, R_h^T axes
            (R_h the as-built home's rotation); None for a drawing (`Design.as_built` False:
            then `axes`, and the two below are zero).
        base_points: (6, 3) B_i in mm (slider end at zero input).
        slider_directions: (6, 3) unit a_i.
        platform_points: (6, 3) M_i in the platform frame, mm.
        home_height: Platform centre height z0 at home, mm.
        yield_strength: (n_e,) yield strength of each element's material, MPa.
        strut_share: (n_e,) each element's share of its limb's strut extension: 1 / n_s on the
            strut's elements, 0 on the hinges'.
        length_errors: (6,) the struts' as-built length errors dL_i, mm (imposed stretches), or
            None.
        home_pose: (6,) the as-built home [mm, rad], or None.
    """

    props: beam.ElementProperties
    fractions: jax.Array
    axes: jax.Array
    base_points: jax.Array
    slider_directions: jax.Array
    platform_points: jax.Array
    home_height: jax.Array
    yield_strength: jax.Array
    strut_share: jax.Array
    platform_axes: jax.Array
    length_errors: jax.Array
    home_pose: jax.Array


@pytree.serializable
class LimbState(NamedTuple):
    """Free nodes of the six limbs: positions (6, n_e - 1, 3) in mm and rotations
    (6, n_e - 1, 3, 3) relative to the reference (triad = rotation @ axes)."""

    positions: jax.Array
    rotations: jax.Array


def _segment_props(radius, material, length, n, model):
    section = circular(radius, material.poisson_ratio)
    props = beam.element_properties(section, length / n, material.youngs_modulus,
                                    material.shear_modulus, model)
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), props)


def _per_limb_props(design: Design, shared, model):
    """Each limb's element properties (6, n_e, ...): its hinges at their own radii, its strut's
    axial stiffness scaled; `length` and `bowing` stay `shared`'s."""
    nh, ns = design.elements_per_hinge, design.elements_per_strut
    radii = design.hinge_radius + design.hinge_radius_errors                       # (6, 2)
    hinges = jax.vmap(jax.vmap(lambda r: _segment_props(
        r, design.hinge_material, design.hinge_length, nh, model)))(radii)        # (6, 2, nh)
    strut = _segment_props(design.strut_radius, design.strut_material, design.strut_length, ns,
                           model)
    struts = jax.vmap(lambda e: beam.axially_scaled(strut, 1.0 + e))(design.strut_stiffness_errors)
    props = jax.tree_util.tree_map(lambda h, s: jnp.concatenate([h[:, 0], s, h[:, 1]], axis=1),
                                   hinges, struts)
    return props._replace(length=shared.length, bowing=shared.bowing,
                          imposed_stretch=shared.imposed_stretch)


_SHARED_NDIM = beam.ElementProperties(3, 3, 1, 1, 1, 1, 1, 1, 1)


def limb_axes(props) -> beam.ElementProperties:
    """vmap axes of element properties over the limbs: 0 for a field that is each limb's own
    (one axis more than shared), None for a shared one."""
    return beam.ElementProperties(*(0 if jnp.ndim(x) > n else None
                                    for x, n in zip(props, _SHARED_NDIM, strict=True)))


def limb_mesh(design: Design, model: beam.BeamModel = beam.BeamModel()) -> LimbMesh:
    """Meshes each limb with `design.elements_per_hinge` elements per hinge and
    `design.elements_per_strut` in the strut, elements of the theory `model` (shear, bowing)."""
    nh, ns = design.elements_per_hinge, design.elements_per_strut
    hinge = _segment_props(design.hinge_radius, design.hinge_material, design.hinge_length, nh,
                           model)
    strut = _segment_props(design.strut_radius, design.strut_material, design.strut_length, ns,
                           model)
    props = jax.tree_util.tree_map(lambda h, s: jnp.concatenate([h, s, h]), hinge, strut)
    yields = jnp.concatenate([jnp.full(nh, design.hinge_material.yield_strength),
                              jnp.full(ns, design.strut_material.yield_strength),
                              jnp.full(nh, design.hinge_material.yield_strength)])
    lengths = jnp.concatenate([jnp.zeros(1), jnp.cumsum(props.length)])
    fractions = lengths / lengths[-1]

    z0 = geometry.home_height(design)
    base = geometry.base_points(design)
    dirs = geometry.slider_directions(design)
    plat = geometry.platform_points(design)
    s0 = home_inputs(design)
    share = jnp.concatenate([jnp.zeros(nh), jnp.full(ns, 1.0 / ns), jnp.zeros(nh)])
    starts = base + s0[:, None] * dirs
    if not design.as_built:   # the drawing's code as before the error fields (bit for bit)
        ends = plat + jnp.array([0.0, 0.0, 1.0])[None, :] * z0
        axes = jax.vmap(beam.element_axes)(starts, ends)
        return LimbMesh(props, fractions, axes, base, dirs, plat, z0, yields, share, None, None,
                        None)
    home = as_built_home(design)
    axes = jax.vmap(beam.element_axes)(starts, platform_points_world(design, home))
    props = _per_limb_props(design, props, model)
    return LimbMesh(props, fractions, axes, base, dirs, plat, z0, yields, share,
                    euler_to_matrix(home[3:]).T @ axes, design.limb_length_errors, home)


def slider_end(mesh: LimbMesh, inputs):
    """Base ends B_i + s_i a_i of the limbs in mm, shape (6, 3), for slider inputs s (6,) in mm."""
    return mesh.base_points + inputs[:, None] * mesh.slider_directions


def platform_end(mesh: LimbMesh, centre, rotation):
    """Platform ends c + R_p M_i in mm, shape (6, 3)."""
    return centre[None, :] + mesh.platform_points @ rotation.T


def _element_nodes(mesh: LimbMesh, state: LimbState, inputs, centre, rotation):
    """(anchor, lever, triad) of the two nodes of every element, arrays (6, n_e, ...)."""
    n_limbs = N_LIMBS
    zero = jnp.zeros((n_limbs, 1, 3))
    anchors = jnp.concatenate([slider_end(mesh, inputs)[:, None], state.positions,
                               jnp.broadcast_to(centre, (n_limbs, 1, 3))], axis=1)
    levers = jnp.concatenate([zero, jnp.zeros_like(state.positions),
                              (mesh.platform_points @ rotation.T)[:, None]], axis=1)
    if mesh.platform_axes is None:
        rotations = jnp.concatenate([
            jnp.broadcast_to(jnp.eye(3), (n_limbs, 1, 3, 3)), state.rotations,
            jnp.broadcast_to(rotation, (n_limbs, 1, 3, 3))], axis=1)
        triads = rotations @ mesh.axes[:, None]
    else:
        triads = jnp.concatenate([mesh.axes[:, None], state.rotations @ mesh.axes[:, None],
                                  (rotation @ mesh.platform_axes)[:, None]], axis=1)
    node = (anchors, levers, triads)
    first = jax.tree_util.tree_map(lambda x: x[:, :-1], node)
    second = jax.tree_util.tree_map(lambda x: x[:, 1:], node)
    return first, second


def limb_props(mesh: LimbMesh, extensions):
    """The elements' properties with each limb's strut extension (6,) mm imposed, and its as-built
    length error:
    `imposed_stretch` (6, n_e), the rest as the mesh's; vmap it with `limb_axes`."""
    if mesh.length_errors is not None:
        extensions = extensions + mesh.length_errors
    return mesh.props._replace(imposed_stretch=extensions[:, None] * mesh.strut_share[None, :])


def _per_element(fn, mesh, state, inputs, centre, rotation, extensions):
    first, second = _element_nodes(mesh, state, inputs, centre, rotation)
    props = limb_props(mesh, extensions)
    return jax.vmap(jax.vmap(fn), in_axes=(0, 0, limb_axes(props)))(first, second, props)


def nodal_forces(element_forces):
    """Element forces (6, n_e, 12) -> nodal internal forces (6, n_e + 1, 6), N and N*mm. Node 0 is
    the slider end; the last node's entries act on the platform centre (dx, dphi of the body)."""
    pad = [(0, 0)] * (element_forces.ndim - 2)
    first = jnp.pad(element_forces[..., :6], pad + [(0, 1), (0, 0)])
    second = jnp.pad(element_forces[..., 6:], pad + [(1, 0), (0, 0)])
    return first + second


def element_kinematics(mesh: LimbMesh, state: LimbState, inputs, centre, rotation, extensions):
    """`beam.Kinematics` of every element, leading axes (6, n_e): what the element forces and
    closed-form tangents at one state share (`closed_form_forces`, `closed_form_tangents`).
    A state: interior nodes, slider inputs (6,) mm, platform centre (3,) mm and rotation
    (3, 3), strut extensions (6,) mm."""
    return _per_element(beam.element_kinematics, mesh, state, inputs, centre, rotation,
                        extensions)


def closed_form_forces(mesh: LimbMesh, kinematics):
    """Element forces (6, n_e, 12), N and N*mm, and their natural forces dU/dd (6, n_e, 7) for
    stress recovery, from `element_kinematics` (`beam.closed_form_forces`)."""
    return jax.vmap(jax.vmap(beam.closed_form_forces), in_axes=(0, limb_axes(mesh.props)))(
        kinematics, mesh.props)


def closed_form_tangents(mesh: LimbMesh, kinematics):
    """Closed-form element tangents (6, n_e, 12, 12) (`beam.closed_form_tangent`) from
    `element_kinematics`."""
    return jax.vmap(jax.vmap(beam.closed_form_tangent), in_axes=(0, limb_axes(mesh.props)))(
        kinematics, mesh.props)


def extension_forces(mesh: LimbMesh, kinematics):
    """The derivative of each limb's nodal internal forces by its strut extension, over nodes
    1 .. n_e (interior, then the limb's share on the platform), (6, n_e, 6) N/mm and N*mm/mm,
    from `element_kinematics` (`beam.imposed_stretch_forces`)."""
    column = jax.vmap(jax.vmap(beam.imposed_stretch_forces), in_axes=(
        0, limb_axes(mesh.props)))(kinematics, mesh.props)
    return nodal_forces(column * mesh.strut_share[None, :, None])[:, 1:]


def element_forces(mesh: LimbMesh, state: LimbState, inputs, centre, rotation, extensions):
    """`closed_form_forces` at a state: element forces (6, n_e, 12) and natural forces
    (6, n_e, 7)."""
    return closed_form_forces(mesh, element_kinematics(mesh, state, inputs, centre, rotation,
                                                       extensions))


def exact_tangents(mesh: LimbMesh, state: LimbState, inputs, centre, rotation, extensions):
    """Element forces (6, n_e, 12) and exact (autodiff) tangents (6, n_e, 12, 12) at a state
    (`beam.exact_tangent`)."""
    return _per_element(beam.exact_tangent, mesh, state, inputs, centre, rotation, extensions)


def element_energies(mesh: LimbMesh, state: LimbState, inputs, centre, rotation, extensions):
    """Strain energy (N*mm) of every element at a state, (6, n_e) (`beam.strain_energy`)."""
    def energy(node1, node2, props):
        (a1, m1, t1), (a2, m2, t2) = node1, node2
        return beam.strain_energy(a1 + m1, t1, a2 + m2, t2, props)

    return _per_element(energy, mesh, state, inputs, centre, rotation, extensions)


def element_stresses(mesh: LimbMesh, natural_forces):
    """Peak von Mises stress (MPa) of every element (6, n_e) from its natural forces
    (6, n_e, 7) (`beam.natural_stress`)."""
    return jax.vmap(jax.vmap(beam.natural_stress), in_axes=(0, limb_axes(mesh.props)))(
        natural_forces, mesh.props)


def hinge_stresses(mesh: LimbMesh, natural_forces, n_hinge: int):
    """Peak von Mises stress (MPa) in the base and platform hinge of each limb, shape (6, 2), from
    the elements' natural forces (6, n_e, 7) of `element_forces`."""
    stress = element_stresses(mesh, natural_forces)
    return jnp.stack([stress[:, :n_hinge].max(axis=1), stress[:, -n_hinge:].max(axis=1)], axis=1)


def bent_state(mesh: LimbMesh, inputs, centre, rotation, n_hinge: int,
               passes: int = 3) -> LimbState:
    """Starting shape for Newton: each hinge turned at constant rate (geodesically) from its
    clamp's orientation to the strut's, the strut aimed so that the bent limb closes onto the
    platform end (`passes` fixed-point corrections of its direction), the small remaining gap
    shared out along the limb by axial compliance.

    Closer to the solution than straight limbs, which are kinked at the clamps: measured on the
    paper's design (a), 27 N, the inverse solve needs 3 Newton iterations from it against 4 from
    a strut along the slider-to-platform chord.
    """
    start, end = slider_end(mesh, inputs), platform_end(mesh, centre, rotation)
    if mesh.home_pose is not None:
        rotation = rotation @ euler_to_matrix(mesh.home_pose[3:]).T  # the clamps' turn from home
    h = mesh.fractions[n_hinge]
    n_strut = mesh.fractions.shape[0] - 1 - 2 * n_hinge
    mids = 0.5 * (mesh.fractions[1:] + mesh.fractions[:-1])

    def turn(frac, to_strut, to_platform):
        f_base = jnp.clip(frac / h, 0.0, 1.0)
        f_plat = jnp.clip((frac - (1.0 - h)) / h, 0.0, 1.0)
        return jax.vmap(lambda a, b: exp_so3(f_base * a) @ exp_so3(f_plat * b))(
            to_strut, to_platform)

    def shape(direction):
        strut = jax.vmap(align)(mesh.axes[:, :, 0], direction)        # (6, 3, 3)
        to_platform = jax.vmap(lambda q: log_so3(q.T @ rotation))(strut)
        to_strut = jax.vmap(log_so3)(strut)
        turns = jax.vmap(turn, in_axes=(0, None, None))(mids, to_strut, to_platform)
        steps = jnp.einsum("e,elij,lj->lei", mesh.props.length, turns,
                           mesh.axes[:, :, 0])                        # element chords (6, n_e, 3)
        return steps, to_strut, to_platform

    def unit(v):
        return v / jnp.linalg.norm(v, axis=1, keepdims=True)

    def correct(_, carry):
        steps, to_strut, to_platform = shape(carry[0])
        hinges = jnp.sum(steps[:, :n_hinge], 1) + jnp.sum(steps[:, n_hinge + n_strut:], 1)
        return unit(end - start - hinges), steps, to_strut, to_platform

    # `passes` corrections of the direction, and the shape of the last in one more iteration:
    # a loop, so that the shape is traced and compiled once.
    zero = jnp.zeros((N_LIMBS, 3))
    first = (unit(end - start), jnp.zeros((N_LIMBS, mids.shape[0], 3)), zero, zero)
    _, steps, to_strut, to_platform = jax.lax.fori_loop(0, passes + 1, correct, first)
    path = start[:, None, :] + jnp.cumsum(steps, axis=1)               # nodes 1 .. n_e
    gap = end - path[:, -1]
    compliance = jnp.cumsum(1.0 / mesh.props.natural_stiffness[..., 0, 0], axis=-1)
    share = jnp.broadcast_to(compliance[..., :-1] / compliance[..., -1:],
                             (N_LIMBS, compliance.shape[-1] - 1))
    positions = path[:, :-1] + share[:, :, None] * gap[:, None, :]
    rotations = jnp.moveaxis(
        jax.vmap(turn, in_axes=(0, None, None))(mesh.fractions[1:-1], to_strut, to_platform),
        0, 1)
    return LimbState(positions, rotations)
