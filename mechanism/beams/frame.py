"""A general frame of straight 3D beams: nodes, connectivity, sections, materials, assembly.

Used for any beam structure, not only the limb (the published large-deflection benchmarks are run
on it). The state is the node positions (n, 3) in mm and node rotations (n, 3, 3) relative to the
reference (identity at rest); element e's nodal triads are rotation_i @ axes_e. Assembly gives the
dense internal force vector and tangent in the order (ux, uy, uz, rx, ry, rz) per node, with respect
to spatial increments (rotations as exp(dphi) @ rotation), and, where the frame has a density,
the consistent mass matrix (`assemble_mass`). Static solves: `frame_solve`; modes:
`modes.eigenmodes` of the tangent and the mass.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import beam
from .section import Section


class Frame(NamedTuple):
    """A frame of straight beams in its stress-free reference configuration.

    Attributes:
        nodes: (n, 3) reference node positions, mm.
        connectivity: (m, 2) node indices of each element (numpy ints).
        axes: (m, 3, 3) reference element frames, columns = local x (along the beam), y, z.
        props: `beam.ElementProperties` batched over the m elements.
        masses: (m, 12, 12) local consistent mass matrices (`beam.consistent_mass`), t, t*mm,
            t*mm^2; None for a frame made without a density.
    """

    nodes: jax.Array
    connectivity: np.ndarray
    axes: jax.Array
    props: beam.ElementProperties
    masses: jax.Array | None = None


class FrameState(NamedTuple):
    """Deformed configuration: positions (n, 3) in mm, rotations (n, 3, 3) from the reference."""

    positions: jax.Array
    rotations: jax.Array


def make_frame(nodes, connectivity, section: Section, youngs_modulus, shear_modulus,
               model: beam.BeamModel = beam.BeamModel(), up=(0.0, 0.0, 1.0),
               density=None) -> Frame:
    """A frame with one section and material for every element.

    Args:
        nodes: (n, 3) node positions in mm.
        connectivity: (m, 2) node indices.
        section: Section shared by all elements (mm^2, mm^4).
        youngs_modulus, shear_modulus: E and G in MPa (may be traced: differentiable).
        model: The element theory (`beam.BeamModel`: shear, bowing).
        up: Vector fixing the element y axes (see `beam.element_axes`).
        density: Mass density in t/mm^3 for the consistent masses (`assemble_mass`); None: no
            masses.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    connectivity = np.asarray(connectivity, dtype=np.int64)
    start, end = nodes[connectivity[:, 0]], nodes[connectivity[:, 1]]
    axes = jax.vmap(beam.element_axes, in_axes=(0, 0, None))(start, end, jnp.asarray(up))
    lengths = np.linalg.norm(end - start, axis=1)
    props = jax.vmap(lambda l: beam.element_properties(section, l, youngs_modulus, shear_modulus,
                                                        model))(jnp.asarray(lengths))
    masses = None if density is None else jax.vmap(
        lambda l: beam.consistent_mass(section, l, density, youngs_modulus, shear_modulus,
                                       model))(jnp.asarray(lengths))
    return Frame(jnp.asarray(nodes), connectivity, axes, props, masses)


def rest_state(frame: Frame) -> FrameState:
    """The undeformed state."""
    n = frame.nodes.shape[0]
    return FrameState(frame.nodes, jnp.broadcast_to(jnp.eye(3), (n, 3, 3)))


def _element_nodes(frame: Frame, state: FrameState):
    i, j = frame.connectivity[:, 0], frame.connectivity[:, 1]
    zero = jnp.zeros((len(i), 3))
    t1 = state.rotations[i] @ frame.axes
    t2 = state.rotations[j] @ frame.axes
    return (state.positions[i], zero, t1), (state.positions[j], zero, t2)


def _element_dofs(frame: Frame):
    dofs = 6 * frame.connectivity[:, :, None] + np.arange(6)[None, None, :]
    return dofs.reshape(len(frame.connectivity), 12)


def element_kinematics(frame: Frame, state: FrameState):
    """`beam.Kinematics` of every element (leading axis m)."""
    node1, node2 = _element_nodes(frame, state)
    return jax.vmap(beam.element_kinematics)(node1, node2, frame.props)


def assemble_forces(frame: Frame, kinematics):
    """Internal forces (6n,) in N, N*mm from the elements' `element_kinematics` (closed form,
    equal to the autodiff gradient of the energy to round-off)."""
    g, _ = jax.vmap(beam.closed_form_forces)(kinematics, frame.props)
    return jnp.zeros(6 * frame.nodes.shape[0]).at[_element_dofs(frame)].add(g)


def assemble_tangent(frame: Frame, state: FrameState, kinematics=None, exact: bool = True):
    """Tangent (6n, 6n) at `state` (dense): exact (autodiff, `beam.exact_tangent`) or closed
    form (`beam.closed_form_tangent`, from `kinematics`)."""
    if exact:
        node1, node2 = _element_nodes(frame, state)
        h = jax.vmap(beam.exact_tangent)(node1, node2, frame.props)[1]
    else:
        h = jax.vmap(beam.closed_form_tangent)(kinematics, frame.props)
    dofs = _element_dofs(frame)
    ndof = 6 * frame.nodes.shape[0]
    return jnp.zeros((ndof, ndof)).at[dofs[:, :, None], dofs[:, None, :]].add(h)


def assemble_mass(frame: Frame, state: FrameState):
    """The consistent mass matrix (6n, 6n) at `state` (dense; t, t*mm, t*mm^2): each element's
    local mass (`Frame.masses`) turned into global axes by its corotated frame there, with
    respect to the spatial increments of the tangent (`assemble_tangent`)."""
    if frame.masses is None:
        raise ValueError("the frame has no masses: make it with a density (make_frame)")
    frames = element_kinematics(frame, state).frame
    m = jax.vmap(beam.to_global)(frame.masses, frames)
    dofs = _element_dofs(frame)
    ndof = 6 * frame.nodes.shape[0]
    return jnp.zeros((ndof, ndof)).at[dofs[:, :, None], dofs[:, None, :]].add(m)


def energy(frame: Frame, state: FrameState):
    """Total strain energy in N*mm."""
    node1, node2 = _element_nodes(frame, state)
    return jnp.sum(jax.vmap(lambda a, b, p: beam.strain_energy(a[0], a[2], b[0], b[2], p))(
        node1, node2, frame.props))


def element_stresses(frame: Frame, state: FrameState):
    """Peak von Mises stress of each element, MPa, shape (m,)."""
    node1, node2 = _element_nodes(frame, state)
    return jax.vmap(lambda a, b, p: beam.peak_stress(a[0], a[2], b[0], b[2], p))(
        node1, node2, frame.props)
