"""A general frame of straight 3D beams: nodes, connectivity, sections, materials, assembly.

Used for any beam structure, not only the limb (the published large-deflection benchmarks are run
on it). The state is the node positions (n, 3) in mm and node rotations (n, 3, 3) relative to the
reference (identity at rest); element e's nodal triads are rotation_i @ axes_e. Assembly gives the
dense internal force vector and tangent in the order (ux, uy, uz, rx, ry, rz) per node, with respect
to spatial increments (rotations as exp(dphi) @ rotation). Static solves live in `equilibrium`.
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
    """

    nodes: jax.Array
    connectivity: np.ndarray
    axes: jax.Array
    props: beam.ElementProperties


class FrameState(NamedTuple):
    """Deformed configuration: positions (n, 3) in mm, rotations (n, 3, 3) from the reference."""

    positions: jax.Array
    rotations: jax.Array


def element_axes(start, end, up=(0.0, 0.0, 1.0)):
    """Frame of a beam from `start` to `end`: x along it, y = normalised up x x (or the global y if
    the beam is parallel to `up`), z = x cross y. Shape (3, 3), columns the axes."""
    start, end, up = (np.asarray(v, dtype=np.float64) for v in (start, end, up))
    ex = (end - start) / np.linalg.norm(end - start)
    ey = np.cross(up, ex)
    if np.linalg.norm(ey) < 1e-9:
        ey = np.cross([0.0, 1.0, 0.0], ex) if abs(ex[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], ex)
    ey = ey / np.linalg.norm(ey)
    return np.stack([ex, ey, np.cross(ex, ey)], axis=1)


def make_frame(nodes, connectivity, section: Section, youngs_modulus, shear_modulus,
               shear: bool = True, up=(0.0, 0.0, 1.0), bowing: bool = True) -> Frame:
    """A frame with one section and material for every element.

    Args:
        nodes: (n, 3) node positions in mm.
        connectivity: (m, 2) node indices.
        section: Section shared by all elements (mm^2, mm^4).
        youngs_modulus, shear_modulus: E and G in MPa.
        shear: Timoshenko (True) or Euler-Bernoulli (False) elements.
        up: Vector fixing the element y axes (see `element_axes`).
        bowing: Local axial strain with the bowing term (see `beam`); False gives the plain
            corotational element of most FE codes.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    connectivity = np.asarray(connectivity, dtype=np.int64)
    axes = np.stack([element_axes(nodes[i], nodes[j], up) for i, j in connectivity])
    lengths = np.linalg.norm(nodes[connectivity[:, 1]] - nodes[connectivity[:, 0]], axis=1)
    props = jax.vmap(lambda l: beam.element_properties(section, l, youngs_modulus, shear_modulus,
                                                        shear, bowing))(jnp.asarray(lengths))
    return Frame(jnp.asarray(nodes), connectivity, jnp.asarray(axes), props)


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


def assemble(frame: Frame, state: FrameState):
    """Internal forces (6n,) in N, N*mm and tangent (6n, 6n) at `state` (dense)."""
    node1, node2 = _element_nodes(frame, state)
    g, h = jax.vmap(beam.energy_tangent)(node1, node2, frame.props)
    dofs = _element_dofs(frame)
    ndof = 6 * frame.nodes.shape[0]
    force = jnp.zeros(ndof).at[dofs].add(g)
    tangent = jnp.zeros((ndof, ndof)).at[dofs[:, :, None], dofs[:, None, :]].add(h)
    return force, tangent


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
