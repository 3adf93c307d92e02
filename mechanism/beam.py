"""Straight 3D beam elements: the linear 12x12 stiffness and one corotational nonlinear element.

Local frame of an element: x along the axis from node 1 to node 2, y and z the section axes.
Nodal degrees of freedom are ordered (ux, uy, uz, rx, ry, rz) at node 1, then at node 2:
displacements in mm, rotations in rad; forces in N, moments in N*mm.

The nonlinear element is corotational (Crisfield, "Non-linear Finite Element Analysis of Solids and
Structures", Vol. 2, 1997, ch. 17; Battini & Pacoste, Comput. Methods Appl. Mech. Engrg. 191, 2002):
a frame that follows the element's rigid motion, exact finite rotations measured against it
(log map), and the linear Timoshenko element for what is left. A rigid motion stores no energy, the
tangent at the straight unloaded state is exactly the linear 12x12, and internal forces and tangents
come from the strain energy by automatic differentiation.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .rotation import exp_so3, log_so3
from .section import Section


# Local deformation modes of the corotational element, as indices into the 12 local dofs:
# axial stretch (ux at node 2) and the three rotations at each node.
_NATURAL = jnp.array([6, 3, 4, 5, 9, 10, 11])


def linear_stiffness(section: Section, length, youngs_modulus, shear_modulus, shear: bool = True):
    """Linear 12x12 stiffness of a straight 3D beam in its local frame (the paper's Eq. 1).

    Timoshenko beam with the shear parameters Phi = 12 E I / (kappa G A l^2) (Przemieniecki,
    "Theory of Matrix Structural Analysis", 1968, sec. 5.6); `shear=False` gives Euler-Bernoulli.

    Args:
        section: Section; area mm^2, inertias mm^4, shear factors.
        length: Element length l in mm.
        youngs_modulus, shear_modulus: E and G in MPa.
        shear: Include shear deformation.

    Returns:
        (12, 12) matrix: N/mm, N/rad, N*mm/rad blocks.
    """
    E, G, l = youngs_modulus, shear_modulus, length
    A, Iy, Iz, J = section.area, section.inertia_y, section.inertia_z, section.torsion
    on = 1.0 if shear else 0.0
    phi_z = on * 12 * E * Iz / (section.shear_factor_y * G * A * l**2)  # bending in x-y, shear along y
    phi_y = on * 12 * E * Iy / (section.shear_factor_z * G * A * l**2)  # bending in x-z, shear along z
    a = E * Iz / ((1 + phi_z) * l**3)
    b = E * Iy / ((1 + phi_y) * l**3)
    ea, gj = E * A / l, G * J / l
    k = jnp.zeros((12, 12))
    entries = [
        (0, 0, ea), (0, 6, -ea), (6, 6, ea),
        (3, 3, gj), (3, 9, -gj), (9, 9, gj),
        (1, 1, 12 * a), (1, 5, 6 * a * l), (1, 7, -12 * a), (1, 11, 6 * a * l),
        (5, 5, (4 + phi_z) * a * l**2), (5, 7, -6 * a * l), (5, 11, (2 - phi_z) * a * l**2),
        (7, 7, 12 * a), (7, 11, -6 * a * l), (11, 11, (4 + phi_z) * a * l**2),
        (2, 2, 12 * b), (2, 4, -6 * b * l), (2, 8, -12 * b), (2, 10, -6 * b * l),
        (4, 4, (4 + phi_y) * b * l**2), (4, 8, 6 * b * l), (4, 10, (2 - phi_y) * b * l**2),
        (8, 8, 12 * b), (8, 10, 6 * b * l), (10, 10, (4 + phi_y) * b * l**2),
    ]
    for i, j, v in entries:
        k = k.at[i, j].set(v)
        k = k.at[j, i].set(v)
    return k


def to_global(k_local, frame):
    """T^T K T: a 12x12 local matrix in global axes; `frame` (3, 3) has the local axes as columns."""
    t = jnp.kron(jnp.eye(4), frame.T)
    return t.T @ k_local @ t


class ElementProperties(NamedTuple):
    """What the corotational element needs: natural stiffness (7, 7), reference length l0 (mm),
    and the section data for stress recovery (area mm^2, bending inertia mm^4, torsion mm^4,
    outer radius mm)."""

    natural_stiffness: jax.Array
    local_stiffness: jax.Array
    length: jax.Array
    area: jax.Array
    inertia: jax.Array
    torsion: jax.Array
    outer_radius: jax.Array


def element_properties(section: Section, length, youngs_modulus, shear_modulus,
                       shear: bool = True) -> ElementProperties:
    """Properties of one corotational element (circular-symmetric stress recovery)."""
    k = linear_stiffness(section, length, youngs_modulus, shear_modulus, shear)
    return ElementProperties(k[_NATURAL][:, _NATURAL], k, jnp.asarray(length, jnp.float64),
                             section.area, jnp.maximum(section.inertia_y, section.inertia_z),
                             section.torsion, section.outer_radius)


def corotated_frame(x1, t1, x2, t2):
    """Element frame following its rigid motion: x along the chord, z normal to the chord and the
    mean of the nodal y axes (Crisfield 1997, eq. 17.59). Columns are the axes, shape (3, 3)."""
    chord = x2 - x1
    e1 = chord / jnp.linalg.norm(chord)
    q = 0.5 * (t1[:, 1] + t2[:, 1])
    e3 = jnp.cross(e1, q)
    e3 = e3 / jnp.linalg.norm(e3)
    return jnp.stack([e1, jnp.cross(e3, e1), e3], axis=1)


def natural_deformation(x1, t1, x2, t2, length):
    """Local deformations [stretch in mm, node-1 rotation (3), node-2 rotation (3) in rad].

    Args:
        x1, x2: Current node positions in mm, shape (3,).
        t1, t2: Current nodal triads (3, 3), equal to the element axes in the reference state.
        length: Reference length l0 in mm.
    """
    frame = corotated_frame(x1, t1, x2, t2)
    stretch = jnp.linalg.norm(x2 - x1) - length
    return jnp.concatenate([stretch[None], log_so3(frame.T @ t1), log_so3(frame.T @ t2)])


def strain_energy(x1, t1, x2, t2, props: ElementProperties):
    """Strain energy of one corotational element in N*mm."""
    d = natural_deformation(x1, t1, x2, t2, props.length)
    return 0.5 * d @ props.natural_stiffness @ d


def _incremented_energy(delta, node1, node2, props):
    """Energy after spatial increments delta = (dx1, dphi1, dx2, dphi2) of the two nodes.

    A node is (anchor, lever, triad) with position anchor + lever: its increment moves the anchor
    by dx and turns lever and triad by exp(dphi). A free node has a zero lever; a node carried by
    a rigid body (the platform) has the body's centre as anchor, so (dx, dphi) are the body's.
    """
    (a1, m1, t1), (a2, m2, t2) = node1, node2
    r1, r2 = exp_so3(delta[3:6]), exp_so3(delta[9:12])
    x1 = a1 + delta[0:3] + r1 @ m1
    x2 = a2 + delta[6:9] + r2 @ m2
    return strain_energy(x1, r1 @ t1, x2, r2 @ t2, props)


def energy_gradient(node1, node2, props):
    """Internal force vector (12,) of one element at its current state: N and N*mm."""
    return jax.grad(_incremented_energy)(jnp.zeros(12), node1, node2, props)


def energy_tangent(node1, node2, props):
    """Internal forces (12,) and tangent stiffness (12, 12) of one element at its current state,
    with respect to spatial increments (dx1, dphi1, dx2, dphi2)."""
    grad = jax.grad(_incremented_energy)
    zero = jnp.zeros(12)
    return grad(zero, node1, node2, props), jax.jacfwd(grad)(zero, node1, node2, props)


def peak_stress(x1, t1, x2, t2, props: ElementProperties):
    """Peak von Mises stress (MPa) at the outer fibre of either end of one element.

    Axial force N, bending moment M and torque T from the natural forces; sigma = |N|/A + |M| c / I,
    tau = |T| c / J, von Mises sqrt(sigma^2 + 3 tau^2) (transverse shear, zero at the outer fibre,
    is left out).
    """
    d = natural_deformation(x1, t1, x2, t2, props.length)
    f = props.natural_stiffness @ d
    axial, torque = f[0], f[4]
    c = props.outer_radius
    m1 = jnp.sqrt(f[2] ** 2 + f[3] ** 2 + 1e-300)
    m2 = jnp.sqrt(f[5] ** 2 + f[6] ** 2 + 1e-300)
    sigma = jnp.abs(axial) / props.area + jnp.maximum(m1, m2) * c / props.inertia
    tau = jnp.abs(torque) * c / props.torsion
    return jnp.sqrt(sigma**2 + 3 * tau**2)


def corotated_tangent(node1, node2, props: ElementProperties):
    """Internal forces (12,) (exact) and an approximate tangent (12, 12): the linear stiffness
    turned into the current corotated frame plus the axial force's string stiffness, leaving out
    the moments' stress stiffness.

    Cheap (no second derivatives); a Newton iteration with it converges linearly, at a rate set
    by the neglected stress stiffness, to the same equilibrium as with the exact tangent.
    """
    return energy_gradient(node1, node2, props), corotated_stiffness(node1, node2, props)


def corotated_stiffness(node1, node2, props: ElementProperties):
    """The approximate tangent of `corotated_tangent` alone, (12, 12)."""
    (a1, m1, t1), (a2, m2, t2) = node1, node2
    frame = corotated_frame(a1 + m1, t1, a2 + m2, t2)
    # Block (i, j) of T^T K T is R K_ij R^T for the 3x3 blocks of the local matrix.
    blocks = props.local_stiffness.reshape(4, 3, 4, 3)
    k = jnp.einsum("ab,ibjc,dc->iajd", frame, blocks, frame).reshape(12, 12)
    # The axial force's string stiffness (N / l) (I - e1 e1^T) on the relative translation: the
    # one stress-stiffness term that matters for limbs whose lateral stiffness comes from soft
    # hinges (it sets the convergence rate without it, measured ~0.25 per iteration).
    chord = (a2 + m2) - (a1 + m1)
    length = jnp.linalg.norm(chord)
    axial = props.natural_stiffness[0, 0] * (length - props.length)
    string = axial / length * (jnp.eye(3) - jnp.outer(frame[:, 0], frame[:, 0]))
    z = jnp.zeros((3, 3))
    k = k + jnp.block([[string, z, -string, z], [z, z, z, z], [-string, z, string, z],
                       [z, z, z, z]])
    # Nodes carried by a rigid body at lever m: (dx, dphi)_node = [[I, -[m]x], [0, I]] (dx, dphi).
    z, i = jnp.zeros((3, 3)), jnp.eye(3)
    lever = jnp.block([[i, -_skew(m1), z, z], [z, i, z, z], [z, z, i, -_skew(m2)], [z, z, z, i]])
    return lever.T @ k @ lever


def _skew(v):
    return jnp.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
