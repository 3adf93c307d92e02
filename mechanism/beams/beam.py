"""Straight 3D beam elements: the linear 12x12 stiffness and one corotational nonlinear element.

Local frame of an element: x along the axis from node 1 to node 2, y and z the section axes.
Nodal degrees of freedom are ordered (ux, uy, uz, rx, ry, rz) at node 1, then at node 2:
displacements in mm, rotations in rad; forces in N, moments in N*mm.

The nonlinear element is corotational (Crisfield, "Non-linear Finite Element Analysis of Solids and
Structures", Vol. 2, 1997, ch. 17; Battini & Pacoste, Comput. Methods Appl. Mech. Engrg. 191, 2002):
a frame that follows the element's rigid motion, exact finite rotations measured against it
(log map), and the linear Timoshenko element for what is left, with the local axial strain taking
the "bowing" of the bent element into account (the local shallow-arch strain of Pacoste & Eriksson,
Comput. Methods Appl. Mech. Engrg. 144, 1997; Crisfield 1997, sec. 17.2): the chord of a bent element
is shorter than its centreline, and without the bowing term that shortening is charged as axial
compression, an O(h^2) error that dominates coarse meshes. A rigid motion stores no energy, the
tangent at the straight unloaded state is exactly the linear 12x12.

Forces and tangents of one element come in a grid of four:

    | by nodes (anchor, lever, triad)  | exact: autodiff of the energy | closed form            |
    | internal forces (12,)            | `exact_forces`                | `closed_form_forces`   |
    | forces and tangent (12, 12)      | `exact_tangent`               | `closed_form_tangent`  |

The closed-form pair works from the element's `Kinematics` (`element_kinematics`), which the
forces at a state and the next tangent share. The closed-form forces equal the exact ones to
round-off; the closed-form tangent is exact but for second-order terms in the local rotations
(Newton's path only: every solve balances the exact forces). `BeamModel` holds the element theory.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import pytree
from ..core.rotation import exp_so3, left_jacobian_inverse, log_so3, vee
from .section import Section


# Local deformation modes of the corotational element, as indices into the 12 local dofs:
# axial stretch (ux at node 2) and the three rotations at each node.
_NATURAL = np.array([6, 3, 4, 5, 9, 10, 11])


@pytree.serializable
@dataclasses.dataclass(frozen=True)
class BeamModel:
    """The element theory (hashable: static under jit; results that re-evaluate a state carry it).

    Attributes:
        shear: Timoshenko elements (True) or shear-rigid Euler-Bernoulli ones (False), in the
            stiffness and in the consistent mass (`consistent_mass`).
        bowing: The local axial strain with the bowing term (True: converges as h^4) or the plain
            corotational strain of most FE codes (False: h^2; for like-for-like FE checks).
        rotary_inertia: The consistent mass with the sections' rotary inertia in bending (True)
            or translational and torsional inertia only (False: OpenSees' elasticBeamColumn
            with -cMass, for like-for-like FE checks).
    """

    shear: bool = True
    bowing: bool = True
    rotary_inertia: bool = True

    def __post_init__(self):
        for name in ("shear", "bowing", "rotary_inertia"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"BeamModel.{name} must be a bool, got {getattr(self, name)!r}")


PLAIN_COROTATIONAL = BeamModel(shear=False, bowing=False, rotary_inertia=False)
"""Euler-Bernoulli elements with the plain corotational strain and no rotary inertia: OpenSees'
elasticBeamColumn with its Corotational transformation and -cMass (`mechanism.verify.fe`)."""


def element_axes(start, end, up=(0.0, 0.0, 1.0)):
    """Reference frame of a beam from `start` to `end` (mm): x along it, y = up x x normalised
    (the global y, or x where the beam is parallel to y, if the beam is parallel to `up`),
    z = x cross y. Shape (3, 3), columns the axes."""
    start, end, up = (jnp.asarray(v, dtype=jnp.float64) for v in (start, end, up))
    ex = (end - start) / jnp.linalg.norm(end - start)
    ey = jnp.cross(up, ex)
    other = jnp.where(jnp.abs(ex[1]) < 0.9, jnp.array([0.0, 1.0, 0.0]), jnp.array([1.0, 0.0, 0.0]))
    ey = jnp.where(jnp.linalg.norm(ey) < 1e-9, jnp.cross(other, ex), ey)
    ey = ey / jnp.linalg.norm(ey)
    return jnp.stack([ex, ey, jnp.cross(ex, ey)], axis=1)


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
    # One scatter of every entry and its mirror image (one .at[].set per entry traced 1700
    # equations into each solve).
    rows = np.array([i for i, _, _ in entries] + [j for _, j, _ in entries])
    cols = np.array([j for _, j, _ in entries] + [i for i, _, _ in entries])
    values = jnp.stack([jnp.asarray(v, jnp.float64) for _, _, v in entries])
    return jnp.zeros((12, 12)).at[rows, cols].set(jnp.concatenate([values, values]))


def _symmetric(entries):
    """A 12x12 symmetric matrix from its upper entries (i, j, value), in one scatter."""
    both = list(entries) + [(j, i, v) for i, j, v in entries if i != j]
    values = jnp.stack([jnp.asarray(v, jnp.float64) for _, _, v in both])
    return jnp.zeros((12, 12)).at[np.array([i for i, _, _ in both]),
                                  np.array([j for _, j, _ in both])].set(values)


def consistent_mass(section: Section, length, density, youngs_modulus, shear_modulus,
                    model: BeamModel = BeamModel()):
    """Consistent mass matrix (12, 12) of a straight 3D beam in its local frame, t (N s^2/mm),
    t*mm and t*mm^2 blocks, dofs as `linear_stiffness`.

    Axial and torsional: linear interpolation, rho A l (1/3, 1/6) and rho J l (1/3, 1/6) (the
    polar moment of the section's mass; J = I_y + I_z for a circle). Bending: the translational
    and rotary inertia of the Timoshenko beam interpolated by the exact static deflection shapes
    of the shear-flexible element, with the shear parameters Phi of `linear_stiffness`
    (Przemieniecki, "Theory of Matrix Structural Analysis", 1968, sec. 11.6, eq. 11.41-11.42;
    Friedman & Kosmatka, Comput. Struct. 47, 1993); Phi = 0 for Euler-Bernoulli (`model.shear`
    False): Archer's consistent mass, rho A l / 420 (156, 22 l, 54, -13 l, 4 l^2, ...) (Archer,
    J. Struct. Div. ASCE 89, 1963) plus its rotary part rho I / (30 l) (36, 3 l, ...).
    `model.rotary_inertia` False drops the rotary part of bending (OpenSees' -cMass).

    Args:
        section: Section (mm^2, mm^4, shear factors).
        length: Element length l, mm.
        density: rho, t/mm^3.
        youngs_modulus, shear_modulus: E and G in MPa (for Phi).
        model: `BeamModel` (shear, rotary_inertia).
    """
    E, G, l, rho = youngs_modulus, shear_modulus, length, density
    A, Iy, Iz, J = section.area, section.inertia_y, section.inertia_z, section.torsion
    on = 1.0 if model.shear else 0.0
    rotary = 1.0 if model.rotary_inertia else 0.0
    m = rho * A * l
    entries = [(0, 0, m / 3), (0, 6, m / 6), (6, 6, m / 3),
               (3, 3, rho * (Iy + Iz) * l / 3), (3, 9, rho * (Iy + Iz) * l / 6),
               (9, 9, rho * (Iy + Iz) * l / 3)]
    # Per bending plane (v, theta) at both nodes; theta = dv/dx in x-y (uy, rz: sign +1) and
    # -dw/dx in x-z (uz, ry: sign -1), which flips the couplings of a translation to a rotation.
    for (v1, t1, v2, t2), inertia, factor, sign in (
            ((1, 5, 7, 11), Iz, section.shear_factor_y, 1.0),
            ((2, 4, 8, 10), Iy, section.shear_factor_z, -1.0)):
        phi = on * 12 * E * inertia / (factor * G * A * l**2)
        d = (1 + phi) ** 2
        mt = m / d
        mr = rotary * rho * inertia / (d * l)
        a = mt * (13 / 35 + 7 * phi / 10 + phi**2 / 3) + mr * 6 / 5
        b = mt * (11 / 210 + 11 * phi / 120 + phi**2 / 24) * l + mr * (1 / 10 - phi / 2) * l
        c = mt * (9 / 70 + 3 * phi / 10 + phi**2 / 6) - mr * 6 / 5
        e = -mt * (13 / 420 + 3 * phi / 40 + phi**2 / 24) * l + mr * (1 / 10 - phi / 2) * l
        f = mt * (1 / 105 + phi / 60 + phi**2 / 120) * l**2 \
            + mr * (2 / 15 + phi / 6 + phi**2 / 3) * l**2
        g = -mt * (1 / 140 + phi / 60 + phi**2 / 120) * l**2 \
            - mr * (1 / 30 + phi / 6 - phi**2 / 6) * l**2
        entries += [(v1, v1, a), (v1, t1, sign * b), (v1, v2, c), (v1, t2, sign * e),
                    (t1, t1, f), (t1, v2, -sign * e), (t1, t2, g),
                    (v2, v2, a), (v2, t2, -sign * b), (t2, t2, f)]
    return _symmetric(entries)


def to_global(k_local, frame):
    """T^T K T: a 12x12 local matrix in global axes; `frame` (3, 3) has the local axes as columns."""
    t = jnp.kron(jnp.eye(4), frame.T)
    return t.T @ k_local @ t


class ElementProperties(NamedTuple):
    """What the corotational element needs: natural stiffness (7, 7), local linear stiffness
    (12, 12), reference length l0 (mm), the section data for stress recovery (area mm^2, bending
    inertia mm^4, torsion mm^4, outer radius mm), `bowing` (1.0: local strain with the bowing
    term, 0.0: linear local strain, as in the plain corotational elements of most FE codes) and
    `imposed_stretch` (mm): a length change imposed on the element, an eigenstrain (a PZT's free
    extension, thermal expansion): the element is stress-free at length l0 + imposed_stretch."""

    natural_stiffness: jax.Array
    local_stiffness: jax.Array
    length: jax.Array
    area: jax.Array
    inertia: jax.Array
    torsion: jax.Array
    outer_radius: jax.Array
    bowing: jax.Array
    imposed_stretch: jax.Array = 0.0


def element_properties(section: Section, length, youngs_modulus, shear_modulus,
                       model: BeamModel = BeamModel()) -> ElementProperties:
    """Properties of one corotational element (circular-symmetric stress recovery); length in mm,
    moduli in MPa."""
    k = linear_stiffness(section, length, youngs_modulus, shear_modulus, model.shear)
    return ElementProperties(k[_NATURAL][:, _NATURAL], k, jnp.asarray(length, jnp.float64),
                             section.area, jnp.maximum(section.inertia_y, section.inertia_z),
                             section.torsion, section.outer_radius,
                             jnp.asarray(1.0 if model.bowing else 0.0), jnp.zeros(()))


_AXIAL = np.zeros((12, 12))
_AXIAL[np.ix_([0, 6], [0, 6])] = 1.0


def axially_scaled(props: ElementProperties, factor) -> ElementProperties:
    """`props` with the axial stiffness EA times `factor` (the axial rows and columns of the local
    stiffness, to which a straight beam's bending and torsion do not couple); the section data
    for stress recovery kept."""
    scale = 1.0 + (jnp.asarray(factor)[..., None, None] - 1.0) * _AXIAL
    local = props.local_stiffness * jnp.broadcast_to(scale, props.local_stiffness.shape)
    return props._replace(local_stiffness=local,
                          natural_stiffness=local[..., _NATURAL[:, None], _NATURAL])


def corotated_frame(x1, t1, x2, t2):
    """Element frame following its rigid motion: x along the chord, z normal to the chord and the
    mean of the nodal y axes (Crisfield 1997, eq. 17.59). Columns are the axes, shape (3, 3)."""
    chord = x2 - x1
    e1 = chord / jnp.linalg.norm(chord)
    q = 0.5 * (t1[:, 1] + t2[:, 1])
    e3 = jnp.cross(e1, q)
    e3 = e3 / jnp.linalg.norm(e3)
    return jnp.stack([e1, jnp.cross(e3, e1), e3], axis=1)


def natural_deformation(x1, t1, x2, t2, length, imposed=0.0):
    """Local deformations [stretch in mm, node-1 rotation (3), node-2 rotation (3) in rad].

    Args:
        x1, x2: Current node positions in mm, shape (3,).
        t1, t2: Current nodal triads (3, 3), equal to the element axes in the reference state.
        length: Reference length l0 in mm.
        imposed: Imposed stretch in mm (`ElementProperties.imposed_stretch`): the elastic
            stretch is the chord's less it.
    """
    frame = corotated_frame(x1, t1, x2, t2)
    stretch = jnp.linalg.norm(x2 - x1) - length - imposed
    return jnp.concatenate([stretch[None], log_so3(frame.T @ t1), log_so3(frame.T @ t2)])


# Bowing: the mean axial strain of a cubic (Hermite) deflection with end slopes t1, t2 relative to
# the chord exceeds the chord's by (2 t1^2 - t1 t2 + 2 t2^2) / 30 per bending plane.
_BOW = np.array([[4.0, -1.0], [-1.0, 4.0]]) / 30.0     # its Hessian in (t1, t2)
_BENDING = np.array([[2, 5], [3, 6]])                    # (t1, t2) indices in d, per plane


def bowing_strain(d):
    """The bowing term of the local axial strain (dimensionless) for natural deformations d."""
    t = d[_BENDING]                                       # (2 planes, 2 nodes)
    return 0.5 * jnp.sum(t * (t @ _BOW))


def effective_deformation(d, props: ElementProperties):
    """d with the stretch replaced by the effective stretch u + l0 * bowing (mm)."""
    return d.at[0].add(props.bowing * props.length * bowing_strain(d))


def natural_energy(d, props: ElementProperties):
    """Strain energy (N*mm) as a function of the natural deformations d (7,)."""
    d = effective_deformation(d, props)
    return 0.5 * d @ props.natural_stiffness @ d


def strain_energy(x1, t1, x2, t2, props: ElementProperties):
    """Strain energy of one corotational element in N*mm."""
    return natural_energy(natural_deformation(x1, t1, x2, t2, props.length,
                                              props.imposed_stretch), props)


def natural_map(length):
    """The linearised natural deformations of the local dofs, (7, 12), for length l0 in mm:
    d ~= B u. Stretch u2x - u1x; nodal rotations less the chord's rotation ((w2 - w1) / l about
    -y, (v2 - v1) / l about z) and, for the twist, less the mean nodal twist."""
    inv = 1.0 / length
    entries = [(0, 0, -1.0), (0, 6, 1.0),
               (1, 3, 0.5), (1, 9, -0.5), (4, 3, -0.5), (4, 9, 0.5)]
    for row, ry, rz in ((2, 4, 5), (5, 10, 11)):  # rows of t_y, t_z for node 1 and node 2
        entries += [(row, ry, 1.0), (row, 2, -inv), (row, 8, inv),
                    (row + 1, rz, 1.0), (row + 1, 1, inv), (row + 1, 7, -inv)]
    b = jnp.zeros((7, 12))
    for i, j, v in entries:
        b = b.at[i, j].set(v)
    return b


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


def exact_forces(node1, node2, props):
    """Internal force vector (12,) of one element at its current state, N and N*mm, by autodiff
    of the strain energy (nodes as in `exact_tangent`).

    dU/d(dphi) of a triad t turned to exp([dphi]x) t is 2 vee(dU/dt t^T); a lever m adds m x f.
    """
    (a1, m1, t1), (a2, m2, t2) = node1, node2
    f1, d1, f2, d2 = jax.grad(strain_energy, argnums=(0, 1, 2, 3))(a1 + m1, t1, a2 + m2, t2, props)
    return jnp.concatenate([f1, 2.0 * vee(d1 @ t1.T) + jnp.cross(m1, f1),
                            f2, 2.0 * vee(d2 @ t2.T) + jnp.cross(m2, f2)])


def exact_tangent(node1, node2, props):
    """Internal forces (12,) and the exact tangent stiffness (12, 12) of one element at its current
    state (autodiff of the strain energy), with respect to spatial increments (dx1, dphi1, dx2,
    dphi2). A node is (anchor, lever, triad), see `_incremented_energy`."""
    grad = jax.grad(_incremented_energy)
    zero = jnp.zeros(12)
    return grad(zero, node1, node2, props), jax.jacfwd(grad)(zero, node1, node2, props)


def peak_stress(x1, t1, x2, t2, props: ElementProperties):
    """Peak von Mises stress (MPa) at the outer fibre of either end of one element (see
    `natural_stress`)."""
    d = natural_deformation(x1, t1, x2, t2, props.length, props.imposed_stretch)
    return natural_stress(jax.grad(natural_energy)(d, props), props)


def natural_stress(f, props: ElementProperties):
    """Peak von Mises stress (MPa) at the outer fibre of either end of one element from its
    natural forces f = dU/dd (7,) [N, N*mm].

    Axial force N, bending moment M and torque T from the natural forces; sigma = |N|/A + |M| c / I,
    tau = |T| c / J, von Mises sqrt(sigma^2 + 3 tau^2) (transverse shear, zero at the outer fibre,
    is left out).
    """
    axial, torque = f[0], f[4]
    c = props.outer_radius
    m1 = jnp.sqrt(f[2] ** 2 + f[3] ** 2 + 1e-300)
    m2 = jnp.sqrt(f[5] ** 2 + f[6] ** 2 + 1e-300)
    sigma = jnp.abs(axial) / props.area + jnp.maximum(m1, m2) * c / props.inertia
    tau = jnp.abs(torque) * c / props.torsion
    return jnp.sqrt(sigma**2 + 3 * tau**2)


_BOW_GRAD = np.zeros((7, 7))
_BOW_GRAD[_BENDING[:, :, None], _BENDING[:, None, :]] = _BOW


def frame_spin(x1, t1, x2, t2, frame):
    """Rows (3, 12) giving the corotated frame's spatial angular increment in its own axes,
    frame^T omega = rows @ (dx1, dphi1, dx2, dphi2), exact for `corotated_frame`.

    The chord turns with the transverse relative translation over the length; the twist follows
    the mean y axis q = q1 e1 + q2 e2 of the nodal triads: omega . e1 = (e3 . dq - q1 e3 . dx / l) / q2.
    """
    e1, e2, e3 = frame[:, 0], frame[:, 1], frame[:, 2]
    length = jnp.linalg.norm(x2 - x1)
    q = 0.5 * (t1[:, 1] + t2[:, 1])
    q1, q2 = q @ e1, q @ e2
    z = jnp.zeros(3)
    shift = q1 / (length * q2) * e3
    twist = jnp.concatenate([shift, 0.5 * jnp.cross(t1[:, 1], e3) / q2,
                             -shift, 0.5 * jnp.cross(t2[:, 1], e3) / q2])
    about_y = jnp.concatenate([e3, z, -e3, z]) / length
    about_z = jnp.concatenate([-e2, z, e2, z]) / length
    return jnp.stack([twist, about_y, about_z])


def natural_jacobian(x1, t1, x2, t2, frame, d):
    """Exact derivative (7, 12) of the natural deformations d with respect to the spatial
    increments (dx1, dphi1, dx2, dphi2): d(theta_a) = J_l(theta_a)^-1 frame^T (dphi_a - omega)."""
    spin = frame_spin(x1, t1, x2, t2, frame)
    e1 = frame[:, 0]
    z3, z = jnp.zeros((3, 3)), jnp.zeros(3)
    turn1 = jnp.concatenate([z3, frame.T, z3, z3], axis=1) - spin
    turn2 = jnp.concatenate([z3, z3, z3, frame.T], axis=1) - spin
    return jnp.concatenate([jnp.concatenate([-e1, z, e1, z])[None],
                            left_jacobian_inverse(d[1:4]) @ turn1,
                            left_jacobian_inverse(d[4:7]) @ turn2]), spin


class Kinematics(NamedTuple):
    """What forces and the closed-form tangent of one element share at its current state.

    Attributes:
        frame: Corotated frame (3, 3), columns the axes.
        chord: Current chord length, mm.
        d: Natural deformations (7,) [mm, rad].
        b: Their exact derivative (7, 12) by the spatial increments (`natural_jacobian`).
        spin: The frame's angular increment in its own axes (3, 12) (`frame_spin`).
        lever1, lever2: The nodes' levers (3,), mm (zero for a free node).
    """

    frame: jax.Array
    chord: jax.Array
    d: jax.Array
    b: jax.Array
    spin: jax.Array
    lever1: jax.Array
    lever2: jax.Array


def element_kinematics(node1, node2, props: ElementProperties) -> Kinematics:
    """`Kinematics` of one element; nodes (anchor, lever, triad) as in `exact_tangent`."""
    (a1, m1, t1), (a2, m2, t2) = node1, node2
    x1, x2 = a1 + m1, a2 + m2
    frame = corotated_frame(x1, t1, x2, t2)
    d = natural_deformation(x1, t1, x2, t2, props.length, props.imposed_stretch)
    b, spin = natural_jacobian(x1, t1, x2, t2, frame, d)
    return Kinematics(frame, jnp.linalg.norm(x2 - x1), d, b, spin, m1, m2)


def _natural_forces(d, props):
    """K e for the effective deformations e, and dU/dd (with the bowing gradient)."""
    f_eff = props.natural_stiffness @ effective_deformation(d, props)
    return f_eff, f_eff + f_eff[0] * props.bowing * props.length * (_BOW_GRAD @ d)


def closed_form_forces(kin: Kinematics, props: ElementProperties):
    """Internal forces (12,) of one element in closed form from its `Kinematics`, B^T dU/dd with B
    the exact `natural_jacobian` (equal to the autodiff `exact_forces` to round-off, at a third of
    its cost), and the natural forces dU/dd (7,) for stress recovery (`natural_stress`); forces
    in N, moments in N*mm."""
    _, f_nat = _natural_forces(kin.d, props)
    return carry(kin.b.T @ f_nat, kin.lever1, kin.lever2), f_nat


def imposed_stretch_forces(kin: Kinematics, props: ElementProperties):
    """The derivative (12,) of the element's internal forces (`closed_form_forces`) by its
    imposed stretch at fixed nodes, N/mm and N*mm/mm: exact (the natural deformations' stretch
    falls by what is imposed, and the natural Jacobian does not depend on the stretch)."""
    def forces(stretch):
        return closed_form_forces(kin._replace(d=kin.d.at[0].set(stretch)), props)[0]

    return -jax.jvp(forces, (kin.d[0],), (jnp.ones_like(kin.d[0]),))[1]


def closed_form_tangent(kin: Kinematics, props: ElementProperties):
    """An approximate tangent (12, 12) from the element's `Kinematics`, in closed form: exact but
    for second-order terms in the element's local rotations times its moments.

    K = B^T H B + the frame's stress stiffness, with B the exact derivative of the natural
    deformations (`natural_jacobian`) and H their Hessian (the element's six deformation modes
    and the bowing terms); the stress stiffness is the nodal forces f turning with the frame,
    -[f_b]x omega per node block b (which holds the axial force's string stiffness) and the
    shear forces scaling with 1 / l, symmetrised (the exact tangent, a Hessian in the spatial
    increments, is symmetric); for a node carried on a lever m, f . d2(m)/dphi2. Against the
    autodiff tangent (tests/test_beam.py): off by ~4e-5 of its largest entry at local rotations
    of 0.04 rad, falling quadratically; a Newton iteration with it converges as fast as with the
    exact tangent (measured: 3-4 iterations for the mechanism) at a tenth of the cost.
    """
    frame, d, b, spin, m1, m2 = kin.frame, kin.d, kin.b, kin.spin, kin.lever1, kin.lever2
    k = props.natural_stiffness
    bow = props.bowing * props.length
    dq = _BOW_GRAD @ d
    f_eff, f_nat = _natural_forces(d, props)
    axial = f_eff[0]
    # Modes: stretch (with the bowing gradient), twist, and per bending plane the symmetric
    # (t1 + t2) and antisymmetric (t1 - t2) end rotations. In (t1, t2) the energy
    # (p t1^2 + 2 q t1 t2 + p t2^2) / 2 is ((p + q) s^2 + (p - q) a^2) / 4 for s = t1 + t2,
    # a = t1 - t2: weights (p + q) / 2 and (p - q) / 2; the bowing Hessian N l0 (4, -1; -1, 4) / 30
    # adds 3/2 and 5/2 of N l0 / 30.
    modes = jnp.stack([b[0] + bow * (dq @ b), b[1] - b[4],
                       b[2] + b[5], b[2] - b[5], b[3] + b[6], b[3] - b[6]])
    geo = axial * bow / 30.0
    weights = jnp.stack([
        k[0, 0], k[1, 1],
        0.5 * (k[2, 2] + k[2, 5]) + 1.5 * geo, 0.5 * (k[2, 2] - k[2, 5]) + 2.5 * geo,
        0.5 * (k[3, 3] + k[3, 6]) + 1.5 * geo, 0.5 * (k[3, 3] - k[3, 6]) + 2.5 * geo])
    f = b.T @ f_nat                                   # the element's nodal forces (exact)
    blocks = f.reshape(4, 3)
    omega = frame @ spin                              # (3, 12) spatial angular increment
    e1 = frame[:, 0]
    length = kin.chord
    shear = blocks[0] - (blocks[0] @ e1) * e1
    z = jnp.zeros(3)
    # Stress stiffness -sum_k F_k omega_k^T - shear (x) d(l)/l, F_k = (f_b x e_k) over blocks b:
    # rows k of `left` and `right`, whose outer products sum to it.
    eye = jnp.eye(3)
    crosses = jnp.cross(blocks[:, None, :], eye[None, :, :])         # [b, k] = f_b x e_k
    left = jnp.concatenate([-jnp.swapaxes(crosses, 0, 1).reshape(3, 12),
                            -jnp.concatenate([shear, z, -shear, z])[None, :] / length])
    right = jnp.concatenate([omega, jnp.concatenate([-e1, z, e1, z])[None, :]])
    # A node carried by a rigid body at lever m moves by dx + dphi x m (+ dphi x (dphi x m) / 2):
    # every vector's rotation part gains m x its translation part.
    rows = jax.vmap(carry, in_axes=(0, None, None))
    modes, left, right = rows(modes, m1, m2), rows(left, m1, m2), rows(right, m1, m2)
    k_sym = sum(weights[i] * jnp.outer(modes[i], modes[i]) for i in range(6))
    asym = sum(jnp.outer(left[i], right[i]) for i in range(4))
    k_sym = k_sym + 0.5 * (asym + asym.T)   # the exact tangent, a Hessian, is symmetric
    for n, m in ((0, m1), (1, m2)):
        fx = blocks[2 * n]
        block = 0.5 * (jnp.outer(fx, m) + jnp.outer(m, fx)) - (fx @ m) * eye
        k_sym = k_sym.at[6 * n + 3:6 * n + 6, 6 * n + 3:6 * n + 6].add(block)
    return k_sym


def carry(v, m1, m2):
    """A 12-vector over the element's node increments as one over the increments (dx, dphi) of
    the rigid bodies carrying its nodes at levers m1, m2 (mm; zero for a free node): A^T v, A the
    map dx_node = dx - [m]x dphi (the mass and the forces of a node on the platform)."""
    return jnp.concatenate([v[0:3], v[3:6] + jnp.cross(m1, v[0:3]),
                            v[6:9], v[9:12] + jnp.cross(m2, v[6:9])])
